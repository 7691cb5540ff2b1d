"""A miniature reproduction: every file, the right columns, resumable without doing a run twice."""

import csv
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from proxrl.analysis import bootstrap_ci, bootstrap_diff_ci, collapsed, iqm, sign_test
from proxrl.runsets.reproduce import HOPPER_METHODS

SCRIPT = textwrap.dedent(
    """
    import sys
    from proxrl.runsets.reproduce import reproduce_hopper
    from tests.conftest import small_config
    base = small_config(total_steps=1024, checkpoint_every=1)
    reproduce_hopper(seeds=1, total_steps=1024, out=sys.argv[1], runs_dir=sys.argv[2], workers=2,
                     env="InvertedPendulum-v5", base=base)
    """
)


def _reproduce(out, runs):
    return subprocess.Popen(
        [sys.executable, "-c", SCRIPT, str(out), str(runs)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


@pytest.mark.slow
def test_miniature_reproduction_writes_everything_and_resumes(tmp_path):
    out, runs = tmp_path / "out", tmp_path / "runs"
    first = _reproduce(out, runs)
    # let some of its 5 runs (one seed per method) finish, then kill the whole reproduction
    deadline = time.time() + 240
    while time.time() < deadline and len(list(runs.glob("*/checkpoints/ckpt_00000004.msgpack"))) < 2:
        time.sleep(0.5)
    os.killpg(first.pid, signal.SIGKILL)
    log1 = first.communicate()[0]
    done_first = {p.parent.parent.name for p in runs.glob("*/checkpoints/ckpt_00000004.msgpack")}
    assert done_first, log1
    second = _reproduce(out, runs)
    log2 = second.communicate(timeout=600)[0]
    assert second.returncode == 0, log2
    trained_again = [d for d in done_first if f"{d.rsplit('_seed', 1)[0]} seed {d[-1]}: trained" in log2]
    assert not trained_again, log2
    assert f"{len(done_first)}/5 runs already done" in log2 or "runs already done" in log2
    for name in ["fig1_reward.png", "fig2_entropy.png", "fig3_entropy_bonus.png", "summary.csv", "REPORT.md"]:
        assert (out / name).stat().st_size > 0, name
    for method in HOPPER_METHODS:
        for seed in range(1):
            with open(out / f"{method}_seed{seed}.csv") as fh:
                rows = list(csv.DictReader(fh))
            assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4], (method, seed)
            assert {"episodic_return", "entropy", "log_std", "global_step"} <= set(rows[0])
    with open(out / "summary.csv") as fh:
        summary = list(csv.DictReader(fh))
    assert [r["method"] for r in summary] == list(HOPPER_METHODS)
    assert {
        "final_mean",
        "final_iqm",
        "final_ci_lo",
        "final_ci_hi",
        "auc",
        "collapses",
        "final_entropy",
        "final_std_across_seeds",
    } <= set(summary[0])
    report = (out / "REPORT.md").read_text()
    # 1 seed: the table and the curves, but no verdicts (test_experiments_without_traps checks 3 seeds)
    assert "No verdicts: 1 seed(s) per method" in report and "more stably" not in report


def test_bootstrap_ci_against_hand_computation():
    assert bootstrap_ci(np.array([3.0, 3.0, 3.0])) == (3.0, 3.0)
    # two samples {0, 1}: resampled means are 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4
    lo, hi = bootstrap_ci(np.array([0.0, 1.0]))
    assert (lo, hi) == (0.0, 1.0)
    lo, hi = bootstrap_ci(np.array([0.0, 1.0]), level=0.4)  # 30% and 70% quantiles: both 0.5
    assert (lo, hi) == (0.5, 0.5)
    x = np.random.default_rng(1).normal(10.0, 2.0, 400)
    lo, hi = bootstrap_ci(x)
    half = 1.96 * x.std() / np.sqrt(len(x))  # normal approximation
    assert abs(lo - (x.mean() - half)) < 0.05 and abs(hi - (x.mean() + half)) < 0.05
    lo, hi = bootstrap_diff_ci(np.array([5.0, 5.0]), np.array([2.0, 2.0]))
    assert (lo, hi) == (3.0, 3.0)


def test_sign_test_against_hand_computation():
    # 9 of 9 cells won: p = 2 * (1/2)^9; 0 of 9 is as extreme
    assert sign_test(9, 9) == pytest.approx(2 / 512)
    assert sign_test(0, 9) == pytest.approx(2 / 512)
    # 7 of 9: P(X >= 7) = (36 + 9 + 1) / 512, doubled
    assert sign_test(7, 9) == pytest.approx(2 * 46 / 512)
    # a balanced count is capped at 1
    assert sign_test(2, 4) == 1.0
    # against scipy-free sampling of the same null
    rng = np.random.default_rng(0)
    x = rng.binomial(8, 0.5, 200_000)
    assert sign_test(1, 8) == pytest.approx(np.mean((x <= 1) | (x >= 7)), abs=3e-3)
    with pytest.raises(ValueError, match="wins=5"):
        sign_test(5, 4)


def test_iqm_and_collapse_by_hand():
    assert iqm(np.array([0.0, 1.0, 2.0, 3.0, 100.0, -100.0, 1.5, 2.5])) == pytest.approx((1.0 + 1.5 + 2.0 + 2.5) / 4)
    assert collapsed(np.array([100.0, 1000.0, 400.0, 300.0]))
    assert not collapsed(np.array([100.0, 1000.0, 400.0, 900.0]))  # recovered
    assert not collapsed(np.array([100.0, 1000.0, 800.0, 700.0]))  # never below half


def test_a_run_saved_before_a_config_field_existed_still_counts_as_the_same_run():
    from proxrl.config import TrainConfig, to_dict
    from proxrl.runsets.runset import _same_run

    cfg = TrainConfig(algo="ppo", run_dir="a")
    saved = to_dict(TrainConfig(algo="ppo", run_dir="b", progress=False))
    del saved["nonfinite"]  # a field added later, at its default
    assert _same_run(saved, cfg)
    saved["ppo"]["learning_rate"] = 1e-3
    assert not _same_run(saved, cfg)
