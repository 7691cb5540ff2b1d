"""Start-up (issue 36): the command line answers ``--help`` and argument errors without importing JAX and
the other heavy packages, and the env workers start while the trainer goes on.

Each check runs in a fresh interpreter (what a user's ``proxrl ...`` is) and reads ``sys.modules`` after the
command has answered.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("jax", "jaxlib", "flax", "optax", "mujoco", "gymnasium", "matplotlib", "torch", "tensorboard", "wandb")

_PROBE = """
import contextlib, io, json, sys
import proxrl.cli
out, err = io.StringIO(), io.StringIO()
with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
    try:
        status = proxrl.cli.main(json.loads(sys.argv[1]))
    except SystemExit as e:  # tyro exits for --help and usage errors
        status = e.code
heavy = json.loads(sys.argv[2])
print(json.dumps({"status": status, "loaded": [m for m in heavy if m in sys.modules],
                  "out": out.getvalue()[:3000], "err": err.getvalue()[:3000]}))
"""


def _probe(argv: list[str], heavy: tuple[str, ...] = HEAVY) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PROXRL_")}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    r = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(argv), json.dumps(heavy)],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["train", "--help"],
        ["resume", "--help"],
        ["eval", "--help"],
        ["plot", "--help"],
        ["sweep", "--help"],
        ["reproduce", "--help"],
        ["summarize", "--help"],
    ],
)
def test_help_imports_no_heavy_package(argv):
    got = _probe(argv)
    assert got["status"] == 0 and "usage" in got["out"].lower(), got
    assert got["loaded"] == [], got["loaded"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["trian"], "unrecognized"),  # a mistyped subcommand: tyro's error
        (["train", "--no-such-flag"], "no-such-flag"),
        (["train", "--num-envs", "many"], "many"),
        (["eval", "/no/such/run"], "does not exist"),
        (["resume", "/no/such/run"], "does not exist"),
        (["summarize", "/no/such/sweep"], "does not exist"),
        (["sweep", "/no/such/spec.toml"], "readable toml"),
    ],
)
def test_argument_errors_import_no_jax(argv, message):
    got = _probe(argv)
    assert got["status"] == 2, got
    assert message in (got["out"] + got["err"]).lower(), got
    assert [m for m in got["loaded"] if m in ("jax", "jaxlib", "flax", "optax", "torch")] == [], got["loaded"]


def test_the_probe_sees_jax_when_a_command_runs_it():
    """Not vacuous: a command that trains does import JAX (and the probe reports it)."""
    tiny = ["--total-steps", "64", "--num-envs", "1", "--ppo.num-steps", "64", "--ppo.num-minibatches", "1"]
    got = _probe(["train", "--env", "CartPole-v1", *tiny, "--ppo.num-epochs", "1", "--no-save", "--no-progress"])
    assert got["status"] == 0, got
    assert {"jax", "flax", "optax", "gymnasium"} <= set(got["loaded"]), got["loaded"]


def test_stop_now_is_one_class():
    """StopNow lives in the leaf proxrl.errors (the command line catches it without importing the loop); the
    loop raises the same class."""
    import proxrl.errors
    import proxrl.loop

    assert proxrl.loop.StopNow is proxrl.errors.StopNow
    assert issubclass(proxrl.errors.StopNow, KeyboardInterrupt)


def test_env_workers_start_while_the_parent_goes_on():
    """ProcessVectorEnv returns without waiting for its workers to start (they import MuJoCo and build their envs
    while the trainer builds its learner); the first request waits for them, and a worker that died before it
    answered is named then."""
    import signal

    import numpy as np

    from proxrl.env_workers import EnvWorkerError, ProcessVectorEnv

    envs = ProcessVectorEnv("Hopper-v5", 4, 2)
    try:
        assert envs.workers[0]._ready is False  # not waited for yet
        obs, _ = envs.reset(seed=0)
        assert obs.shape == (4, 11) and envs.workers[0]._ready
        assert envs.step(np.zeros((4, 3), np.float32))[0].shape == (4, 11)
    finally:
        envs.close()
    envs = ProcessVectorEnv("Hopper-v5", 4, 2)
    try:
        os.kill(envs.workers[0].proc.pid, signal.SIGKILL)
        envs.workers[0].proc.wait()
        with pytest.raises(EnvWorkerError, match="env worker for envs 2-3 of Hopper-v5 exited"):
            envs.reset(seed=0)
    finally:
        envs.close()
