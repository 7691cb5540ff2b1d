"""Figures over groups of runs: every seed as a thin line under the mean across seeds and its 95% bootstrap band.

One colour per method in every figure of the project (:func:`method_color`), the x axis in millions
of environment steps, and the entropy's unit on its axis (nats; a Gaussian's summed over the action
dimensions)."""

from __future__ import annotations

import csv
import math
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from proxrl.analysis import binned_curve, bootstrap_ci, read_metrics

__all__ = [
    "group_runs",
    "plot_metric",
    "curves",
    "method_color",
    "figure_colors",
    "algorithm_of",
    "METHOD_COLORS",
    "ENTROPY_LABEL",
]

ENTROPY_LABEL = "policy entropy (nats, summed over action dimensions)"
"""The entropy axis label: proxrl's entropy is in nats, a diagonal Gaussian's summed over its dimensions."""

METHOD_COLORS: dict[str, str] = {
    "ppo": "#1f77b4",
    "pc-ppo": "#d62728",
    "pc-ppo-exact": "#9467bd",
    "ppo-ent0.01": "#2ca02c",
    "ppo-ent0.001": "#8fd18f",
    "ppo-ent0.03": "#17becf",
    "ppo-ent0.1": "#0b6e4f",
    "bonus": "#55a868",
    "placebo": "#7f7f7f",
    "placebo-drift": "#3f3f3f",
    "a2c": "#ff7f0e",
    "pc-a2c": "#8c564b",
}
"""The fixed colour of each method name the project's studies use (PPO blue, PC-PPO red, the entropy bonus
green, ``bonus`` the tuned bonus of results/tuned_*, the placebo grey); other names get a colour of their own
from :func:`method_color`."""

_OTHER_COLORS = ["#e377c2", "#bcbd22", "#aec7e8", "#ffbb78", "#c5b0d5", "#c49c94", "#f7b6d2", "#dbdb8d", "#393b79"]


def method_color(name: str) -> str:
    """The colour of method ``name``: :data:`METHOD_COLORS` (``"ppo_8x256"`` is PPO's), else one chosen by a
    stable hash of the name, so a method has one colour in every figure."""
    base = name.split("_")[0]
    for key in (name, base):
        if key in METHOD_COLORS:
            return METHOD_COLORS[key]
    import zlib

    return _OTHER_COLORS[zlib.crc32(name.encode()) % len(_OTHER_COLORS)]


_DEFAULT_NAME = re.compile(r"^(?P<algo>ppo|pc-ppo|a2c|pc-a2c)-(?P<env>.+)-s\d+-\d{8}-\d{6}(?:-\d+)?$")
"""proxrl train's own run names (``runs/ppo-CartPole-v1-s0-20261222-044105``, ``-2`` when made unique)."""
_ALGO_KEY = re.compile(r"(?:^|[_-])algo=(?P<algo>[a-z0-9-]+?)(?=$|[_,]|-[0-9a-f]{6}$)")
"""A sweep trial's ``algo=pc-ppo`` (its config id: ``algo=pc-ppo_k=0.01-1a2b3c``)."""


def algorithm_of(name: str) -> str | None:
    """The method of a curve's name when it can be told: a name of :data:`METHOD_COLORS` itself or before an
    underscore (``ppo_8x256``), the algorithm of proxrl's default run names (``ppo-CartPole-v1``, a group of
    ``ppo-CartPole-v1-s0-<time>`` runs), or the ``algo=`` of a sweep's configuration; else None."""
    for key in (name, name.split("_")[0]):
        if key in METHOD_COLORS:
            return key
    m = _DEFAULT_NAME.match(name) or re.match(r"^(?P<algo>pc-ppo|pc-a2c|ppo|a2c)-(?P<env>[A-Za-z].*-v\d+)$", name)
    if m:
        return m.group("algo")
    m = _ALGO_KEY.search(name)
    return m.group("algo") if m else None


def _shades(color: str) -> list[str]:
    """Lighter and darker versions of ``color`` (for a second curve of the same method in one figure)."""
    from matplotlib.colors import to_hex, to_rgb

    rgb = np.array(to_rgb(color))
    out = []
    for f in (0.45, -0.4, 0.7, -0.65, 0.25, -0.2, 0.85):
        out.append(to_hex(rgb + (1 - rgb) * f if f > 0 else rgb * (1 + f)))
    return out


def figure_colors(names: Sequence[str]) -> dict[str, str]:
    """A distinct colour for each curve of one figure, by method: a method of :data:`METHOD_COLORS` (told
    by :func:`algorithm_of`) keeps its colour (PPO blue, PC-PPO red), a second curve of the same method gets
    a lighter or darker shade of it, and other names the colour :func:`method_color` gives them unless another
    curve of the figure has it already (then the next free one). No two curves share a colour."""
    import matplotlib

    used: set[str] = set()
    fixed = {n: METHOD_COLORS[a] for n in names if (a := algorithm_of(n)) in METHOD_COLORS}
    taken_by_methods = set(fixed.values())
    spare = _OTHER_COLORS + [c for c in matplotlib.colormaps["tab20"].colors]
    spare = [matplotlib.colors.to_hex(c) for c in spare]
    out: dict[str, str] = {}
    for n in names:
        if n in fixed:
            options = [fixed[n], *_shades(fixed[n])]
        else:
            options = [method_color(n), *spare]
            options = [c for c in options if c not in taken_by_methods] or options
        color = next((c for c in options if c not in used), None)
        if color is None:  # more curves than colours: spread the rest over the hue circle
            color = matplotlib.colors.to_hex(matplotlib.colormaps["hsv"](len(used) / (len(names) + 1)))
        used.add(color)
        out[n] = color
    return out


_SEED = re.compile(r"[_-]seed\d+$")
_SEED_DIR = re.compile(r"^seed\d+$")


def _seed_dirs(p: Path) -> list[Path]:
    """The per-seed run directories of a folder written by ``--num-seeds`` (``p/seed0``, ``p/seed1``, ...)."""
    found = [d for d in p.iterdir() if d.is_dir() and _SEED_DIR.match(d.name) and (d / "metrics.csv").exists()]
    return sorted(found, key=lambda d: int(d.name[4:]))


def group_runs(paths: Sequence[Path | str]) -> dict[str, list[dict[str, np.ndarray]]]:
    """Group run directories (or metrics CSVs) into curves.

    A name ending in ``_seedN`` / ``-seedN`` joins the group of the name without it; a folder of seeds
    written by ``num_seeds`` (``runs/g/seed0``, ``runs/g/seed1``, ...) is the group ``g``, whether the
    folder or its seed directories are given. Raises FileNotFoundError naming a path without metrics."""
    groups: dict[str, list[dict[str, np.ndarray]]] = {}
    for p in map(Path, paths):
        if p.is_dir() and not (p / "metrics.csv").exists() and _seed_dirs(p):
            for d in _seed_dirs(p):
                groups.setdefault(p.name, []).append(_read_run(d / "metrics.csv"))
            continue
        csv_path = p / "metrics.csv" if p.is_dir() else p
        if not csv_path.exists():
            raise FileNotFoundError(f"{csv_path} does not exist (give run directories or their metrics.csv)")
        stem = p.stem if p.is_file() else p.name
        if p.is_file() and stem == "metrics":
            stem = p.parent.name
            p = p.parent
        default = _DEFAULT_NAME.match(stem)
        if default:  # proxrl train's own names: the seeds of one algorithm on one env are one group
            name = f"{default.group('algo')}-{default.group('env')}"
        else:
            name = p.resolve().parent.name if _SEED_DIR.match(stem) else _SEED.sub("", stem)
        groups.setdefault(name, []).append(_read_run(csv_path))
    return groups


def _read_run(csv_path: Path) -> dict[str, np.ndarray]:
    """A run's metrics.csv; ConfigError naming the file when it is not one proxrl wrote (another CSV, a text
    or binary file) or holds no row yet."""
    from proxrl.errors import ConfigError

    try:
        m = read_metrics(csv_path)
    except (ValueError, KeyError, TypeError, UnicodeDecodeError, csv.Error) as e:
        why = f"{type(e).__name__}: {' '.join(str(e).split())[:120]}"
        raise ConfigError("run_dirs", str(csv_path), f"is not a metrics.csv written by proxrl ({why})") from None
    if not m:
        raise ConfigError("run_dirs", str(csv_path), "holds no rows yet (the run has not finished an iteration)")
    if "global_step" not in m:
        raise ConfigError("run_dirs", str(csv_path), "is not a metrics.csv written by proxrl (no global_step column)")
    return m


def curves(runs: Sequence[Mapping[str, np.ndarray]], column: str, edges: np.ndarray) -> np.ndarray:
    """(runs, bins) array of ``column`` averaged in step bins."""
    return np.array([binned_curve(m["global_step"], m[column], edges) for m in runs])


def _edges(groups: Mapping[str, Sequence[Mapping[str, np.ndarray]]], bins: int, bin_steps: int | None) -> np.ndarray:
    """Bin edges: ``bin_steps`` wide if given, else ``bins`` bins over the longest run, never narrower than
    the runs' step between rows (so that no bin is empty for lack of data)."""
    runs = [m for rs in groups.values() for m in rs]
    max_step = max(float(m["global_step"].max()) for m in runs)
    if bin_steps is None:
        spacing = max(
            (float(np.median(np.diff(m["global_step"]))) for m in runs if len(m["global_step"]) > 1), default=1
        )
        bin_steps = max(1, int(math.ceil(max(max_step / max(1, bins), spacing))))
    # the last edge lies beyond the last row (bins are half-open: a run's final row is never left out)
    return np.arange(0, max_step + bin_steps + 1, bin_steps)


def plot_metric(
    groups: Mapping[str, Sequence[Mapping[str, np.ndarray]]],
    column: str,
    out: Path | str,
    ylabel: str,
    title: str,
    bin_steps: int | None = None,
    bins: int = 100,
    per_seed: bool = True,
    labels: Mapping[str, str] | None = None,
) -> None:
    """One mean line per group over its runs of ``column`` per step bin, with a 95% bootstrap band, and (``per_seed``,
    the default) every run's binned curve as a thin line under it, so a population in two clusters shows as two.

    The bins are ``bin_steps`` wide, or ``bins`` bins over the longest run (never narrower than the runs'
    step between rows); each point is drawn at the mean step of its rows and bins without data are
    skipped, so short runs draw as lines too. The x axis is in millions of environment steps. Each group
    is drawn in the colour :func:`figure_colors` gives its name, or ``labels[name]`` (the method's
    project-wide name, also its legend entry): its method's, and never one another curve of the figure has.
    An entropy axis gets its unit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = dict(labels or {})
    if column == "entropy" and "nats" not in ylabel:
        ylabel = ENTROPY_LABEL
    edges = _edges(groups, bins, bin_steps)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    colors = figure_colors([labels.get(name, name) for name in groups])
    for name, runs in groups.items():
        label = labels.get(name, name)
        color = colors[label]
        c = curves(runs, column, edges)
        with warnings.catch_warnings():  # bins where no run finished an episode stay NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(c, axis=0)
            xs = np.array([binned_curve(m["global_step"], m["global_step"], edges) for m in runs]) / 1e6
            x = np.nanmean(xs, axis=0)
        ok = np.isfinite(mean) & np.isfinite(x)
        if per_seed and len(runs) > 1:
            for xi, ci in zip(xs, c, strict=True):
                oki = np.isfinite(xi) & np.isfinite(ci)
                ax.plot(xi[oki], ci[oki], color=color, alpha=0.35, linewidth=0.6, zorder=1)
        ax.plot(
            x[ok],
            mean[ok],
            color=color,
            linewidth=2.0,
            label=f"{label} (n={len(runs)})",
            marker="o" if ok.sum() == 1 else None,
            zorder=3,
        )
        if len(runs) > 1:
            band = [
                bootstrap_ci(col[np.isfinite(col)], n_boot=2000) if np.isfinite(col).sum() > 1 else (np.nan,) * 2
                for col in c.T
            ]
            lo, hi = np.array([b[0] for b in band]), np.array([b[1] for b in band])
            okb = ok & np.isfinite(lo) & np.isfinite(hi)
            ax.fill_between(x[okb], lo[okb], hi[okb], color=color, alpha=0.2, zorder=2, linewidth=0)
    ax.set_xlabel("environment steps (millions)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
