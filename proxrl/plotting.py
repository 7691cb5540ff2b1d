"""Figures over groups of runs: mean across seeds with a 95% bootstrap confidence band."""

from __future__ import annotations

import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from proxrl.analysis import binned_curve, bootstrap_ci, read_metrics

__all__ = ["group_runs", "plot_metric", "curves"]

_SEED = re.compile(r"[_-]seed\d+$")


def group_runs(paths: Sequence[Path | str]) -> dict[str, list[dict[str, np.ndarray]]]:
    """Group run directories (or metrics CSVs) by name without their ``_seedN`` suffix."""
    groups: dict[str, list[dict[str, np.ndarray]]] = {}
    for p in map(Path, paths):
        csv_path = p / "metrics.csv" if p.is_dir() else p
        if not csv_path.exists():
            raise FileNotFoundError(f"{csv_path} does not exist")
        name = _SEED.sub("", p.stem if p.is_file() else p.name)
        groups.setdefault(name, []).append(read_metrics(csv_path))
    return groups


def curves(runs: Sequence[Mapping[str, np.ndarray]], column: str, edges: np.ndarray) -> np.ndarray:
    """(runs, bins) array of ``column`` averaged in step bins."""
    return np.array([binned_curve(m["global_step"], m[column], edges) for m in runs])


def plot_metric(
    groups: Mapping[str, Sequence[Mapping[str, np.ndarray]]],
    column: str,
    out: Path | str,
    ylabel: str,
    title: str,
    bin_steps: int = 50_000,
) -> None:
    """One line per group: the mean over its runs of ``column`` per step bin, with a 95% bootstrap band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    max_step = max(float(m["global_step"].max()) for runs in groups.values() for m in runs)
    bin_steps = min(bin_steps, max(1, int(max_step // 10)))
    edges = np.arange(0, max_step + bin_steps, bin_steps)
    mid = (edges[:-1] + edges[1:]) / 2
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, runs in groups.items():
        c = curves(runs, column, edges)
        with warnings.catch_warnings():  # bins where no run finished an episode stay NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(c, axis=0)
        (line,) = ax.plot(mid, mean, label=f"{name} (n={len(runs)})")
        if len(runs) > 1:
            band = [
                bootstrap_ci(col[np.isfinite(col)], n_boot=2000) if np.isfinite(col).sum() > 1 else (np.nan,) * 2
                for col in c.T
            ]
            ax.fill_between(mid, [b[0] for b in band], [b[1] for b in band], color=line.get_color(), alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
