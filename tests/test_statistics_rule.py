"""The verdict rule's statistics (proxrl.analysis) against independent routes: scipy.stats and hand enumeration."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest
from scipy import stats

from proxrl.analysis import (
    bca_ci,
    paired_t_ci,
    paired_t_test,
    permutation_test,
    sign_flip_test,
    tost,
    verdict,
    welch_t,
)

RNG = np.random.default_rng(123)
A = RNG.normal(1.0, 1.0, 10)
B = RNG.normal(0.0, 2.0, 10)
C = RNG.normal(0.0, 1.5, 7)


def test_paired_t_interval_and_p_match_scipy():
    r = stats.ttest_rel(A, B)
    lo, hi = paired_t_ci(A, B)
    ci = r.confidence_interval(0.95)
    assert (lo, hi) == pytest.approx((ci.low, ci.high), rel=1e-10)
    assert paired_t_test(A, B) == pytest.approx(r.pvalue, rel=1e-10)
    lo90, hi90 = paired_t_ci(A, B, level=0.9)
    assert lo < lo90 < hi90 < hi


def test_paired_t_interval_hand_case():
    # d = [1, 2, 3]: mean 2, sd 1, se 1/sqrt(3); t_{2, 0.975} = 4.302653
    lo, hi = paired_t_ci(np.array([1.0, 2.0, 3.0]), np.zeros(3))
    assert (lo, hi) == pytest.approx((2 - 4.302653 / np.sqrt(3), 2 + 4.302653 / np.sqrt(3)), rel=1e-6)


def test_welch_matches_scipy():
    w = welch_t(A, C)
    r = stats.ttest_ind(A, C, equal_var=False)
    assert w["t"] == pytest.approx(r.statistic, rel=1e-10)
    assert w["p"] == pytest.approx(r.pvalue, rel=1e-10)
    assert w["df"] == pytest.approx(r.df, rel=1e-10)
    ci = r.confidence_interval(0.95)
    assert (w["lo"], w["hi"]) == pytest.approx((ci.low, ci.high), rel=1e-10)


@pytest.mark.parametrize("two_sample", [False, True])
def test_bca_close_to_scipy(two_sample):
    # Monte-Carlo intervals from different resampling streams: agree to a few % of the data's sd
    if two_sample:
        ours = bca_ci(A, C, n_boot=40_000, seed=1)
        ref = stats.bootstrap(
            (A, C), lambda x, y: x.mean() - y.mean(), method="BCa", n_resamples=40_000, rng=2, vectorized=False
        ).confidence_interval
        scale = np.sqrt(A.var() / len(A) + C.var() / len(C))
    else:
        d = A - B
        ours = bca_ci(d, n_boot=40_000, seed=1)
        ref = stats.bootstrap((d,), np.mean, method="BCa", n_resamples=40_000, rng=2).confidence_interval
        scale = d.std() / np.sqrt(len(d))
    assert ours[0] == pytest.approx(ref.low, abs=0.05 * scale)
    assert ours[1] == pytest.approx(ref.high, abs=0.05 * scale)


def test_bca_differs_from_percentile_on_skewed_data():
    # A skewed sample: BCa moves the interval to the right of the percentile interval (the check can fail)
    x = np.array([0.0, 0.1, 0.2, 0.2, 0.3, 0.4, 0.5, 3.0, 5.0, 9.0])
    lo, hi = bca_ci(x, n_boot=40_000)
    boot = x[np.random.default_rng(0).integers(0, 10, (40_000, 10))].mean(axis=1)
    plo, phi = np.quantile(boot, [0.025, 0.975])
    assert lo > plo and hi > phi


def test_sign_flip_hand_case_and_scipy():
    # d = [1, 2, 3]: of the 8 sign vectors only +++ and --- reach |mean| >= 2
    assert sign_flip_test(np.array([1.0, 2.0, 3.0])) == pytest.approx(2 / 8)
    # five pairs all positive: the smallest p five pairs can give
    assert sign_flip_test(np.array([1.0, 2.0, 3.0, 4.0, 5.0])) == pytest.approx(2 / 32)
    d = A - B
    ref = stats.permutation_test(
        (d,), np.mean, permutation_type="samples", n_resamples=np.inf, alternative="two-sided"
    ).pvalue
    assert sign_flip_test(d) == pytest.approx(ref, rel=1e-10)


def test_sign_flip_monte_carlo_above_16_pairs():
    d = RNG.normal(0.3, 1.0, 18)
    bits = (np.arange(2**18)[:, None] >> np.arange(18)) & 1  # every sign vector, enumerated
    exact = np.mean(np.abs((1 - 2 * bits) @ d / 18) >= abs(d.mean()) - 1e-12)
    assert 0.01 < exact < 0.99  # a p-value the Monte Carlo path has to estimate, not an edge case
    assert sign_flip_test(d, n_resamples=200_000) == pytest.approx(exact, abs=0.004)


def test_unpaired_permutation_hand_enumeration_and_scipy():
    a, b = np.array([1.0, 2.0]), np.array([3.0, 4.0, 6.0])
    pooled = np.concatenate([a, b])
    obs = abs(a.mean() - b.mean())
    hits = 0
    combos = list(combinations(range(5), 2))
    for c in combos:
        rest = [i for i in range(5) if i not in c]
        hits += abs(pooled[list(c)].mean() - pooled[rest].mean()) >= obs - 1e-12
    assert permutation_test(a, b) == pytest.approx(hits / len(combos))
    ref = stats.permutation_test(
        (A[:8], B[:8]), lambda x, y: x.mean() - y.mean(), n_resamples=np.inf, alternative="two-sided"
    ).pvalue
    assert permutation_test(A[:8], B[:8]) == pytest.approx(ref, rel=1e-10)


def test_tost_matches_two_one_sided_scipy_tests():
    d = A - B
    m = 2.0
    lower = stats.ttest_1samp(d, -m, alternative="greater").pvalue
    upper = stats.ttest_1samp(d, m, alternative="less").pvalue
    assert tost(A, B, m) == pytest.approx(max(lower, upper), rel=1e-10)
    lw = stats.ttest_ind(A + m, C, equal_var=False, alternative="greater").pvalue
    up = stats.ttest_ind(A - m, C, equal_var=False, alternative="less").pvalue
    assert tost(A, C, m, paired=False) == pytest.approx(max(lw, up), rel=1e-10)
    # duality: TOST p < 0.05 exactly when the 90% t-interval lies inside (-m, m)
    for margin in (0.5, 1.0, 1.5, 2.0, 3.0):
        lo, hi = paired_t_ci(A, B, level=0.9)
        assert (tost(A, B, margin) < 0.05) == (-margin < lo and hi < margin)


def test_verdict_outcomes():
    base = np.linspace(1000, 2000, 10)
    up = base + 300 + RNG.normal(0, 50, 10)
    v = verdict(up, base)
    assert v["verdict"] == "holds" and v["ci"][0] > 0 and v["p_perm"] < 0.05
    assert verdict(up, base, direction=-1)["verdict"] == "contradicted"
    assert verdict(base, up)["verdict"] == "contradicted"
    same = base + RNG.normal(0, 5, 10)
    assert verdict(same, base, margin=50)["verdict"] == "equivalent"
    assert verdict(same, base)["verdict"] == "inconclusive"
    # five pairs, however large the effect, cannot pass the sign-flip test (min p 0.0625)
    v5 = verdict(up[:5], base[:5])
    assert v5["ci"][0] > 0 and v5["verdict"] == "inconclusive"
    # the CI is the envelope of the t and BCa intervals
    assert v["ci"][0] == min(v["ci_t"][0], v["ci_bca"][0]) and v["ci"][1] == max(v["ci_t"][1], v["ci_bca"][1])
    vu = verdict(up, base, paired=False)
    assert vu["p_t"] == pytest.approx(stats.ttest_ind(up, base, equal_var=False).pvalue)
    with pytest.raises(ValueError):
        verdict(up[:4], base)


def test_holm_hand_case():
    from proxrl.analysis import holm

    # p = [0.01, 0.04, 0.03, 0.5], m = 4: sorted 0.01, 0.03, 0.04, 0.5 -> 0.04, 0.09, 0.09 (max with 0.08), 0.5
    assert holm([0.01, 0.04, 0.03, 0.5]) == pytest.approx([0.04, 0.09, 0.09, 0.5])
    assert holm([0.3, 0.3]) == pytest.approx([0.6, 0.6])


def test_final_return_and_final_entropy_by_hand():
    from proxrl.analysis import final_entropy, final_return

    # steps up to 300k: the last 100k are steps > 200k (the 250k and 300k rows); NaN returns are skipped
    steps = np.array([50e3, 100e3, 150e3, 200e3, 250e3, 300e3])
    rets = np.array([1.0, 2.0, 3.0, 4.0, np.nan, 10.0])
    assert final_return(steps, rets) == 10.0
    assert final_return(steps, rets, window=200_000) == pytest.approx((3.0 + 4.0 + 10.0) / 3)  # 100k is not > 100k
    assert np.isnan(final_return(steps, np.full(6, np.nan)))
    ent = np.array([5.0, np.nan, 1.0, 2.0, 3.0])
    assert final_entropy(ent, last=3) == pytest.approx(2.0)
    assert final_entropy(ent, last=4) == pytest.approx(2.0)  # the NaN is skipped, not counted
    assert final_entropy(ent) == pytest.approx((5 + 1 + 2 + 3) / 4)


def test_iqm_is_scipy_trim_mean():
    from proxrl.analysis import iqm

    for n in (4, 5, 7, 10, 13, 40):
        x = RNG.normal(size=n)
        assert iqm(x) == pytest.approx(stats.trim_mean(x, 0.25), rel=1e-12)


def test_stratified_bootstrap_keeps_strata_and_pairs():
    from proxrl.analysis import stratified_bootstrap_ci

    # each stratum is constant: every resample pools the same multiset, so the CI collapses on the point
    strata = [np.full(4, 1.0), np.full(6, 3.0)]
    point, lo, hi = stratified_bootstrap_ci(strata, stat=np.mean, n_boot=200)
    assert point == lo == hi == pytest.approx((4 * 1 + 6 * 3) / 10)
    # an unstratified bootstrap of the same pooled values would vary; the stratified one cannot
    pooled = np.concatenate(strata)
    unstrat = pooled[np.random.default_rng(0).integers(0, 10, (200, 10))].mean(axis=1)
    assert unstrat.std() > 0.1
    # rows resampled together: a difference column that is constant within pairs stays constant
    a = RNG.normal(size=(8, 1))
    pairs = [np.hstack([a, a + 2.0])]
    _, lo, hi = stratified_bootstrap_ci(pairs, stat=lambda x: np.mean(x[:, 1] - x[:, 0]), n_boot=200)
    assert lo == pytest.approx(2.0) and hi == pytest.approx(2.0)
    # one stratum, np.mean: the percentile bootstrap of the mean (same stream as a hand loop)
    x = RNG.normal(size=9)
    point, lo, hi = stratified_bootstrap_ci([x], stat=np.mean, n_boot=500, seed=3)
    rng = np.random.default_rng(3)
    hand = np.array([x[rng.integers(0, 9, 9)].mean() for _ in range(500)])
    assert (lo, hi) == pytest.approx(tuple(np.quantile(hand, [0.025, 0.975])))


def test_performance_profile_hand_case():
    from proxrl.analysis import performance_profile

    assert performance_profile(np.array([0.0, 0.5, 1.0, 2.0]), np.array([-1, 0, 0.5, 1.5, 2])) == pytest.approx(
        [1.0, 0.75, 0.5, 0.25, 0.0]
    )
