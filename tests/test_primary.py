"""experiments/primary.py and experiments/power.py (issue 35): the stability measure, the looks' boundaries and
the committed variances the power analysis starts from."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from experiments.power import obf_bounds, pair_diffs
from experiments.primary import max_drawdown, smoothed_return


def test_smoothed_return_and_drawdown_by_hand():
    steps = np.arange(1, 11) * 50.0  # 50, 100, ..., 500
    rets = np.array([0, 10, 20, np.nan, 40, 10, 10, 60, 50, 50], float)
    t, s = smoothed_return(steps, rets, window=100)
    # at step t the mean of the finite returns logged in (t - 100, t]
    by_hand = []
    for ti in steps:
        if ti < 100:
            continue
        m = (steps > ti - 100) & (steps <= ti) & np.isfinite(rets)
        by_hand.append(rets[m].mean())
    assert np.allclose(t, steps[steps >= 100]) and np.allclose(s, by_hand)
    best = np.maximum.accumulate(np.array(by_hand))
    assert max_drawdown(steps, rets, window=100) == pytest.approx(float((best - by_hand).max()))
    assert max_drawdown(steps, np.arange(10.0), window=100) == 0.0  # a rising curve never falls


def test_obrien_fleming_bounds_spend_what_the_spending_function_says():
    alpha, looks = 0.05, 3
    p = obf_bounds(alpha, looks)
    c = stats.norm.ppf(1 - np.array(p) / 2)
    rng = np.random.default_rng(0)
    inc = rng.normal(size=(400_000, looks)) * np.sqrt(1 / looks)
    z = np.cumsum(inc, axis=1) / np.sqrt(np.arange(1, looks + 1) / looks)  # Brownian motion at t = k / looks
    crossed = np.abs(z) > c
    first = np.where(crossed.any(axis=1), crossed.argmax(axis=1), looks)
    z_a = stats.norm.ppf(1 - alpha / 2)
    for k in range(looks):
        spent = 2 - 2 * stats.norm.cdf(z_a / np.sqrt((k + 1) / looks))
        assert np.mean(first <= k) == pytest.approx(spent, abs=0.0015)
    assert p[0] < p[1] < p[2] < alpha


def test_the_sds_the_issue_quotes_come_from_the_committed_csvs():
    assert pair_diffs("hopper", "pc-ppo", "ppo", range(10))["final_return"].std(ddof=1) == pytest.approx(580, abs=2)
    hc = [
        pair_diffs(f, "pc-ppo", "ppo", s)["final_return"].std(ddof=1)
        for f, s in (("halfcheetah_seeds", range(10)), ("confirm_halfcheetah_1m", range(10, 20)))
    ]
    assert hc == pytest.approx([785, 984], abs=2)
