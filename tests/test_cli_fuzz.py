"""`proxrl train` with bad input (issue 20): every numeric flag, negative, zero, NaN, inf, huge and of the
wrong type, and the cases a CLI fuzz found. A value is either accepted (the command gets as far as building
the envs, which the fixture stops) or refused with a non-zero exit and a message naming the field, never
with a traceback. Every flag goes through `proxrl.cli.main(argv)` in this process (tyro's parse, the
validation, the one handler); the other values of each field go to the same checks directly (tyro's parse
costs 50 ms a call, the checks less than 1). Validation runs before any env is built or anything compiled;
only the env-failure cases build an env, one steps it, one trains (one tiny iteration), one is a subprocess."""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import subprocess
import sys
import typing
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import tyro

import proxrl.train
from proxrl import ConfigError, ProxrlError
from proxrl.cli import TrainArgs, check_train_args, main
from proxrl.config import TrainConfig, validate

ROOT = Path(__file__).resolve().parents[1]
COMMON = ["train", "--env", "Pendulum-v1", "--no-save", "--no-progress", "--no-tensorboard", "--num-envs", "2"]
BASE = [*COMMON, "--total-steps", "128", "--ppo.num-steps", "64", "--ppo.num-minibatches", "4", "--ppo.num-epochs", "1"]
"""A valid, tiny pc-ppo run on Pendulum-v1; the flag under test comes after (the last occurrence wins)."""
BASE_A2C = [*COMMON, "--algo", "a2c", "--total-steps", "128", "--a2c.num-steps", "64"]
"""The same for A2C (whose run refuses ppo.* settings, and PPO's a2c.* ones)."""


class Reached(Exception):  # noqa: N818 - not an error: the run got past validation
    """Raised instead of building the envs: every check before them passed."""


def _numeric_kind(hint: typing.Any) -> type | None:
    if hint in (int, float):
        return hint
    args = typing.get_args(hint)
    if typing.get_origin(hint) is tuple and args[:1] == (int,):
        return int  # policy.hidden_sizes: one width per value
    return int if int in args else None  # int | Literal["auto"] (env_processes)


def numeric_flags(cls: type = TrainArgs, prefix: str = "") -> list[tuple[str, str, type]]:
    """(field path, command-line flag, int or float) of every numeric setting of `proxrl train`: the
    command's own (--eval-every, ...) and TrainConfig's (its sections as --ppo.*, --policy.*, ...)."""
    out = []
    hints = typing.get_type_hints(cls, include_extras=False)
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if hint is TrainConfig:  # tyro.conf.arg(name=""): its fields are top-level flags
            out += numeric_flags(TrainConfig, "")
        elif dataclasses.is_dataclass(hint):
            out += numeric_flags(hint, f"{prefix}{f.name}.")
        elif (kind := _numeric_kind(hint)) is not None:
            path = prefix + f.name
            out.append((path, "--" + path.replace("_", "-"), kind))
    return out


FLAGS = numeric_flags()
ON_THE_COMMAND_LINE = {int: ["nan"], float: ["abc", "nan"]}
"""Given to ``proxrl train`` for every flag of the kind: of the wrong type (tyro refuses it; NaN, for an int
flag) and NaN (a float flag's validation refuses it): refused, without a traceback."""
REFUSED = {
    int: [2**31, -(2**31) - 1, 10**20, 1.5, math.nan, "7", True],
    float: [math.nan, math.inf, -math.inf, 1e39, "0.1", None],
}
"""Refused by the validation of every field of the kind: not finite, beyond int32 (total_steps: int64) or
float32, of the wrong type (in the Python API)."""
WIDE_INTS = {"total_steps": 2**63}
"""Integer fields whose bound is not int32: the value just above theirs replaces 2**31."""
EITHER = {int: [-1, 0], float: [-1.0, 0.0, 1e30]}
"""Accepted or refused by each field's own range, with a ConfigError naming it."""


@pytest.fixture
def run(monkeypatch, capsys):
    """``run(*flags) -> ("accepted" | "refused", exit code, stdout + stderr)``: ``main(BASE + flags)`` with the
    env construction replaced by :class:`Reached`."""

    def reached(*args, **kwargs):
        raise Reached

    monkeypatch.setattr(proxrl.train, "build_vec_env", reached)

    def call(*flags: str, base: list[str] = BASE) -> tuple[str, int, str]:
        try:
            code = main([*base, *flags])
        except Reached:
            out = capsys.readouterr()
            return "accepted", 0, out.out + out.err
        except SystemExit as e:  # tyro's usage error
            code = e.code
        out = capsys.readouterr()
        return "refused", code, out.out + out.err

    return call


def _assert_clean_refusal(code: int, text: str, path: str, flag: str) -> None:
    assert code != 0, text
    assert "Traceback" not in text and "nrecognized" not in text, text
    assert path in text or flag in text, f"the message does not name {path}: {text}"
    errors = [line for line in text.splitlines() if line.startswith("proxrl: error:")]
    if errors:  # proxrl's own message (tyro's usage errors are its boxed help)
        assert len(errors) == 1 and errors[0].startswith(f"proxrl: error: {path}="), text


def test_every_numeric_flag_is_enumerated():
    paths = {p for p, _, _ in FLAGS}
    expected = {"eval_every", "total_steps", "ppo.num_epochs", "a2c.adam_eps", "policy.hidden_sizes"}
    assert expected | {"proximity.k", "exact.tol", "env_processes", "checkpoint_seconds"} <= paths
    assert len(FLAGS) >= 45


@pytest.mark.parametrize("path, flag, kind", FLAGS, ids=[p for p, _, _ in FLAGS])
def test_numeric_flag_refuses_a_wrong_type_and_nan_without_a_traceback(run, path, flag, kind):
    base = BASE_A2C if path.startswith("a2c.") else BASE
    for value in ON_THE_COMMAND_LINE[kind]:
        status, code, text = run(f"{flag}={value}", base=base)
        assert status == "refused", f"{flag}={value} was accepted"
        _assert_clean_refusal(code, text, path, flag)


@pytest.mark.parametrize("path, flag, kind", FLAGS, ids=[p for p, _, _ in FLAGS])
def test_numeric_field_refuses_inf_huge_and_wrong_types_naming_it(path, flag, kind):
    """On the validation ``proxrl train`` runs (without tyro's parse: milliseconds per value)."""
    for value in REFUSED[kind]:
        value = WIDE_INTS.get(path, value) if value == 2**31 else value
        with pytest.raises(ConfigError) as e:
            _check(path, value)
        assert e.value.field == path and str(e.value).startswith(f"{path}=") and "\n" not in str(e.value)


@pytest.mark.parametrize("path, flag, kind", FLAGS, ids=[p for p, _, _ in FLAGS])
def test_numeric_field_negative_zero_and_large_are_accepted_or_named(path, flag, kind):
    """The values a field's own range decides; a refusal names the field."""
    for value in EITHER[kind]:
        try:
            _check(path, value)
        except ConfigError as e:
            assert e.field == path and str(e).startswith(f"{path}=") and "\n" not in str(e), str(e)


def _check(path: str, value: typing.Any) -> None:
    """The checks of ``proxrl train`` before the envs (the command's own, then the config's) of BASE (or
    BASE_A2C) with the field at ``path`` set to ``value``."""
    args = _with(_parsed("a2c" if path.startswith("a2c.") else "ppo"), path, value)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. proximity.decay=0: 'the constraint has no effect'
        check_train_args(args)
        validate(args.config)


@functools.cache
def _parsed(algo: str) -> TrainArgs:
    """The TrainArgs of BASE (or BASE_A2C), parsed once."""
    return tyro.cli(TrainArgs, args=(BASE_A2C if algo == "a2c" else BASE)[1:])


def _with(obj: typing.Any, path: str, value: typing.Any) -> typing.Any:
    """``obj`` with the field at the dotted ``path`` set to ``value`` (TrainConfig's fields through .config;
    one width for policy.hidden_sizes)."""
    head, _, rest = path.partition(".")
    if not hasattr(obj, head):
        return dataclasses.replace(obj, config=_with(obj.config, path, value))
    if rest:
        return dataclasses.replace(obj, **{head: _with(getattr(obj, head), rest, value)})
    return dataclasses.replace(obj, **{head: (value,) if isinstance(getattr(obj, head), tuple) else value})


@pytest.mark.parametrize(
    "flags, field, fragment",
    [
        (["--ppo.num-epochs", "1000000000"], "ppo.num_epochs", "int32"),
        (["--policy.hidden-sizes", "3000000", "3000000"], "policy.hidden_sizes", "GB of memory"),
        (["--ppo.clip-coef", "1e30"], "ppo.clip_coef", r"(0.0, 1.0]"),
        (["--ppo.adam-eps", "1e30"], "ppo.adam_eps", r"(0.0, 1.0]"),
        (["--a2c.adam-eps", "1e30"], "a2c.adam_eps", r"(0.0, 1.0]"),
        (["--policy.log-std-init", "1e30"], "policy.log_std_init", "[-20.0, 20.0]"),
        (["--ppo.learning-rate", "1e39"], "ppo.learning_rate", "float32"),
        (["--env", "nomodule:Foo-v0"], "env", "'nomodule', which could not be imported"),
        (["--env", "Pendulum-v9"], "env", "did you mean 'Pendulum-v1'"),
        (["--algo", "ppo", "--proximity.statistic", "bogus"], "proximity.statistic", "must be a registered statistic"),
        (["--algo", "ppo", "--proximity.k", "-1"], "proximity.k", "must be in"),
        (["--eval-episodes", "0"], "eval_episodes", "must be an integer in [1,"),
    ],
)
def test_cases_the_fuzz_found_are_one_line_errors(run, flags, field, fragment):
    status, code, text = run(*flags, base=BASE_A2C if field.startswith("a2c.") else BASE)
    assert status == "refused" and code == 2, text
    _assert_clean_refusal(code, text, field, "--" + field.replace("_", "-"))
    assert fragment in text, text


def test_a_network_larger_than_the_machine_is_refused_with_the_estimate(run, monkeypatch):
    monkeypatch.setattr("proxrl.config.machine_memory", lambda: 16 * 10**9)
    big = ["--num-envs", "8", "--ppo.num-steps", "256", "--total-steps", "2048"]  # the defaults' batch
    status, code, text = run("--policy.hidden-sizes", "3000000", *big)
    assert status == "refused", text
    _assert_clean_refusal(code, text, "policy.hidden_sizes", "--policy.hidden-sizes")
    assert "needs at least" in text and "this machine has 16.0 GB" in text and "activations" in text
    monkeypatch.setattr("proxrl.config.machine_memory", lambda: 10**15)
    assert run("--policy.hidden-sizes", "3000000")[0] == "accepted"


@pytest.mark.parametrize("where", ["file", "under_file", "proc"])
def test_run_dirs_that_cannot_hold_a_run_are_one_line_errors(run, tmp_path, where):
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder\n")
    path, reason = {
        "file": (a_file, "is a file, not a directory"),
        "under_file": (a_file / "run", f"{a_file} is a file"),
        "proc": (Path("/proc/proxrl-no-such-pid/run"), "cannot be created"),
    }[where]
    if where == "proc" and not Path("/proc/self").is_dir():
        pytest.skip("no /proc on this system")
    status, code, text = run("--save", "--run-dir", str(path))
    assert status == "refused" and code == 2, text
    assert text.strip().splitlines()[-1].startswith(f"proxrl: error: run_dir='{path}' is invalid: "), text
    assert reason in text and "Traceback" not in text, text
    assert not (tmp_path / "a_file" / "run").exists() and a_file.is_file()


def test_a_creatable_run_dir_is_accepted_and_not_left_behind_by_the_check(run, tmp_path):
    assert run("--save", "--run-dir", str(tmp_path / "new" / "run"))[0] == "accepted"
    assert not (tmp_path / "new").exists()


# --- errors raised inside an environment (these build real, tiny envs)


class _StepFails(gym.Env):
    """Pendulum-sized env whose 5th step raises, as a user's simulator might."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self) -> None:
        self.steps = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(3, np.float32), {}

    def step(self, action):
        self.steps += 1
        if self.steps == 5:
            raise RuntimeError("the simulator lost its state")
        return np.zeros(3, np.float32), 0.0, False, False, {}


def _missing_dependency(**kwargs):
    raise gym.error.DependencyNotInstalled('Box2D is not installed, run `pip install "gymnasium[box2d]"`')


def _constructor_fails(**kwargs):
    raise ValueError("no such track")


@pytest.fixture
def user_envs():
    ids = {"ProxrlFuzzStepFails-v0": _StepFails, "ProxrlFuzzNoDep-v0": _missing_dependency}
    ids["ProxrlFuzzBadInit-v0"] = _constructor_fails
    for env_id, entry in ids.items():
        gym.register(env_id, entry_point=entry, max_episode_steps=200)
    yield
    for env_id in ids:
        gym.registry.pop(env_id, None)


@pytest.mark.parametrize(
    "env_id, fragment",
    [
        ("ProxrlFuzzNoDep-v0", "needs an optional dependency that is not installed: Box2D is not installed"),
        ("ProxrlFuzzBadInit-v0", "could not be created: ValueError: no such track"),
        ("ProxrlFuzzStepFails-v0", "failed at step 4: RuntimeError: the simulator lost its state"),
    ],
)
def test_an_error_inside_the_environment_is_one_line_naming_it(user_envs, capsys, env_id, fragment):
    base = [a if a != "Pendulum-v1" else env_id for a in BASE]
    code = main([*base, "--num-envs", "1", "--policy.hidden-sizes", "4", "--algo", "ppo"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith(f"proxrl: error: environment {env_id} {fragment}"), err


def test_lunar_lander_without_box2d_is_one_line(capsys):
    try:
        import Box2D  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("Box2D is installed")
    code = main([*BASE, "--env", "LunarLander-v3"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err, err
    assert "proxrl: error: environment LunarLander-v3 needs an optional dependency" in err


def test_a_model_error_is_one_line_with_its_likely_cause(capsys):
    tiny = [*BASE, "--algo", "ppo", "--num-envs", "1", "--ppo.num-steps", "32", "--ppo.num-minibatches", "2"]
    code = main([*tiny, "--total-steps", "32", "--policy.hidden-sizes", "4", "--ppo.learning-rate", "1e30"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err, err
    line = err.strip().splitlines()[-1]
    assert line.startswith("proxrl: error: the model produced a non-finite"), err
    assert "likely cause: ppo.learning_rate=1e+30" in line


def test_debug_flag_and_env_var_show_the_traceback(monkeypatch, capsys):
    with pytest.raises(ConfigError, match="ppo.clip_coef"):
        main([*BASE, "--ppo.clip-coef", "2", "--debug"])
    monkeypatch.setenv("PROXRL_DEBUG", "1")
    with pytest.raises(ProxrlError):
        main([*BASE, "--ppo.clip-coef", "2"])
    monkeypatch.setenv("PROXRL_DEBUG", "0")
    assert main([*BASE, "--ppo.clip-coef", "2"]) == 2
    assert capsys.readouterr().err.startswith("proxrl: error: ppo.clip_coef=2.0")


FUZZ_ENV = """
import gymnasium as gym


def make(**kwargs):
    raise ValueError("no such track")


gym.register("FuzzBadInit-v0", entry_point=make, max_episode_steps=200)
"""


def test_the_command_prints_no_traceback(tmp_path):
    """The real entry point in a subprocess: a user's env, named by a module-qualified id of a module in
    the current directory, fails in its constructor; stderr has the one line and no traceback."""
    (tmp_path / "fuzzenv.py").write_text(FUZZ_ENV)
    env = {k: v for k, v in os.environ.items() if k != "PROXRL_DEBUG"} | {"PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "proxrl.cli", *BASE, "--env", "fuzzenv:FuzzBadInit-v0"]
    p = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    expected = "environment fuzzenv:FuzzBadInit-v0 could not be created: ValueError: no such track"
    assert p.stderr.strip().splitlines()[-1] == f"proxrl: error: {expected}", p.stderr
