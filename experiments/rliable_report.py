"""The field's aggregate tools (rliable, Agarwal et al. 2021) on the committed results, cross-checked with the rule's.

    .venv/bin/python experiments/rliable_report.py      # results/rliable/{REPORT.md, *.png, rliable.csv}

Needs the ``study`` extra (``pip install -e '.[study]'``: rliable 1.2.0). Input: the normalised scores of
results/aggregate/scores.csv (4 MuJoCo tasks x 10 paired seeds, PPO and PC-PPO at their defaults; written by
experiments/aggregate.py) and the per-seed final returns of the tuned studies (results/tuned_<task>/verdict.csv).

What rliable computes here: the IQM (``rliable.metrics.aggregate_iqm``), the probability of improvement
P(PC-PPO > PPO) (``rliable.metrics.probability_of_improvement``, averaged over tasks), and the figures
(``rliable.plot_utils``: interval estimates, probability of improvement, performance profiles). The intervals are
95% stratified bootstraps, with runs resampled within each task, 10,000 resamples, the scheme of rliable's
``StratifiedBootstrap``. They are drawn with ``proxrl.analysis.stratified_bootstrap_ci`` around rliable's metric
functions, because ``rliable.library`` cannot be imported beside pandas >= 3: rliable 1.2.0 pins arch < 8, and
arch 7's import fails under pandas 3.

This is exploratory, like every aggregate: no aggregate is in the primary family (experiments/PRIMARY.md).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from proxrl.analysis import stratified_bootstrap_ci

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"
OUT = RESULTS / "rliable"
METHODS = ("ppo", "pc-ppo")
LABEL = {"ppo": "PPO", "pc-ppo": "PC-PPO"}


def aggregate_scores(path: Path = RESULTS / "aggregate" / "scores.csv") -> dict[str, dict[str, np.ndarray]]:
    """{task: {method: normalised score per paired seed}} from aggregate.py's scores.csv."""
    out: dict[str, dict[str, list[float]]] = {}
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            t = out.setdefault(r["env"], {m: [] for m in METHODS})
            for m in METHODS:
                t[m].append(float(r[f"{m}_normalised"]))
    return {t: {m: np.array(v) for m, v in d.items()} for t, d in out.items()}


def score_matrix(data: dict[str, dict[str, np.ndarray]], method: str) -> np.ndarray:
    """rliable's layout: (runs, tasks); every task has the same number of runs here."""
    return np.column_stack([data[t][method] for t in data])


def iqm_rliable(strata: list[np.ndarray]) -> float:
    """rliable's IQM of the runs of all tasks (``aggregate_iqm`` on the (runs, tasks) matrix)."""
    from rliable import metrics

    return float(metrics.aggregate_iqm(np.column_stack(strata)))


def poi_rliable(x: list[np.ndarray], y: list[np.ndarray]) -> float:
    """rliable's probability of improvement P(X > Y) averaged over tasks (ties count half)."""
    from rliable import metrics

    return float(metrics.probability_of_improvement(np.column_stack(x), np.column_stack(y)))


def estimates(data: dict[str, dict[str, np.ndarray]], seed: int = 0) -> dict[str, tuple[float, float, float]]:
    """IQM per method, IQM difference and probability of improvement, each with its stratified 95% interval."""
    tasks = list(data)
    out = {}
    for i, m in enumerate(METHODS):
        out[f"IQM {m}"] = stratified_bootstrap_ci([data[t][m] for t in tasks], stat=_iqm_flat, seed=seed + i)
    pairs = [np.column_stack([data[t]["pc-ppo"], data[t]["ppo"]]) for t in tasks]
    out["IQM difference"] = _paired_ci(
        pairs, lambda s: iqm_rliable([p[:, 0] for p in s]) - iqm_rliable([p[:, 1] for p in s]), seed + 7
    )
    out["P(PC-PPO > PPO)"] = _paired_ci(
        pairs, lambda s: poi_rliable([p[:, 0] for p in s], [p[:, 1] for p in s]), seed + 8
    )
    return out


def _iqm_flat(x: np.ndarray) -> float:
    from rliable import metrics

    return float(metrics.aggregate_iqm(np.asarray(x)[:, None]))


def _paired_ci(pairs: list[np.ndarray], stat, seed: int, n_boot: int = 10_000) -> tuple[float, float, float]:
    """A statistic of all tasks' (seed-paired) runs with its 95% stratified bootstrap interval: each task's pairs
    resampled within the task, the statistic recomputed over all tasks."""
    rng = np.random.default_rng(seed)
    point = stat(pairs)
    boots = np.array([stat([p[rng.integers(0, len(p), len(p))] for p in pairs]) for _ in range(n_boot)])
    return float(point), float(np.quantile(boots, 0.025)), float(np.quantile(boots, 0.975))


def tuned_scores(task: str) -> dict[str, dict[str, np.ndarray]]:
    """One task's tuned final returns (verdict.csv), normalised by the tuned PPO's mean: {task: {method: ...}}."""
    with open(RESULTS / f"tuned_{task}" / "verdict.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    vals = {m: np.array([float(r[f"{m}_final_return"]) for r in rows]) for m in METHODS}
    ref = vals["ppo"].mean()
    return {task: {m: v / ref for m, v in vals.items()}}


def _figures(data: dict[str, dict[str, np.ndarray]], est: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    from proxrl.plotting import method_color

    colors = {LABEL[m]: method_color(m) for m in METHODS}
    point = {LABEL[m]: np.array([est[f"IQM {m}"][0]]) for m in METHODS}
    ci = {LABEL[m]: np.array([[est[f"IQM {m}"][1]], [est[f"IQM {m}"][2]]]) for m in METHODS}
    fig, _ = plot_utils.plot_interval_estimates(
        point,
        ci,
        metric_names=["IQM"],
        algorithms=list(point),
        colors=colors,
        xlabel="IQM of the normalised score (PPO = 1), 95% stratified bootstrap",
        subfigure_width=5.5,
        row_height=0.7,
        xlabel_y_coordinate=-0.45,
    )
    fig.savefig(out / "iqm.png", dpi=120, bbox_inches="tight")
    plt.close(fig)

    p, lo, hi = est["P(PC-PPO > PPO)"]
    fig, ax = plt.subplots(figsize=(5.5, 1.6))
    ax.barh([0], [hi - lo], left=[lo], height=0.5, color=method_color("pc-ppo"), alpha=0.6)
    ax.plot([p], [0], "k|", markersize=18)
    ax.axvline(0.5, color="grey", linestyle="--", linewidth=1)
    ax.set_xlim(0, 1)
    ax.set_yticks([0], ["P(PC-PPO > PPO)"])
    ax.set_xlabel("probability of improvement (95% stratified bootstrap)")
    fig.tight_layout()
    fig.savefig(out / "probability_of_improvement.png", dpi=120)
    plt.close(fig)

    allx = np.concatenate([score_matrix(data, m).ravel() for m in METHODS])
    taus = np.linspace(min(0.0, allx.min()), allx.max() * 1.05, 101)
    profiles = {LABEL[m]: performance_profile_rliable(score_matrix(data, m), taus) for m in METHODS}
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    plot_utils.plot_performance_profiles(
        profiles,
        taus,
        ax=ax,
        colors=colors,
        xlabel="normalised score τ (PPO = 1)",
        ylabel="share of runs with score > τ",
    )
    ax.legend([f"{k} ({score_matrix(data, m).size} runs)" for k, m in zip(profiles, METHODS, strict=True)])
    fig.tight_layout()
    fig.savefig(out / "performance_profile.png", dpi=120)
    plt.close(fig)


def performance_profile_rliable(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """The run-score distribution rliable's ``create_performance_profile`` draws: the share of runs above each tau,
    averaged over tasks (runs x tasks)."""
    return np.array([np.mean(np.mean(scores > tau, axis=0)) for tau in taus])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    data = aggregate_scores()
    est = estimates(data)
    _figures(data, est, args.out)
    rows = [["aggregate (4 tasks, defaults)", k, *v] for k, v in est.items()]
    tuned = {}
    for task in ("hopper", "halfcheetah"):
        d = tuned_scores(task)
        x, y = [d[task]["pc-ppo"]], [d[task]["ppo"]]
        tuned[task] = (poi_rliable(x, y), iqm_rliable(x), iqm_rliable(y))
        rows.append([f"tuned {task}", "P(PC-PPO > PPO)", tuned[task][0], "", ""])
    with open(args.out / "rliable.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scores", "estimate", "point", "ci_low", "ci_high"])
        w.writerows([[r[0], r[1], *[f"{x:.6g}" if isinstance(x, float) else x for x in r[2:]]] for r in rows])
    n = {t: len(d["ppo"]) for t, d in data.items()}
    lines = [
        "# rliable's aggregates of the committed results (exploratory)",
        "",
        "Command: `.venv/bin/python experiments/rliable_report.py` (rliable 1.2.0, the `study` extra). Scores: "
        "results/aggregate/scores.csv, the normalised final returns (R − R_random) / (R_PPO − R_random) of PPO and "
        "PC-PPO at their defaults, paired seeds per task: " + ", ".join(f"{t} {k}" for t, k in n.items()) + ". "
        "Intervals: 95% stratified bootstrap, with runs (seed pairs for a difference) resampled within each task "
        "and 10,000 resamples. Every number here is exploratory: no aggregate is in the primary family "
        "(experiments/PRIMARY.md).",
        "",
        "| estimate | point | 95% stratified bootstrap CI |",
        "|---|---|---|",
        *[f"| {k} | {v[0]:.3f} | [{v[1]:.3f}, {v[2]:.3f}] |" for k, v in est.items()],
        "",
        "Cross-checks (tests/test_rliable_report.py): rliable's IQM equals `proxrl.analysis.iqm`. The IQM "
        "difference equals results/aggregate/REPORT.md's (the same scores). The probability of improvement equals "
        "the Mann-Whitney U / (n m) per task, averaged. The profile equals `proxrl.analysis.performance_profile` "
        "(the same number of runs per task).",
        "",
        "Tuned studies (results/tuned_<task>, fresh seeds 20-29, each method at its selected configuration; scores "
        "over the tuned PPO's mean):",
        "",
        "| task | P(PC-PPO > PPO) | IQM PC-PPO | IQM PPO |",
        "|---|---|---|---|",
        *[f"| {t} | {v[0]:.2f} | {v[1]:.3f} | {v[2]:.3f} |" for t, v in tuned.items()],
        "",
        "![IQM](iqm.png)",
        "![probability of improvement](probability_of_improvement.png)",
        "![performance profile](performance_profile.png)",
    ]
    (args.out / "REPORT.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
