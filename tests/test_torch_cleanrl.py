"""examples/cleanrl_pc_ppo.py runs a few hundred steps, writes TensorBoard events, and its anchor and penalty move."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("tyro")
pytest.importorskip("tensorboard")

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_cleanrl_example_runs_and_logs(tmp_path):
    cmd = [sys.executable, str(ROOT / "examples" / "cleanrl_pc_ppo.py"), "--env-id", "Pendulum-v1"]
    cmd += ["--total-timesteps", "512", "--num-steps", "64", "--num-envs", "1", "--num-minibatches", "4"]
    cmd += ["--prox-k", "0.1", "--run-dir", str(tmp_path)]
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    subprocess.run(cmd, check=True, env=env, cwd=tmp_path, timeout=300)
    (run,) = list(tmp_path.iterdir())
    ea = EventAccumulator(str(run))
    ea.Reload()
    tags = set(ea.Tags()["scalars"])
    for key in ("statistic", "anchor", "distance", "penalty", "k"):
        assert f"proximity/entropy/{key}" in tags
    assert {"charts/episodic_return", "losses/value_loss"} <= tags
    anchor = [e.value for e in ea.Scalars("proximity/entropy/anchor")]
    penalty = [e.value for e in ea.Scalars("proximity/entropy/penalty")]
    assert len(anchor) == 8
    assert anchor[-1] != anchor[0]  # the EMA anchor followed the parameters
    assert max(penalty) > 0.0
