"""experiments/verdicts.py recomputes claims from the committed CSVs: two of them checked by an independent route."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from experiments.verdicts import RESULTS, claims, evaluate


def _claim(text_start: str):
    return next(c for c in claims() if c.text.startswith(text_start))


def test_halfcheetah_1m_holds_and_matches_scipy():
    e = evaluate(_claim("HalfCheetah 1M: PC-PPO's return above"))
    a, b = e["a"], e["b"]
    assert len(a) == 10 and (a - b).mean() == pytest.approx(846, abs=1)
    r = stats.ttest_rel(a, b)
    assert e["v"]["p_t"] == pytest.approx(r.pvalue, rel=1e-9)
    ci = r.confidence_interval(0.95)
    assert e["v"]["ci"][0] <= ci.low + 1e-9 and e["v"]["ci"][1] >= ci.high - 1e-9  # the envelope holds the t-interval
    ref = stats.permutation_test((a - b,), np.mean, permutation_type="samples", n_resamples=np.inf).pvalue
    assert e["v"]["p_perm"] == pytest.approx(ref, rel=1e-9)
    assert e["new"] == "holds"


def test_five_seed_3m_claim_is_inconclusive_and_cartpole_is_at_the_ceiling():
    e = evaluate(_claim("HalfCheetah 3M: PC-PPO's return above"))
    assert len(e["a"]) == 5 and e["v"]["p_perm"] >= 0.0625 - 1e-12 and e["new"] == "inconclusive"
    c = evaluate(_claim("CartPole-v1"))
    assert c["new"].startswith("uninformative") and (RESULTS / "discrete" / "CartPole-v1").is_dir()


def test_sb3_replication_rows_agree_with_the_replications_own_report():
    """The SB3 claims, recomputed here, give the numbers experiments/sb3_replication.py wrote into its REPORT."""
    import re

    from experiments.verdicts import replications

    report = (RESULTS / "sb3" / "REPORT.md").read_text()
    stated = re.findall(r"([+-]\d+), 95% CI \[(-?\d+), (-?\d+)\], permutation p = (0\.\d+)", report)
    assert len(stated) == 2  # HalfCheetah, then Hopper
    rows = [evaluate(c) for c in replications() if c.measure == "return"]
    assert [c.folder for c in replications() if c.measure == "return"] == ["sb3/HalfCheetah-v5", "sb3/Hopper-v5"]
    for e, (diff, lo, hi, p) in zip(rows, stated, strict=True):
        v = e["v"]
        assert round(v["diff"]) == int(diff) and (round(v["ci"][0]), round(v["ci"][1])) == (int(lo), int(hi))
        assert v["p_perm"] == pytest.approx(float(p), abs=5e-4)
        assert e["new"] == "inconclusive" and len(e["a"]) == 10
