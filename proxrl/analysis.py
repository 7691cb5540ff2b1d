"""Aggregating runs: binned learning curves, final returns, bootstrap confidence intervals."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "read_metrics",
    "binned_curve",
    "final_return",
    "bootstrap_ci",
    "iqm",
    "paired_t_ci",
    "paired_t_test",
    "welch_t",
    "bca_ci",
    "sign_flip_test",
    "permutation_test",
    "tost",
    "verdict",
    "format_verdict",
    "holm",
    "stratified_bootstrap_ci",
    "performance_profile",
]


def read_metrics(path: Path | str) -> dict[str, np.ndarray]:
    """metrics.csv as a dict of float columns."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    return {k: np.array([float(r[k]) if r[k] not in ("", None) else np.nan for r in rows]) for k in rows[0]}


def binned_curve(steps: np.ndarray, values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean of ``values`` (NaNs ignored) in each bin [edges[i], edges[i+1]) of ``steps``."""
    out = np.full(len(edges) - 1, np.nan)
    for i in range(len(edges) - 1):
        m = (steps >= edges[i]) & (steps < edges[i + 1]) & np.isfinite(values)
        if m.any():
            out[i] = values[m].mean()
    return out


def final_return(steps: np.ndarray, returns: np.ndarray, window: int = 100_000) -> float:
    """Mean episodic return over the last ``window`` environment steps of a run."""
    m = (steps > steps.max() - window) & np.isfinite(returns)
    return float(returns[m].mean()) if m.any() else float("nan")


def final_entropy(entropy: np.ndarray, last: int = 20) -> float:
    """Mean policy entropy (nats, summed over action dimensions) of a run's last ``last`` iterations,
    ``NaN`` entries skipped: every study's "final entropy"."""
    return float(np.nanmean(np.asarray(entropy, float)[-last:]))


def iqm(x: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% of the values."""
    x = np.sort(np.asarray(x, float))
    n = len(x)
    lo, hi = int(np.floor(0.25 * n)), int(np.ceil(0.75 * n))
    return float(x[lo:hi].mean()) if hi > lo else float(x.mean())


def bootstrap_ci(
    x: np.ndarray, stat=np.mean, level: float = 0.95, n_boot: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of ``stat`` over the samples ``x``."""
    x = np.asarray(x, float)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(x), size=(n_boot, len(x)))
    stats = np.array([stat(x[i]) for i in idx])
    a = (1.0 - level) / 2.0
    return float(np.quantile(stats, a)), float(np.quantile(stats, 1.0 - a))


def collapsed(curve: np.ndarray, fraction: float = 0.5) -> bool:
    """True if the run's binned return dropped by more than ``fraction`` from its best and stayed there.

    "Stayed there": every bin after the first drop below ``(1 - fraction) * best`` stays below it.
    """
    c = np.asarray(curve, float)
    c = c[np.isfinite(c)]
    if len(c) < 2:
        return False
    best_i = int(np.argmax(c))
    best = c[best_i]
    if best <= 0:
        return False
    after = c[best_i + 1 :]
    below = after < (1.0 - fraction) * best
    if not below.any():
        return False
    return bool(below[int(np.argmax(below)) :].all())


def area_under_curve(curve: np.ndarray) -> float:
    """Mean of the binned return curve over training (area under it per unit of steps)."""
    c = np.asarray(curve, float)
    return float(np.nanmean(c)) if np.isfinite(c).any() else float("nan")


def bootstrap_diff_ci(
    a: np.ndarray, b: np.ndarray, level: float = 0.95, n_boot: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap CI of mean(a) - mean(b), resampling each group independently."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    rng = np.random.default_rng(seed)
    da = a[rng.integers(0, len(a), (n_boot, len(a)))].mean(axis=1)
    db = b[rng.integers(0, len(b), (n_boot, len(b)))].mean(axis=1)
    q = (1.0 - level) / 2.0
    d = da - db
    return float(np.quantile(d, q)), float(np.quantile(d, 1.0 - q))


def sign_test(wins: int, n: int) -> float:
    """Two-sided exact sign test: the probability, if each of ``n`` comparisons were a fair coin,
    of a count of wins at least as far from ``n / 2`` as ``wins``:
    ``p = min(1, 2 · min(P(X ≤ wins), P(X ≥ wins)))`` with ``X ~ Binomial(n, 1/2)``."""
    if not 0 <= wins <= n:
        raise ValueError(f"wins={wins} must be between 0 and n={n}")
    if n == 0:
        return 1.0
    from math import comb

    pmf = [comb(n, i) / 2.0**n for i in range(n + 1)]
    return min(1.0, 2.0 * min(sum(pmf[: wins + 1]), sum(pmf[wins:])))


# ---------------------------------------------------------------------------------------------
# The one verdict rule (docs/statistics.md). Every function below is pure and seeded.
# ---------------------------------------------------------------------------------------------


def paired_t_ci(a: np.ndarray, b: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Student t-interval of the mean paired difference ``d = a - b``:
    ``mean(d) ± t_{n-1, (1+level)/2} · sd(d) / sqrt(n)`` with ``sd`` the n-1 standard deviation."""
    from scipy.stats import t as student_t

    d = np.asarray(a, float) - np.asarray(b, float)
    n = len(d)
    if n < 2:
        raise ValueError("a t-interval needs at least 2 pairs")
    half = float(student_t.ppf(0.5 + level / 2.0, n - 1)) * float(d.std(ddof=1)) / np.sqrt(n)
    return float(d.mean() - half), float(d.mean() + half)


def welch_t(a: np.ndarray, b: np.ndarray, level: float = 0.95) -> dict[str, float]:
    """Welch's unequal-variance t-test of ``mean(a) - mean(b)``.

    ``se = sqrt(s_a²/n_a + s_b²/n_b)``, ``t = (mean(a) - mean(b)) / se``, Welch–Satterthwaite
    ``df = se⁴ / ((s_a²/n_a)²/(n_a-1) + (s_b²/n_b)²/(n_b-1))``; two-sided ``p = 2·P(T_df ≥ |t|)``
    and the interval ``diff ± t_{df,(1+level)/2} · se``. Returns diff, t, df, p, lo, hi."""
    from scipy.stats import t as student_t

    a, b = np.asarray(a, float), np.asarray(b, float)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se = float(np.sqrt(va + vb))
    diff = float(a.mean() - b.mean())
    df = float((va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1)))
    t = diff / se
    p = float(2.0 * student_t.sf(abs(t), df))
    half = float(student_t.ppf(0.5 + level / 2.0, df)) * se
    return {"diff": diff, "t": t, "df": df, "p": p, "lo": diff - half, "hi": diff + half}


def paired_t_test(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided paired t-test p-value: ``t = mean(d) / (sd(d)/sqrt(n))`` on ``n - 1`` degrees of freedom."""
    from scipy.stats import t as student_t

    d = np.asarray(a, float) - np.asarray(b, float)
    sd = float(d.std(ddof=1))
    if sd == 0.0:
        return 1.0 if d.mean() == 0.0 else 0.0
    t = float(d.mean()) / (sd / np.sqrt(len(d)))
    return float(2.0 * student_t.sf(abs(t), len(d) - 1))


def _bca_from(theta_hat: float, boot: np.ndarray, jack: list[np.ndarray], level: float) -> tuple[float, float]:
    from scipy.stats import norm

    boot = np.asarray(boot, float)
    # bias correction z0 = Φ⁻¹(share of bootstrap statistics below θ̂, ties counted half)
    share = ((boot < theta_hat).sum() + 0.5 * (boot == theta_hat).sum()) / len(boot)
    if share <= 0.0 or share >= 1.0:  # every resample on one side: no interval beyond the extreme
        return float(boot.min()), float(boot.max())
    z0 = float(norm.ppf(share))
    # acceleration from the jackknife (per sample, summed): a = Σu³ / (6 (Σu²)^{3/2}), u = mean(θ_(i)) - θ_(i)
    num = sum(float(((j.mean() - j) ** 3).sum()) for j in jack)
    den = sum(float(((j.mean() - j) ** 2).sum()) for j in jack)
    acc = num / (6.0 * den**1.5) if den > 0 else 0.0
    out = []
    for alpha in ((1.0 - level) / 2.0, (1.0 + level) / 2.0):
        z = z0 + float(norm.ppf(alpha))
        out.append(float(np.quantile(boot, float(norm.cdf(z0 + z / (1.0 - acc * z))))))
    return out[0], out[1]


def bca_ci(
    a: np.ndarray, b: np.ndarray | None = None, level: float = 0.95, n_boot: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """BCa bootstrap interval (Efron 1987) of ``mean(a)``, or of ``mean(a) - mean(b)`` with each sample
    resampled on its own (pass the paired differences as ``a`` for a paired design).

    The interval is the ``Φ(z0 + (z0 + z_α) / (1 - â (z0 + z_α)))`` quantiles of the bootstrap
    statistics, ``z0`` the bias correction and ``â`` the jackknife acceleration (see ``_bca_from``)."""
    a = np.asarray(a, float)
    rng = np.random.default_rng(seed)
    boot = a[rng.integers(0, len(a), (n_boot, len(a)))].mean(axis=1)
    jack = [(a.sum() - a) / (len(a) - 1)]
    theta = float(a.mean())
    if b is not None:
        b = np.asarray(b, float)
        boot = boot - b[rng.integers(0, len(b), (n_boot, len(b)))].mean(axis=1)
        jack.append(-(b.sum() - b) / (len(b) - 1))
        theta -= float(b.mean())
    return _bca_from(theta, boot, jack, level)


def _abs_ge(stats: np.ndarray, obs: float) -> np.ndarray:
    tol = 1e-12 * max(1.0, abs(obs))
    return np.abs(stats) >= abs(obs) - tol


def sign_flip_test(d: np.ndarray, n_resamples: int = 100_000, seed: int = 0) -> float:
    """Paired permutation (sign-flip) test of ``mean(d) = 0``: two-sided
    ``p = #{s : |mean(s·d)| ≥ |mean(d)|} / #s`` over every sign vector ``s ∈ {±1}ⁿ`` (exact for
    ``n ≤ 16``); above that, ``n_resamples`` random sign vectors plus the observed one,
    ``p = (1 + #hits) / (1 + n_resamples)``. The smallest exact p is ``2 / 2ⁿ`` (5 pairs: 0.0625)."""
    d = np.asarray(d, float)
    n = len(d)
    obs = float(d.mean())
    if n <= 16:
        signs = 1.0 - 2.0 * ((np.arange(2**n)[:, None] >> np.arange(n)) & 1)
        return float(_abs_ge(signs @ d / n, obs).mean())
    rng = np.random.default_rng(seed)
    signs = rng.choice([-1.0, 1.0], size=(n_resamples, n))
    return float((1 + _abs_ge(signs @ d / n, obs).sum()) / (1 + n_resamples))


def permutation_test(a: np.ndarray, b: np.ndarray, n_resamples: int = 100_000, seed: int = 0) -> float:
    """Unpaired permutation test of ``mean(a) - mean(b)``: two-sided ``p`` = share of the relabellings
    of the pooled values (first ``len(a)`` as ``a``) whose ``|difference|`` reaches the observed one;
    exact when there are at most ``n_resamples`` relabellings, else ``(1 + #hits) / (1 + n_resamples)``."""
    from itertools import combinations
    from math import comb

    a, b = np.asarray(a, float), np.asarray(b, float)
    pooled = np.concatenate([a, b])
    na, n = len(a), len(a) + len(b)
    obs = float(a.mean() - b.mean())
    total = pooled.sum()
    if comb(n, na) <= n_resamples:
        idx = np.array(list(combinations(range(n), na)))
        sa = pooled[idx].sum(axis=1)
        stats = sa / na - (total - sa) / (n - na)
        return float(_abs_ge(stats, obs).mean())
    rng = np.random.default_rng(seed)
    perm = rng.permuted(np.tile(np.arange(n), (n_resamples, 1)), axis=1)
    sa = pooled[perm[:, :na]].sum(axis=1)
    stats = sa / na - (total - sa) / (n - na)
    return float((1 + _abs_ge(stats, obs).sum()) / (1 + n_resamples))


def tost(a: np.ndarray, b: np.ndarray, margin: float, paired: bool = True) -> float:
    """Two one-sided t-tests of equivalence within ``±margin``: ``p = max(p_lower, p_upper)`` with
    ``p_lower = P(T ≥ (diff + margin)/se)`` and ``p_upper = P(T ≤ (diff - margin)/se)`` (paired: t on
    ``n - 1`` df; unpaired: Welch's se and df). Equivalence at level α when ``p < α`` — the same as
    the ``1 - 2α`` t-interval lying inside ``(-margin, margin)``."""
    from scipy.stats import t as student_t

    if margin <= 0:
        raise ValueError("the equivalence margin must be positive")
    a, b = np.asarray(a, float), np.asarray(b, float)
    if paired:
        d = a - b
        diff, se, df = float(d.mean()), float(d.std(ddof=1)) / np.sqrt(len(d)), len(d) - 1
    else:
        diff = float(a.mean() - b.mean())
        se = float(np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b)))
        df = welch_t(a, b)["df"] if se > 0 else 1.0
    if se == 0.0:
        return 0.0 if abs(diff) < margin else 1.0
    p_lower = float(student_t.sf((diff + margin) / se, df))
    p_upper = float(student_t.cdf((diff - margin) / se, df))
    return max(p_lower, p_upper)


def verdict(
    a: np.ndarray,
    b: np.ndarray,
    *,
    paired: bool = True,
    direction: int = 1,
    margin: float | None = None,
    level: float = 0.95,
    n_boot: int = 10_000,
    seed: int = 0,
) -> dict[str, Any]:
    """The project's one verdict rule (docs/statistics.md) for the claim ``sign(mean(a) - mean(b)) == direction``.

    * CI: the envelope (lowest low, highest high) of the t-interval (paired, or Welch's) and the
      BCa bootstrap interval of the difference, at ``level``.
    * permutation p: the sign-flip test of the paired differences (``paired``), else the unpaired
      permutation test.
    * ``holds``: the CI excludes 0 on the claimed side and permutation p < 1 - level;
      ``contradicted``: the same on the other side; ``equivalent``: neither, a ``margin`` was given
      and TOST p < 1 - level; otherwise ``inconclusive``.

    Returns the verdict and every number behind it (n, diff, ci_t, ci_bca, ci, p_perm, p_t, p_tost)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    alpha = 1.0 - level
    if direction not in (1, -1):
        raise ValueError("direction must be +1 (a above b) or -1 (a below b)")
    if paired:
        if len(a) != len(b):
            raise ValueError("a paired comparison needs as many values in a as in b")
        d = a - b
        ci_t = paired_t_ci(a, b, level)
        ci_bca = bca_ci(d, level=level, n_boot=n_boot, seed=seed)
        p_perm = sign_flip_test(d, seed=seed)
        p_t = paired_t_test(a, b)
    else:
        w = welch_t(a, b, level)
        ci_t = (w["lo"], w["hi"])
        ci_bca = bca_ci(a, b, level=level, n_boot=n_boot, seed=seed)
        p_perm = permutation_test(a, b, seed=seed)
        p_t = w["p"]
    ci = (min(ci_t[0], ci_bca[0]), max(ci_t[1], ci_bca[1]))
    p_tost = tost(a, b, margin, paired) if margin is not None else float("nan")
    diff = float(a.mean() - b.mean())
    side = 1 if ci[0] > 0 else (-1 if ci[1] < 0 else 0)
    if side != 0 and p_perm < alpha:
        v = "holds" if side == direction else "contradicted"
    elif margin is not None and p_tost < alpha:
        v = "equivalent"
    else:
        v = "inconclusive"
    return {
        "verdict": v,
        "n": (len(a), len(b)),
        "paired": paired,
        "diff": diff,
        "ci_t": ci_t,
        "ci_bca": ci_bca,
        "ci": ci,
        "p_perm": p_perm,
        "p_t": p_t,
        "margin": margin,
        "p_tost": p_tost,
    }


def format_verdict(v: dict[str, Any], digits: int = 0) -> str:
    """One line for a REPORT: ``holds: +846, 95% CI [386, 1313], permutation p = 0.002 (paired, n = 10)``."""
    f = f"{{:+.{digits}f}}"
    g = f"{{:.{digits}f}}"
    s = (
        f"{v['verdict']}: {f.format(v['diff'])}, 95% CI [{g.format(v['ci'][0])}, {g.format(v['ci'][1])}], "
        f"permutation p = {v['p_perm']:.3f}, t-test p = {v['p_t']:.3f}"
    )
    if v["margin"] is not None:
        s += f", TOST p = {v['p_tost']:.3f} (margin ±{g.format(v['margin'])})"
    n = v["n"][0] if v["paired"] else f"{v['n'][0]} vs {v['n'][1]}"
    return s + f" ({'paired' if v['paired'] else 'unpaired'}, n = {n})"


def holm(pvalues: list[float] | np.ndarray) -> np.ndarray:
    """Holm–Bonferroni adjusted p-values: sort ascending, ``p̃_(i) = max_{j ≤ i} min(1, (m - j + 1) · p_(j))``
    (1-based ``j``), returned in the input order. A family's claim ``i`` passes at α when ``p̃_i < α``."""
    p = np.asarray(pvalues, float)
    m = len(p)
    order = np.argsort(p, kind="stable")
    adj = np.minimum(1.0, (m - np.arange(m)) * p[order])
    adj = np.maximum.accumulate(adj)
    out = np.empty(m)
    out[order] = adj
    return out


def stratified_bootstrap_ci(
    strata: list[np.ndarray],
    stat=None,
    level: float = 0.95,
    n_boot: int = 10_000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Stratified percentile bootstrap (Agarwal et al. 2021's aggregate CIs): resample the rows of each stratum
    (task) with replacement, keeping its size, pool the strata and apply ``stat`` (default: :func:`iqm` of the
    pooled values). A stratum may be 2-D (runs × methods, e.g. ``[ppo, pc-ppo]`` columns): its rows are
    resampled together, so runs paired by seed stay paired, and ``stat`` receives the pooled 2-D array.
    Returns ``(stat(pooled data), lo, hi)``."""
    stat = stat or iqm
    strata = [np.asarray(s, float) for s in strata]
    rng = np.random.default_rng(seed)
    point = float(stat(np.concatenate(strata)))
    boots = np.empty(n_boot)
    for i in range(n_boot):
        boots[i] = stat(np.concatenate([s[rng.integers(0, len(s), len(s))] for s in strata]))
    a = (1.0 - level) / 2.0
    return point, float(np.quantile(boots, a)), float(np.quantile(boots, 1.0 - a))


def performance_profile(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """Share of runs whose (normalised) score is above each threshold: ``P(X > τ)`` for every ``τ`` of ``taus``."""
    x = np.asarray(scores, float).ravel()
    return np.array([(x > t).mean() for t in np.asarray(taus, float)])
