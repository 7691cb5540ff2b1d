"""Exact resume, SIGTERM checkpoints and crash safety (SIGKILL at random moments)."""

import csv
import random
import signal
import subprocess
import sys
import textwrap
import time

import jax
import numpy as np
import pytest

from proxrl import ConstraintConfig, PPOConfig, TrainConfig, train
from proxrl.checkpoint import latest_checkpoint, load_checkpoint
from proxrl.config import ConfigError, to_dict
from proxrl.train import resume

TIME = {"sps", "time"}


def _hopper(run_dir, algo="ppo", iterations=4, **kw):
    return TrainConfig(
        env="Hopper-v5",
        algo=algo,
        total_steps=iterations * 2 * 64,
        num_envs=2,
        ppo=PPOConfig(num_steps=64, num_minibatches=4, num_epochs=2),
        proximity=ConstraintConfig(anchor="ema", decay=0.9, k=0.5),
        run_dir=str(run_dir),
        progress=False,
        tensorboard=False,
        checkpoint_every=1,
        **kw,
    )


def _rows(run_dir):
    with open(run_dir / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIME} for r in csv.DictReader(fh)]


def _run_script(cfg, body):
    code = textwrap.dedent(
        f"""
        import os, signal
        from proxrl.config import from_dict
        from proxrl.train import train
        cfg = from_dict({to_dict(cfg)!r})
        {body}
        """
    )
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "pc-ppo"])
def test_interrupt_and_resume_in_a_fresh_process_is_bit_identical(tmp_path, algo):
    straight = train(_hopper(tmp_path / "straight", algo))
    cfg = _hopper(tmp_path / "split", algo)
    # a fresh process trains 2 of the 4 iterations, then SIGTERM asks it to stop
    proc = _run_script(
        cfg, "train(cfg, callback=lambda it, row: os.kill(os.getpid(), signal.SIGTERM) if it == 1 else None)"
    )
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err.decode()
    assert load_checkpoint(latest_checkpoint(tmp_path / "split" / "checkpoints"))["meta"]["iteration"] == 2
    assert len(_rows(tmp_path / "split")) == 2
    resumed = resume(tmp_path / "split")
    assert _rows(tmp_path / "split") == _rows(tmp_path / "straight")
    for a, b in zip(jax.tree.leaves(straight.learner), jax.tree.leaves(resumed.learner), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(straight.normalizer.obs_rms.var, resumed.normalizer.obs_rms.var)
    assert [m["iteration"] for m in resumed.metrics] == [1, 2, 3, 4]


def test_metrics_rows_after_the_last_checkpoint_are_dropped_on_resume(tmp_path):
    cfg = _hopper(tmp_path / "r", iterations=3)
    cfg.checkpoint_every = 2
    proc = _run_script(cfg, "train(cfg, callback=lambda it, row: os.kill(os.getpid(), 9) if it == 2 else None)")
    proc.communicate(timeout=300)
    assert proc.returncode == -9
    assert len(_rows(tmp_path / "r")) == 3  # row 3 written, its checkpoint not
    resume(tmp_path / "r")
    rows = _rows(tmp_path / "r")
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]


@pytest.mark.slow
def test_sigkill_at_random_moments_leaves_a_loadable_checkpoint_and_clean_metrics(tmp_path):
    rng = random.Random(0)
    cfg = _hopper(tmp_path / "r", iterations=12)
    for trial in range(3):
        proc = _run_script(cfg, "train(cfg, resume=%s)" % ("True" if trial else "False"))
        time.sleep(rng.uniform(4.0, 9.0))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        path = latest_checkpoint(tmp_path / "r" / "checkpoints")
        if path is None:
            continue  # killed before the first checkpoint
        ck = load_checkpoint(path)
        rows = _rows(tmp_path / "r")
        its = [int(r["iteration"]) for r in rows]
        assert its == list(range(1, len(its) + 1))
        assert all(
            len(r) == len(rows[0]) and all(v != "" for k, v in r.items() if k != "episodic_return") for r in rows
        )
        assert ck["meta"]["iteration"] <= len(its)
        if latest_checkpoint(tmp_path / "r" / "checkpoints") and ck["meta"]["iteration"] == 12:
            break
    result = resume(tmp_path / "r") if latest_checkpoint(tmp_path / "r" / "checkpoints") else train(cfg)
    its = [int(r["iteration"]) for r in _rows(tmp_path / "r")]
    assert its == list(range(1, 13))
    assert result.metrics[-1]["iteration"] == 12


def test_new_run_refuses_a_directory_holding_a_run(tmp_path):
    train(_hopper(tmp_path / "r", iterations=1))
    with pytest.raises(ConfigError, match="already holds a run"):
        train(_hopper(tmp_path / "r", iterations=1))


def test_checkpoint_for_other_spaces_is_refused(tmp_path):
    train(_hopper(tmp_path / "r", iterations=1))
    other = _hopper(tmp_path / "r", iterations=2)
    other.env = "Walker2d-v5"
    from proxrl.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match=r"observation space Box.*\(11,\).*but the environment has Box.*\(17,\)"):
        train(other, resume=True)


def test_a_row_torn_by_a_kill_is_dropped_even_if_its_iteration_field_survived(tmp_path):
    from proxrl.rundir import truncate_metrics

    path = tmp_path / "metrics.csv"
    path.write_text("global_step,iteration,loss\n512,1,0.5\n1024,2,0.25\n1536,3,0.1\n2048,1")  # torn "2048,12,..."
    rows = truncate_metrics(path, 3)
    assert [r["iteration"] for r in rows] == [1.0, 2.0, 3.0]
    assert path.read_text().splitlines() == ["global_step,iteration,loss", "512,1,0.5", "1024,2,0.25", "1536,3,0.1"]
