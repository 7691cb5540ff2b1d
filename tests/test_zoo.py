"""`python -m proxrl.zoo` (issue 34): PC-PPO through the RL Baselines3 Zoo's own train and enjoy, a few thousand
steps of CartPole-v1 (rl-zoo3 is a test extra; skipped where it is not installed).

Importing ``rl_zoo3`` replaces Gymnasium's ``TimeLimit`` in the whole process (``rl_zoo3.gym_patches``), which
changes when episodes are truncated. So the zoo runs in a subprocess here, as ``python -m proxrl.zoo`` does,
and never in the test process: in it, every later Gymnasium env would be truncated the zoo's way (it made
the bit-identity tests of proxrl's own vector envs fail when this file imported the zoo).
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

if importlib.util.find_spec("rl_zoo3") is None or importlib.util.find_spec("stable_baselines3") is None:
    pytest.skip("rl-zoo3 and stable-baselines3 are test extras (pip install 'proxrl[zoo]')", allow_module_level=True)

ROOT = Path(__file__).resolve().parents[1]


def _python(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_the_zoo_trains_and_enjoys_pcppo(tmp_path):
    small = ["--hyperparams", "n_envs:2", "n_steps:256", "n_epochs:1", "batch_size:128"]
    argv = ["--algo", "pcppo", "--env", "CartPole-v1", "-f", "logs", "--seed", "0"]
    out = _python(["-m", "proxrl.zoo", "train", *argv, "-n", "2048", *small], tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    run = tmp_path / "logs" / "pcppo" / "CartPole-v1_1"
    assert (run / "CartPole-v1.zip").is_file()
    assert "ppo.yml" in (run / "CartPole-v1" / "args.yml").read_text()  # the zoo's PPO hyperparameters
    check = (
        "import rl_zoo3.utils; from proxrl import zoo; from proxrl.sb3 import PCPPO; zoo.register(); "
        "assert rl_zoo3.utils.ALGOS['pcppo'] is PCPPO; "
        "m = PCPPO.load('logs/pcppo/CartPole-v1_1/CartPole-v1.zip'); "
        "assert type(m) is PCPPO and m.num_timesteps >= 2048; print('ok')"
    )
    out = _python(["-c", check], tmp_path)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-3000:]
    out = _python(["-m", "proxrl.zoo", "enjoy", *argv, "-n", "300", "--no-render"], tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "Loading logs/pcppo/CartPole-v1_1/CartPole-v1.zip" in out.stdout and "Mean reward" in out.stdout


def test_an_unknown_script_is_one_line(tmp_path):
    out = _python(["-m", "proxrl.zoo", "plot"], tmp_path)
    assert out.returncode == 2
    assert out.stderr.startswith("proxrl: error: usage: python -m proxrl.zoo train|enjoy")


def test_the_test_process_keeps_gymnasiums_own_time_limit():
    """No test module imported the zoo into this process (its TimeLimit patch would change truncation)."""
    import gymnasium

    assert "rl_zoo3" not in sys.modules
    assert gymnasium.wrappers.TimeLimit.__module__.startswith("gymnasium.")
