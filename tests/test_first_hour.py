"""A new user's first hour (issue #17), through the command line as a user types it (subprocesses).

Every run here is tiny (CartPole-v1 or Hopper-v5, 2 envs x 64 steps, a few iterations).
"""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).parents[1]
TINY = ["--num-envs", "2", "--ppo.num-steps", "64", "--ppo.num-minibatches", "4", "--ppo.num-epochs", "1"]


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.pop("COLUMNS", None)
    return env | extra


def proxrl(*args: str, cwd: Path, timeout: float = 300, **env: str) -> subprocess.CompletedProcess:
    """``proxrl ARGS`` as a user runs it (stdout a pipe, not a terminal)."""
    return subprocess.run(
        [sys.executable, "-m", "proxrl.cli", *args],
        cwd=cwd,
        env=_env(**env),
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def _no_traceback(p: subprocess.CompletedProcess) -> None:
    assert "Traceback" not in p.stderr and "Exception ignored" not in p.stderr, p.stderr
    lines = [line for line in p.stderr.splitlines() if line.strip() and "proxrl: error:" in line]
    assert len(lines) == 1, p.stderr


def _rows(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
def test_runs_are_saved_by_default_and_the_end_says_how_to_eval_resume_and_load(tmp_path):
    p = proxrl("train", "--env", "CartPole-v1", "--algo", "ppo", "--total-steps", "300", *TINY, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = p.stdout
    (run,) = (tmp_path / "runs").iterdir()
    assert re.fullmatch(r"ppo-CartPole-v1-s0-\d{8}-\d{6}", run.name)
    rel = f"runs/{run.name}"
    first, *rest = out.splitlines()
    # the path at the start, with the rounding of total_steps to whole batches said
    assert rel in first and "2 iterations x 2 envs x 64 steps = 256 steps" in first
    assert "total_steps 300 rounded down to whole batches of 128" in first
    # not a terminal: plain progress lines, the last at 256/256 (not 256/300), with steps/s and an ETA
    progress = [line for line in out.splitlines() if line.startswith("train: ")]
    assert progress and progress[-1].startswith("train: 256/256 steps (100%)") and "steps/s" in progress[-1]
    assert "ETA" in progress[-1]
    assert f"run saved in {rel}" in out and f"proxrl eval {rel}" in out and f"proxrl resume {rel}" in out
    assert len(_rows(run)) == 2 and (run / "checkpoints").is_dir()

    # resume --total-steps extends the finished run
    p = proxrl("resume", rel, "--total-steps", "512", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert f"{rel}: resumed from checkpoint 2 at step 256" in p.stdout
    rows = _rows(run)
    assert [int(r["global_step"]) for r in rows] == [128, 256, 384, 512]
    # the learning rate anneals as in a 4-iteration run from the start: 3e-4 * (1 - i / 4) at iteration i + 1
    lrs = [float(r["learning_rate"]) for r in rows]
    assert lrs[2:] == pytest.approx([3e-4 * (1 - 2 / 4), 3e-4 * (1 - 3 / 4)], rel=1e-5), lrs

    # eval reads it: one env, deterministic as before, or vectorised and stochastic; --no-save writes nothing
    p = proxrl("eval", rel, "--episodes", "2", cwd=tmp_path)
    assert p.returncode == 0 and "2 episodes: return" in p.stdout and "(deterministic)" in p.stdout, p.stderr
    p = proxrl("eval", rel, "--episodes", "5", "--num-envs", "2", "--no-deterministic", cwd=tmp_path)
    assert p.returncode == 0 and "5 episodes: return" in p.stdout and "(stochastic, 2 envs)" in p.stdout, p.stderr
    p = proxrl("train", "--env", "CartPole-v1", "--total-steps", "128", "--no-save", *TINY, cwd=tmp_path)
    assert p.returncode == 0 and "not saved" in p.stdout.splitlines()[0], p.stderr
    assert len(list((tmp_path / "runs").iterdir())) == 1

    # proxrl.load: SB3's predict, on one observation or a batch
    import proxrl as px

    policy = px.load(run)
    a, state = policy.predict(np.zeros(4))
    assert state is None and a.shape == () and a.dtype == np.int64
    a, _ = policy.predict(np.zeros((5, 4)), deterministic=False)
    assert a.shape == (5,) and set(a.tolist()) <= {0, 1}
    with pytest.raises(ValueError, match="expected"):
        policy.predict(np.zeros(3))


def test_load_predict_applies_the_saved_normaliser_and_clips_box_actions(tmp_path):
    import jax.numpy as jnp

    import proxrl as px
    from proxrl import PPOConfig, TrainConfig, train

    cfg = TrainConfig(
        env="Hopper-v5",
        algo="pc-ppo",
        total_steps=256,
        num_envs=2,
        ppo=PPOConfig(num_steps=64, num_minibatches=4, num_epochs=1),
        run_dir=str(tmp_path / "hopper"),
        progress=False,
        tensorboard=False,
    )
    result = train(cfg)
    policy = px.load(tmp_path / "hopper")
    obs = np.random.default_rng(0).normal(size=(7, 11))
    a, _ = policy.predict(obs)
    assert a.shape == (7, 3) and a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
    norm = result.normalizer.apply_obs(obs)
    want = np.clip(np.asarray(result.model.dist(result.params, jnp.asarray(norm))[0]), -1, 1)
    np.testing.assert_allclose(a, want, rtol=1e-6, atol=1e-6)
    single, _ = policy.predict(obs[0])
    assert single.shape == (3,)
    np.testing.assert_allclose(single, a[0], rtol=1e-6, atol=1e-6)
    s1, _ = policy.predict(obs, deterministic=False)
    s2, _ = policy.predict(obs, deterministic=False)
    assert not np.array_equal(s1, s2) and np.all(np.abs(s1) <= 1.0)


MYMODULE = textwrap.dedent(
    """
    import gymnasium as gym
    import jax.numpy as jnp
    import numpy as np

    from proxrl.nets import CategoricalActorCritic, register_network
    from proxrl.proximity import statistics


    class Walk(gym.Env):
        # a constructor without render_mode: eval must still work
        def __init__(self, size=3):
            self.size = size
            self.observation_space = gym.spaces.Box(-1, 1, (size,), np.float32)
            self.action_space = gym.spaces.Discrete(2)

        def reset(self, seed=None, options=None):
            super().reset(seed=seed)
            self.t = 0
            return np.zeros(self.size, np.float32), {}

        def step(self, a):
            self.t += 1
            return np.full(self.size, 0.1 * int(a), np.float32), float(a), self.t >= 10, False, {}


    gym.register("Walk-v0", entry_point=Walk)


    @register_network("tiny")
    def tiny(policy_config, observation_space, action_space):
        return CategoricalActorCritic(observation_space.shape[0], int(action_space.n), hidden=(8,))


    @statistics.register("logit_norm", kind="scalar", per_state=False)
    def logit_norm(out):
        return jnp.mean(jnp.sum(out.logits**2, axis=-1))
    """
)


@pytest.mark.slow
def test_own_env_kwargs_and_statistic_from_the_cli(tmp_path):
    (tmp_path / "myplug.py").write_text(MYMODULE)
    args = ["train", "--env", "myplug:Walk-v0", "--env-kwargs", "size=5", "--algo", "pc-ppo"]
    args += ["--proximity.statistic", "logit_norm", "--import", "myplug", "--policy.network", "tiny"]
    args += ["--total-steps", "256", *TINY]
    p = proxrl(*args, "--run-dir", "runs/walk", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    meta = json.loads((tmp_path / "runs/walk/config.json").read_text())
    assert meta["config"]["env_kwargs"] == {"size": 5} and meta["config"]["imports"] == ["myplug"]
    assert "(5,)" in meta["obs_space"]
    assert "proximity/logit_norm/k" in _rows(tmp_path / "runs/walk")[0]
    assert meta["config"]["policy"]["network"] == "tiny"
    # eval and resume find the module and the kwargs in the run (the constructor takes no render_mode)
    p = proxrl("eval", "runs/walk", "--episodes", "2", cwd=tmp_path)
    assert p.returncode == 0 and "2 episodes: return" in p.stdout, p.stderr
    # a module that does not exist, a statistic nobody registered, kwargs the env rejects: one line each
    for bad, field in (
        (["--import", "nosuchmodule"], "imports"),
        (["--proximity.statistic", "logit_norm"], "proximity.statistic"),
        (["--import", "myplug", "--env-kwargs", "sise=5"], "env_kwargs"),
    ):
        p = proxrl("train", "--env", "myplug:Walk-v0", "--algo", "pc-ppo", "--no-save", *bad, *TINY, cwd=tmp_path)
        assert p.returncode == 2 and f"{field}=" in p.stderr, (bad, p.stderr)
        _no_traceback(p)


@pytest.mark.slow
def test_make_run_ctrl_c_ends_without_make_error_and_again_resumes(tmp_path):
    stamp = tmp_path / "installed"
    stamp.touch()  # newer than pyproject.toml: make's set-up has nothing to do
    bin_dir = Path(sys.executable).parent
    if not (bin_dir / "proxrl").exists():
        pytest.skip("the proxrl script is not installed next to this Python (pip install -e .)")
    make = [
        "make",
        "--no-print-directory",
        "-C",
        str(ROOT),
        "run",
        f"BIN={bin_dir}",
        f"CORE_STAMP={stamp}",
        f"RUN_DIR={tmp_path / 'run'}",
        "ARGS=--env CartPole-v1 --algo ppo --total-steps 10000000 " + " ".join(TINY),
    ]

    def run_and_interrupt() -> tuple[int, str]:
        proc = subprocess.Popen(
            make, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )
        lines = []
        deadline = time.time() + 240
        assert proc.stdout is not None
        for line in proc.stdout:  # the first progress line: the loop runs, SIGINT is handled
            lines.append(line)
            if line.startswith("train: ") or time.time() > deadline:
                break
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C does: the whole foreground group
        rest, _ = proc.communicate(timeout=120)
        return proc.returncode, "".join(lines) + rest

    # make itself gets the SIGINT too and ends by it once the recipe is done (-2: what a terminal shows as
    # nothing); what must not appear is make's error line for a failed recipe
    rc, out = run_and_interrupt()
    assert rc in (0, -signal.SIGINT), out
    assert "checkpoint written" in out and "make: ***" not in out and "Traceback" not in out, out
    rc, out = run_and_interrupt()
    assert rc in (0, -signal.SIGINT) and "make: ***" not in out, out
    assert re.search(r"resumed from checkpoint \d+ at step [\d,]+", out), out


@pytest.fixture(scope="module")
def hopper_run(tmp_path_factory) -> Path:
    from proxrl import PPOConfig, TrainConfig, train

    run = tmp_path_factory.mktemp("hopper") / "hop"
    cfg = TrainConfig(
        env="Hopper-v5",
        algo="ppo",
        total_steps=128,
        num_envs=2,
        ppo=PPOConfig(num_steps=64, num_minibatches=4, num_epochs=1),
        run_dir=str(run),
        progress=False,
        tensorboard=False,
    )
    train(cfg)
    return run


@pytest.mark.slow
def test_eval_records_several_episodes_with_egl(hopper_run, tmp_path):
    p = proxrl("eval", str(hopper_run), "--episodes", "3", "--num-envs", "2", "--video", cwd=tmp_path)
    assert p.returncode == 2 and "num_envs=2" in p.stderr and "--video" in p.stderr
    _no_traceback(p)
    p = proxrl(
        "eval", str(hopper_run), "--episodes", "2", "--video", "--video-episodes", "2", cwd=tmp_path, MUJOCO_GL="egl"
    )
    if p.returncode == 2 and "rendering is not available" in p.stderr:
        _no_traceback(p)
        pytest.skip(f"no EGL rendering or moviepy here: {p.stderr.strip()}")
    assert p.returncode == 0, p.stderr
    assert len(list((hopper_run / "videos").glob("*.mp4"))) == 2


@pytest.mark.slow
def test_one_line_errors_never_tracebacks(hopper_run, tmp_path):
    run = hopper_run
    p = proxrl("plot", str(run), "--column", "episodic_retrun", "--out", str(tmp_path / "p.png"), cwd=tmp_path)
    assert p.returncode == 2 and "did you mean 'episodic_return'" in p.stderr
    _no_traceback(p)
    p = proxrl("summarize", str(tmp_path / "nowhere"), cwd=tmp_path)
    assert p.returncode == 2 and "does not exist" in p.stderr
    _no_traceback(p)
    # Ray not importable: a stub package that fails as a missing install does
    stub = tmp_path / "noray"
    (stub / "ray").mkdir(parents=True)
    (stub / "ray" / "__init__.py").write_text("raise ImportError('No module named ray (stub)')\n")
    spec = tmp_path / "s.toml"
    spec.write_text('[base]\nenv = "CartPole-v1"\ntotal_steps = 256\n')
    p = proxrl("sweep", str(spec), "--backend", "ray", cwd=tmp_path, PYTHONPATH=f"{stub}{os.pathsep}{ROOT}")
    assert p.returncode == 2 and "pip install 'proxrl[ray]'" in p.stderr
    _no_traceback(p)
    # rendering with a GL backend that fails (osmesa without libOSMesa, or any other failure): one line
    p = proxrl("eval", str(run), "--episodes", "1", "--video", cwd=tmp_path, MUJOCO_GL="osmesa")
    if p.returncode == 0:
        pytest.skip("osmesa rendering works on this machine")
    assert p.returncode == 2 and "MUJOCO_GL=egl" in p.stderr, p.stderr
    _no_traceback(p)


def test_help_is_plain_text_and_reproduce_lists_its_methods(tmp_path):
    p = proxrl("reproduce", "--help", cwd=tmp_path)
    assert p.returncode == 0
    for method in ("ppo", "pc-ppo", "pc-ppo-exact", "ppo-ent0.01", "ppo-ent0.001"):
        assert method in p.stdout
    p = proxrl("train", "--help", cwd=tmp_path)
    assert p.returncode == 0 and "``" not in p.stdout and "Box only" not in p.stdout
    assert "--env-kwargs" in p.stdout and "--import" in p.stdout and "Discrete" in p.stdout


def _wandb_records(path: Path) -> list:
    """The records of a W&B run file (a LevelDB-style log of 32 KiB blocks after a 7-byte header)."""
    import struct

    from wandb.proto import wandb_internal_pb2 as pb

    data = path.read_bytes()
    assert data[:4] == b":W&B"
    pos, block, buf, out = 7, 32768, b"", []
    while pos + 7 <= len(data):
        left = block - pos % block
        if left < 7:  # a block's tail too short for a header is padding
            pos += left
            continue
        _crc, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
        if kind == 0 and length == 0:
            pos += left
            continue
        chunk = data[pos + 7 : pos + 7 + length]
        pos += 7 + length
        buf = chunk if kind in (1, 2) else buf + chunk  # 1 full, 2 first, 3 middle, 4 last
        if kind in (1, 4):
            record = pb.Record()
            record.ParseFromString(buf)
            out.append(record)
    return out


def test_track_logs_to_weights_and_biases_offline(tmp_path):
    pytest.importorskip("wandb", reason="pip install 'proxrl[wandb]'")
    args = ["train", "--env", "CartPole-v1", "--algo", "ppo", "--total-steps", "256", *TINY, "--track"]
    args += ["--eval-every", "1", "--eval-episodes", "2"]
    p = proxrl(*args, "--run-dir", "runs/tracked", cwd=tmp_path, WANDB_MODE="offline", WANDB_SILENT="true")
    assert p.returncode == 0, p.stderr
    (run_file,) = (tmp_path / "runs/tracked/wandb").glob("offline-run-*/run-*.wandb")
    records = _wandb_records(run_file)
    kind = lambda r: r.WhichOneof("record_type")  # noqa: E731
    key = lambda i: i.key or "/".join(i.nested_key)  # noqa: E731
    history = [{key(i): json.loads(i.value_json) for i in r.history.item} for r in records if kind(r) == "history"]
    assert [h["global_step"] for h in history] == [128, 256]
    assert all("charts/episodic_return" in h and "losses/entropy" in h for h in history)
    assert all(h["eval/episodes"] == 2 and h["eval/return_mean"] > 0 for h in history)  # --eval-every 1
    (run,) = [r.run for r in records if kind(r) == "run"]
    config = {i.key: json.loads(i.value_json) for i in run.config.update}
    assert config["env"] == "CartPole-v1" and config["algo"] == "ppo" and run.display_name == "tracked"
    # the run directory is written as without tracking, with eval.csv and eval/ in TensorBoard
    run_dir = tmp_path / "runs/tracked"
    assert len(_rows(run_dir)) == 2
    with open(run_dir / "eval.csv") as fh:
        evals = list(csv.DictReader(fh))
    assert [int(r["global_step"]) for r in evals] == [128, 256] and all(r["episodes"] == "2" for r in evals)
    assert list((run_dir / "tb").glob("*.eval"))
    meta = json.loads((run_dir / "config.json").read_text())
    assert meta["config"]["checkpoint_every"] == 1  # lowered so that every evaluated iteration has a checkpoint
