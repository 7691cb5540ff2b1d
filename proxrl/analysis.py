"""Aggregating runs: binned learning curves, final returns, bootstrap confidence intervals."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

__all__ = ["read_metrics", "binned_curve", "final_return", "bootstrap_ci", "iqm"]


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
