"""experiments/rliable_report.py: rliable's aggregates agree with the rule's own numbers (issue 35)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy import stats

pytest.importorskip("rliable")

from experiments.rliable_report import (  # noqa: E402
    RESULTS,
    aggregate_scores,
    iqm_rliable,
    performance_profile_rliable,
    poi_rliable,
    score_matrix,
)
from proxrl.analysis import iqm, performance_profile  # noqa: E402


def test_rliable_iqm_and_difference_match_the_aggregate_report():
    data = aggregate_scores()
    for m in ("ppo", "pc-ppo"):
        pooled = np.concatenate([data[t][m] for t in data])
        assert iqm_rliable([data[t][m] for t in data]) == pytest.approx(iqm(pooled), abs=1e-12)
    diff = iqm_rliable([data[t]["pc-ppo"] for t in data]) - iqm_rliable([data[t]["ppo"] for t in data])
    stated = re.search(r"IQM of normalised scores: ([+-]\d\.\d+)", (RESULTS / "aggregate" / "REPORT.md").read_text())
    assert round(diff, 3) == pytest.approx(float(stated.group(1)), abs=5e-4)


def test_probability_of_improvement_is_mann_whitney_per_task():
    data = aggregate_scores()
    by_hand = np.mean(
        [stats.mannwhitneyu(data[t]["pc-ppo"], data[t]["ppo"]).statistic / (len(data[t]["ppo"]) ** 2) for t in data]
    )
    assert poi_rliable([data[t]["pc-ppo"] for t in data], [data[t]["ppo"] for t in data]) == pytest.approx(by_hand)


def test_profile_matches_proxrl_and_the_committed_report():
    data = aggregate_scores()
    taus = np.linspace(0, 2, 41)
    for m in ("ppo", "pc-ppo"):
        s = score_matrix(data, m)
        assert np.allclose(performance_profile_rliable(s, taus), performance_profile(s.ravel(), taus))
    report = (RESULTS / "rliable" / "REPORT.md").read_text()
    point = float(re.search(r"\| IQM difference \| (-?\d\.\d+) \|", report).group(1))
    assert point == pytest.approx(diff_point(data), abs=5e-4)


def diff_point(data) -> float:
    return iqm_rliable([data[t]["pc-ppo"] for t in data]) - iqm_rliable([data[t]["ppo"] for t in data])
