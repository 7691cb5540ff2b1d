"""Every subcommand as sturdy as `train` (issue 34): each case the issue found (a traceback, a hang or a silent
acceptance) is refused at the entry with one line naming the setting, before any work. The work itself
(training, a run set, an evaluation) is replaced by :class:`Reached`, so a case that would start it fails
here at once instead of hanging; everything runs in this process through ``proxrl.cli.main``."""

from __future__ import annotations

import errno
import io
import os
import sys
from pathlib import Path

import pytest

import proxrl.evaluate
import proxrl.runsets.reproduce
import proxrl.runsets.sweep
import proxrl.train
from proxrl.cli import main

VALID_SPEC = '[base]\nenv = "CartPole-v1"\ntotal_steps = 128\nnum_envs = 2\n"ppo.num_steps" = 64\n'


class Reached(Exception):  # noqa: N818 - not an error: the command got past its checks to the work
    """Raised instead of the work (train, a run set, an evaluation)."""


def _reached(*args, **kwargs):
    raise Reached


@pytest.fixture
def cli(monkeypatch, capsys, tmp_path):
    """``cli(*argv) -> (status, exit code, stdout + stderr)`` in ``tmp_path``; status is "reached" when the
    command got to its work, else "refused"."""
    for target in (
        (proxrl.train, "train"),
        (proxrl.runsets.sweep, "run_units"),
        (proxrl.runsets.reproduce, "run_units"),
        (proxrl.evaluate, "load"),
    ):
        monkeypatch.setattr(*target, _reached)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "valid.toml").write_text(VALID_SPEC)
    (tmp_path / "run" / "checkpoints").mkdir(parents=True)
    (tmp_path / "run" / "metrics.csv").write_text("iteration,global_step,episodic_return\n1,128,1.0\n2,256,2.0\n")
    (tmp_path / "a_file").write_text("not a run\n")

    def call(*argv: str) -> tuple[str, int, str]:
        try:
            code = main(list(argv))
        except Reached:
            out = capsys.readouterr()
            return "reached", 0, out.out + out.err
        except SystemExit as e:
            code = e.code
        out = capsys.readouterr()
        return "refused", code, out.out + out.err

    return call


def _one_line(code: int, text: str, field: str) -> str:
    assert code == 2, text
    assert "Traceback" not in text, text
    errors = [line for line in text.splitlines() if line.startswith("proxrl: error:")]
    assert len(errors) == 1 and errors[0].startswith(f"proxrl: error: {field}="), text
    return errors[0]


@pytest.mark.parametrize(
    "argv, field, fragment",
    [
        # tracebacks
        (["eval", "run", "--seed", "-1"], "seed", "[0, 2,147,483,647]"),
        (["plot", "/etc/passwd", "--out", "p.png"], "run_dirs", "is not a metrics.csv written by proxrl"),
        (["plot", "run", "--out", "cmp.xyz"], "out", "'.xyz', which matplotlib cannot write: use one of"),
        (["plot", "run", "--out", "/dev/null/x.png"], "out", "its folder /dev/null is a file"),
        (["sweep", "valid.toml", "--out", "/dev/null"], "out", "is a file, not a directory; choose another --out"),
        (["sweep", "binary.toml"], "spec", "is not UTF-8 text (byte 0x89 at offset 0)"),
        (["sweep", "seeds_a.toml"], "seeds", "must be a non-empty list of integers"),
        (["reproduce", "discrete", "--seeds", "0"], "seeds", "must be a positive integer"),
        (["reproduce", "discrete", "--seeds", "-1"], "seeds", "must be a positive integer"),
        (["reproduce", "hopper", "--seeds", "0"], "seeds", "must be a positive integer"),
        (["reproduce", "hopper", "--methods", "ppo", "--env", "nosuch-v0"], "env", "nosuch-v0"),
        (["reproduce", "discrete", "--total-steps", "1", "--seeds", "1"], "total_steps", "at least one batch"),
        # hangs
        (["sweep", "empty.toml"], "spec", "says nothing to train"),
        (["reproduce", "discrete", "--total-steps", "-1"], "total_steps", "must be a positive integer"),
        (["reproduce", "discrete", "--total-steps", "0"], "total_steps", "must be a positive integer"),
        (["reproduce", "discrete", "--workers", "0"], "workers", "must be a positive integer"),
        (["reproduce", "discrete", "--out", "/dev/null"], "out", "is a file, not a directory"),
        (["eval", "run", "--episodes", "99999999999"], "episodes", "must be a positive integer (at most 1,000,000)"),
        (["eval", "run", "--num-envs", "99999999"], "num_envs", "must be a positive integer (at most 1,024)"),
        # silent acceptances
        (["train", "--run-dir", ""], "run_dir", "must name a folder"),
        (["train", "--run-dir", "   "], "run_dir", "must name a folder"),
        (["train", "--run-dir", "R", "--no-save"], "run_dir", "conflicts with --no-save"),
        (["plot", "run", "--bins", "0"], "bins", "must be a positive integer (at most 10,000)"),
        (["plot", "run", "--bins", "-5"], "bins", "must be a positive integer (at most 10,000)"),
        (["plot", "run", "--out", ""], "out", "must name the image file"),
        (["sweep", "valid.toml", "--workers", "0"], "workers", "must be a positive integer"),
        (["sweep", "valid.toml", "--workers", "-1"], "workers", "must be a positive integer"),
        (["sweep", "seeds_empty.toml"], "seeds", "must be a non-empty list"),
        (["sweep", "valid.toml", "--backend", "local", "--ray-address", "nohost:1"], "ray_address", "--backend ray"),
        (["resume", "a_file"], "run_dir", "is a file, not a folder"),
        (["resume", "/etc/passwd"], "run_dir", "is a file, not a folder"),
        # more of the same kind
        (["eval", "a_file"], "run_dir", "is a file, not a folder"),
        (["eval", "run", "--video-episodes", "20", "--episodes", "2"], "video_episodes", "(at most 2)"),
        (["summarize", "a_file"], "sweep_dir", "is a file, not a folder"),
        (["summarize", "bad_sweep"], "sweep_dir", "holds a sweep.json that proxrl sweep did not write"),
        (["sweep", "a_dir"], "spec", "is a folder"),
        (["sweep", "bad_random.toml"], "random.ppo.learning_rate", "lo < hi"),
        (["sweep", "dup_seeds.toml"], "seeds", "must not repeat a seed"),
        (["reproduce", "discrete", "--runs-dir", "a_file/x"], "runs_dir", "a_file is a file"),
        (["plot", "run", "--out", "a_dir"], "out", "is a folder"),
    ],
)
def test_a_bad_argument_of_any_subcommand_is_one_line_before_any_work(cli, tmp_path, argv, field, fragment):
    (tmp_path / "binary.toml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\xff")
    (tmp_path / "empty.toml").write_text("")
    (tmp_path / "seeds_a.toml").write_text('seeds = "a"\n' + VALID_SPEC)
    (tmp_path / "seeds_empty.toml").write_text("seeds = []\n" + VALID_SPEC)
    (tmp_path / "dup_seeds.toml").write_text("seeds = [0, 0]\n" + VALID_SPEC)
    (tmp_path / "bad_random.toml").write_text(VALID_SPEC + '[random]\n"ppo.learning_rate" = {uniform = [1, 0]}\n')
    (tmp_path / "a_dir").mkdir()
    (tmp_path / "bad_sweep").mkdir()
    (tmp_path / "bad_sweep" / "sweep.json").write_text("{not json")
    status, code, text = cli(*argv)
    assert status == "refused", f"{argv} got to its work: {text}"
    line = _one_line(code, text, field)
    assert fragment in line, line
    assert not (tmp_path / "runs").exists(), "a refused command left a folder behind"


def test_plot_out_without_an_extension_writes_what_it_prints(cli, tmp_path):
    status, code, text = cli("plot", "run", "--out", "x")
    assert (status, code) == ("refused", 0), text  # refused = got no Reached: plotting is not patched
    assert text.strip().splitlines()[-1] == "wrote x.png" and (tmp_path / "x.png").is_file()
    assert not (tmp_path / "x").exists()


def test_the_valid_commands_still_reach_their_work(cli):
    assert cli("sweep", "valid.toml", "--workers", "1")[0] == "reached"
    assert cli("eval", "run", "--episodes", "3", "--num-envs", "2", "--seed", "0")[0] == "reached"
    assert cli("train", "--env", "CartPole-v1", "--run-dir", "R", "--total-steps", "4096")[0] == "reached"
    assert cli("reproduce", "discrete", "--seeds", "1", "--total-steps", "512", "--workers", "1")[0] == "reached"


def _interrupted_result():
    from types import SimpleNamespace

    from proxrl.config import TrainConfig

    cfg = TrainConfig(env="CartPole-v1", run_dir=None)
    return SimpleNamespace(interrupted=True, config=cfg, members=[], metrics=[{"global_step": 64.0}])


class _SignalAfterLine(io.StringIO):
    """stdout that raises ``error`` right after the line holding ``text`` (a signal arriving just then)."""

    def __init__(self, text: str, error: BaseException) -> None:
        super().__init__()
        self.text, self.error, self.armed = text, error, False

    def write(self, s: str) -> int:
        n = super().write(s)
        if self.text in s:
            self.armed = True
        elif self.armed and s.endswith("\n"):
            self.armed = False
            raise self.error
        return n


@pytest.mark.parametrize("late", ["SIGINT", "SIGTERM"])
def test_a_signal_right_after_the_interrupted_line_keeps_status_130_without_a_traceback(monkeypatch, late):
    from proxrl import cli as cli_module

    monkeypatch.setattr(proxrl.train, "train", lambda *a, **k: _interrupted_result())
    error = KeyboardInterrupt() if late == "SIGINT" else cli_module._Terminated("SIGTERM")
    out, err = _SignalAfterLine("interrupted at", error), io.StringIO()
    monkeypatch.setattr(sys, "stdout", out)
    monkeypatch.setattr(sys, "stderr", err)
    code = main(["train", "--env", "CartPole-v1", "--no-save", "--total-steps", "4096"])
    assert code == 130
    assert "interrupted at 64 steps; nothing was saved (--no-save)" in out.getvalue()
    assert err.getvalue() == "", err.getvalue()  # nothing more: the line already said what was kept


def test_a_signal_before_any_work_is_status_130_and_one_line(monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(proxrl.train, "train", interrupted)
    assert main(["train", "--env", "CartPole-v1", "--no-save", "--total-steps", "4096"]) == 130
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("proxrl: SIGINT: stopped"), err


@pytest.mark.parametrize("code", [errno.EACCES, errno.EPERM, errno.ENOSPC])
def test_an_os_error_of_the_users_files_is_one_line_naming_the_file(monkeypatch, capsys, tmp_path, code):
    def refused(*args, **kwargs):
        raise OSError(code, os.strerror(code), str(tmp_path / "plot.png"))

    monkeypatch.setattr("proxrl.plotting.plot_metric", refused)
    (tmp_path / "metrics.csv").write_text("iteration,global_step,episodic_return\n1,128,1.0\n")
    assert main(["plot", str(tmp_path / "metrics.csv"), "--out", str(tmp_path / "plot.png")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"proxrl: error: {tmp_path / 'plot.png'}: {os.strerror(code)} ({errno.errorcode[code]})")


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """A finished CartPole run of 2 iterations (2 envs x 32 steps), a checkpoint each."""
    import dataclasses

    from proxrl.config import PPOConfig, TrainConfig

    d = tmp_path_factory.mktemp("eacces") / "run"
    ppo = PPOConfig(num_steps=32, num_minibatches=2, num_epochs=1)
    cfg = TrainConfig(env="CartPole-v1", algo="ppo", num_envs=2, total_steps=128, ppo=ppo, run_dir=str(d))
    proxrl.train.train(dataclasses.replace(cfg, checkpoint_every=1, progress=False, tensorboard=False))
    return d


def test_permission_denied_on_resume_is_one_line_like_a_full_disk(finished_run, monkeypatch, capsys):
    """EACCES joins ENOSPC and EROFS: the file, the reason, the last good checkpoint and what to do."""
    import proxrl.rundir

    def denied(path, data):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))

    monkeypatch.setattr(proxrl.rundir, "atomic_write_bytes", denied)
    assert main(["resume", str(finished_run), "--total-steps", "256"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    line = err.strip().splitlines()[-1]
    assert line.startswith(f"proxrl: error: cannot write {finished_run / 'metrics.csv'}: Permission denied (EACCES)")
    assert "the last good checkpoint" in line and "chmod" in line and f"proxrl resume {finished_run}" in line


# --- plots a user would keep


def _metrics(d: Path, scale: float = 1.0) -> None:
    d.mkdir(parents=True, exist_ok=True)
    rows = "".join(f"{i},{128 * i},{scale * i}\n" for i in range(1, 6))
    (d / "metrics.csv").write_text("iteration,global_step,episodic_return\n" + rows)


def test_plot_groups_the_seeds_of_proxrls_default_run_names(tmp_path):
    from proxrl.plotting import group_runs

    names = ["ppo-CartPole-v1-s0-20261222-044105", "ppo-CartPole-v1-s1-20261222-044210"]
    names += ["pc-ppo-CartPole-v1-s0-20261222-044300", "pc-ppo-CartPole-v1-s1-20261222-044300-2"]
    for n in names:
        _metrics(tmp_path / "runs" / n)
    groups = group_runs([tmp_path / "runs" / n for n in names])
    assert {k: len(v) for k, v in groups.items()} == {"ppo-CartPole-v1": 2, "pc-ppo-CartPole-v1": 2}


def test_plot_colours_by_algorithm_and_never_twice_in_one_figure():
    from proxrl.plotting import METHOD_COLORS, figure_colors

    names = ["ppo-CartPole-v1", "pc-ppo-CartPole-v1", "ppo-Acrobot-v1", "algo=ppo_k=0.1-1a2b3c"]
    names += ["algo=pc-ppo_k=0.1-4d5e6f", "mine", "theirs", *[f"x{i}" for i in range(30)]]
    colors = figure_colors(names)
    assert colors["ppo-CartPole-v1"] == METHOD_COLORS["ppo"] and colors["pc-ppo-CartPole-v1"] == METHOD_COLORS["pc-ppo"]
    assert len(set(colors.values())) == len(names)
    # the sweep's names of the issue, a PPO and a PC-PPO configuration: PPO's and PC-PPO's colours
    sweep = figure_colors(["algo=ppo-1df610", "algo=pc-ppo-8e3c2a"])
    assert list(sweep.values()) == [METHOD_COLORS["ppo"], METHOD_COLORS["pc-ppo"]]


def test_plot_of_default_runs_draws_one_curve_per_algorithm_in_its_colour(tmp_path, monkeypatch, capsys):
    import matplotlib.axes

    from proxrl.plotting import METHOD_COLORS

    names = ["ppo-CartPole-v1-s0-20261222-044105", "ppo-CartPole-v1-s1-20261222-044210"]
    names += ["pc-ppo-CartPole-v1-s0-20261222-044300"]
    for i, n in enumerate(names):
        _metrics(tmp_path / n, 1.0 + i)
    drawn = []
    plot = matplotlib.axes.Axes.plot

    def record(self, *args, **kwargs):
        if kwargs.get("label"):
            drawn.append((kwargs["label"], kwargs["color"]))
        return plot(self, *args, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "plot", record)
    assert main(["plot", *(str(tmp_path / n) for n in names), "--out", str(tmp_path / "p.png")]) == 0
    assert drawn == [
        ("ppo-CartPole-v1 (n=2)", METHOD_COLORS["ppo"]),
        ("pc-ppo-CartPole-v1 (n=1)", METHOD_COLORS["pc-ppo"]),
    ]


# --- make run ARGS=... on an existing run


def test_make_run_on_an_existing_run_passes_total_steps_and_says_what_it_ignored(tmp_path):
    import dataclasses
    import subprocess

    from proxrl.config import PPOConfig, TrainConfig

    bin_dir = Path(sys.executable).parent
    if not (bin_dir / "proxrl").exists():
        pytest.skip("the proxrl script is not installed next to this Python (pip install -e .)")
    run = tmp_path / "run"
    ppo = PPOConfig(num_steps=32, num_minibatches=2, num_epochs=1)
    cfg = TrainConfig(env="CartPole-v1", algo="ppo", num_envs=2, total_steps=128, ppo=ppo, run_dir=str(run))
    proxrl.train.train(dataclasses.replace(cfg, progress=False, tensorboard=False))
    (tmp_path / "installed").touch()  # newer than pyproject.toml: make's set-up has nothing to do
    root = Path(__file__).resolve().parents[1]

    def make(args: str) -> str:
        cmd = ["make", "--no-print-directory", "-C", str(root), "run", f"BIN={bin_dir}"]
        cmd += [f"CORE_STAMP={tmp_path / 'installed'}", f"RUN_DIR={run}", f"ARGS={args}"]
        env = dict(os.environ) | {"PYTHONPATH": str(root)}
        p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, check=False)
        assert p.returncode == 0 and "Traceback" not in p.stderr, p.stdout + p.stderr
        return p.stdout

    out = make("--seed 3 --total-steps=256 --env Hopper-v5")  # one call: what resume takes, and the rest
    ignored = [line for line in out.splitlines() if line.startswith("make run: ARGS")]
    assert ignored == [
        f"make run: ARGS --seed 3 --env Hopper-v5 ignored: {run} holds a run, which resumes with its own settings "
        f'(resume takes --total-steps); to start afresh: make run RUN_DIR=runs/another ARGS="..." (or move {run} aside)'
    ], out
    assert "resumed from checkpoint 2 at step 128" in out, out
    rows = (run / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[1] for r in rows[1:]] == ["1", "2", "3", "4"]


# --- usage errors


def test_a_mistyped_flag_gets_suggestions_of_its_own_subcommand_only(capsys):
    with pytest.raises(SystemExit) as e:
        main(["reproduce", "discrete", "--totl-steps", "5"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--total-steps" in err, err
    assert "proxrl train --help" not in err and "proxrl resume --help" not in err, err
    assert "Traceback" not in err


@pytest.mark.parametrize("value, expected", [("1e6", 1_000_000), ("2.5e5", 250_000), ("4096.0", 4096)])
def test_total_steps_takes_an_integer_valued_float(cli, value, expected, monkeypatch):
    seen = {}

    def reached(cfg, *args, **kwargs):
        seen["total_steps"] = cfg.total_steps
        raise Reached

    monkeypatch.setattr("proxrl.cli.resolve", reached)  # the config the command built, before any work
    assert cli("train", "--env", "CartPole-v1", "--no-save", "--total-steps", value)[0] == "reached"
    assert seen["total_steps"] == expected and isinstance(seen["total_steps"], int)
    assert cli("train", "--env", "CartPole-v1", "--no-save", f"--total-steps={value}")[0] == "reached"


def test_a_fractional_total_steps_is_still_refused(cli):
    status, code, text = cli("train", "--env", "CartPole-v1", "--no-save", "--total-steps", "1.5e0")
    assert status == "refused" and code == 2 and "--total-steps" in text and "Traceback" not in text


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["train", "--env-id", "CartPole-v1"], "--env-id is CleanRL's flag; proxrl train's is --env"),
        (["train", "--total-timesteps", "10000"], "proxrl train's is --total-steps"),
        (["reproduce", "hopper", "--env-id", "Hopper-v5"], "proxrl reproduce's is --env"),
    ],
)
def test_other_libraries_flags_point_to_proxrls(cli, argv, expected):
    status, code, text = cli(*argv)
    assert status == "refused" and code == 2, text
    assert text.strip().splitlines() == [f"proxrl: error: {text.split('error: ', 1)[1].strip()}"]
    assert expected in text


# --- envs and their kwargs


def test_a_malformed_env_kwargs_value_is_refused_naming_its_key(capsys):
    from proxrl.plugins import parse_env_kwargs

    for pair, key in (("g=[10", "g"), ("size={bad", "size"), ('name="x', "name")):
        with pytest.raises(ValueError, match=rf"the value of {key} is not valid JSON"):
            parse_env_kwargs([pair])
    assert parse_env_kwargs(["g=10", "name=x", "xs=[1, 2]"]) == {"g": 10, "name": "x", "xs": [1, 2]}
    with pytest.raises(SystemExit) as e:
        main(["train", "--env", "Pendulum-v1", "--no-save", "--env-kwargs", "g=[10"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "the value of g is not valid JSON" in " ".join(err.split()), err


class _FailsAtFirstStep:
    """A Gymnasium env factory whose env raises at its first step, with the kwargs it was given."""

    def __init__(self, **kwargs):
        import gymnasium as gym
        import numpy as np

        class Env(gym.Env):
            observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
            action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

            def reset(self, *, seed=None, options=None):
                super().reset(seed=seed)
                return np.zeros(3, np.float32), {}

            def step(self, action):
                raise RuntimeError(f"diverged with friction {kwargs.get('friction')}")

        self.env = Env()


def _first_step_fails(**kwargs):
    return _FailsAtFirstStep(**kwargs).env


def _constructor_fails(**kwargs):
    raise ValueError(f"no track of width {kwargs.get('width')}")


@pytest.fixture
def kwarg_envs():
    import gymnasium as gym

    gym.register("ProxrlKwFirstStep-v0", entry_point=_first_step_fails, max_episode_steps=50)
    gym.register("ProxrlKwBadInit-v0", entry_point=_constructor_fails, max_episode_steps=50)
    yield
    for env_id in ("ProxrlKwFirstStep-v0", "ProxrlKwBadInit-v0"):
        gym.registry.pop(env_id, None)


@pytest.mark.parametrize(
    "env_id, kwargs, said",
    [
        ("ProxrlKwBadInit-v0", "width=3", "could not be created with env_kwargs {'width': 3}: ValueError: no track"),
        ("ProxrlKwFirstStep-v0", "friction=0.5", "(the env was made with env_kwargs {'friction': 0.5})"),
    ],
)
def test_env_construction_and_first_step_errors_name_the_kwargs(kwarg_envs, capsys, env_id, kwargs, said):
    argv = ["train", "--env", env_id, "--env-kwargs", kwargs, "--no-save", "--num-envs", "1", "--algo", "ppo"]
    argv += ["--total-steps", "64", "--ppo.num-steps", "64", "--ppo.num-minibatches", "1", "--env-processes", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    line = err.strip().splitlines()[-1]
    assert "Traceback" not in err and line.startswith(f"proxrl: error: environment {env_id}"), err
    assert said in line, line


def test_a_module_qualified_id_suggests_what_the_module_registered(tmp_path, monkeypatch, capsys):
    (tmp_path / "proxrl_kw_module.py").write_text(
        "import gymnasium as gym\n"
        "gym.register('ProxrlKwMine-v0', entry_point='gymnasium.envs.classic_control:CartPoleEnv')\n"
        "gym.register('ProxrlKwOther-v1', entry_point='gymnasium.envs.classic_control:CartPoleEnv')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        assert main(["train", "--env", "proxrl_kw_module:ProxrlKwMine-v1", "--no-save"]) == 2
    finally:
        import gymnasium as gym

        for env_id in ("ProxrlKwMine-v0", "ProxrlKwOther-v1"):
            gym.registry.pop(env_id, None)
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "importing proxrl_kw_module did not register 'ProxrlKwMine-v1'; it registered ProxrlKwMine-v0," in line
    assert "(did you mean 'ProxrlKwMine-v0'?)" in line and "Hopper" not in line, line


def test_load_of_a_folder_that_does_not_exist_says_so(tmp_path):
    import proxrl
    from proxrl.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match=r"runs/nope does not exist: give the folder of a run"):
        proxrl.load("runs/nope")
    (tmp_path / "f").write_text("x")
    with pytest.raises(CheckpointError, match=r"is a file, not a run directory"):
        proxrl.load(tmp_path / "f")


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_the_command_line_keeps_130_when_a_signal_follows_the_interrupted_line(tmp_path, sig):
    """The real process: a second signal sent the moment `interrupted at ...` is read, while the command ends
    (before issue 34: a KeyboardInterrupt traceback and -2, or 143 for SIGTERM)."""
    import signal
    import subprocess
    import time

    root = Path(__file__).resolve().parents[1]
    cmd = [sys.executable, "-m", "proxrl.cli", "train", "--env", "CartPole-v1", "--algo", "ppo", "--no-save"]
    cmd += ["--total-steps", "10000000", "--num-envs", "2", "--ppo.num-steps", "64", "--ppo.num-minibatches", "2"]
    cmd += ["--ppo.num-epochs", "1", "--no-progress"]
    p = subprocess.Popen(
        cmd,
        cwd=tmp_path,
        env=dict(os.environ) | {"PYTHONPATH": str(root)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    first = p.stdout.readline()
    assert first.startswith("proxrl train:"), first
    time.sleep(3)  # in the training loop (its handler installed 0.1-0.5 s after that line)
    p.send_signal(getattr(signal, sig))
    line = p.stdout.readline()
    p.send_signal(getattr(signal, sig))  # late: while the command ends
    out, err = p.communicate(timeout=120)
    assert line.startswith("interrupted at") and p.returncode == 130, (line, p.returncode, err)
    assert "Traceback" not in err, err
