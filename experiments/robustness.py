"""Robustness of PPO vs PC-PPO to the learning rate and the initial log-std (Hopper-v5), as heatmaps.

    .venv/bin/python experiments/robustness.py                 # run / continue the sweep, then report
    .venv/bin/python experiments/robustness.py --report-only   # report the trials finished so far

The sweep (experiments/robustness_hopper.toml) is a resumable run set: killed and restarted it
skips finished trials and resumes unfinished ones. The default cell (lr 3e-4, log-std 0) is read
from ``--reference`` (results/hopper, the same configs and seeds). The report uses finished
trials only and says how many each cell has. Writes, under ``--out``:

* ``runs.csv``: one row per finished run (method, lr, log-std init, seed, final return, AUC, final
  entropy, collapsed): the numbers behind every figure and table;
* ``heatmap.png``: final-return IQM per cell, one panel per method (cells with fewer seeds marked);
* ``REPORT.md``: the cells, and per method the robustness measures: mean and IQM over all runs,
  the spread across cells (max - min of the cell IQMs), the worst cell, the across-seed std
  averaged over cells, the number of collapsed runs; PC-PPO - PPO per cell (paired by seed) with
  a 95% bootstrap CI; read across the cells: the paired difference pooled over all cells, a sign
  test over the cells, and the per-cell CIs at the Bonferroni level.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np

from proxrl.analysis import (
    area_under_curve,
    binned_curve,
    bootstrap_ci,
    bootstrap_diff_ci,
    collapsed,
    final_entropy,
    final_return,
    iqm,
    read_metrics,
    sign_test,
)
from proxrl.config import from_dict
from proxrl.runsets.sweep import run_sweep, trial_finished

METHODS = ("ppo", "pc-ppo")
LR, LS = "ppo.learning_rate", "policy.log_std_init"


def run_row(method: str, lr: float, ls: float, seed: int, m: dict[str, np.ndarray], total: int) -> dict:
    curve = binned_curve(m["global_step"], m["episodic_return"], np.arange(0, total + 50_000, 50_000))
    return {
        "method": method,
        "learning_rate": lr,
        "log_std_init": ls,
        "seed": seed,
        "final_return": final_return(m["global_step"], m["episodic_return"]),
        "auc": area_under_curve(curve),
        "final_entropy": final_entropy(m["entropy"]),
        "collapsed": bool(collapsed(curve)),
    }


def collect(sweep: Path, reference: Path, seeds: list[int]) -> list[dict]:
    rows = []
    manifest = json.loads((sweep / "sweep.json").read_text())
    for t in manifest["trials"]:
        path = Path(t["run_dir"]) / "metrics.csv"
        if not path.exists():
            continue
        cfg = from_dict(t["config"])
        m = read_metrics(path)
        if trial_finished(m, cfg):
            o = t["overrides"]
            rows.append(run_row(o["algo"], o[LR], o[LS], t["seed"], m, cfg.total_steps))
    default = from_dict(manifest["trials"][0]["config"])
    for method in METHODS:
        for s in seeds:
            path = reference / f"{method}_seed{s}.csv"
            if path.exists():
                rows.append(run_row(method, 3e-4, 0.0, s, read_metrics(path), default.total_steps))
    return rows


def write_runs_csv(path: Path, rows: list[dict]) -> None:
    cols = list(rows[0]) if rows else []
    with open(path, "w") as fh:
        fh.write(",".join(cols) + "\n")
        for r in sorted(rows, key=lambda r: (r["method"], r["learning_rate"], r["log_std_init"], r["seed"])):
            fh.write(",".join(str(r[c]) for c in cols) + "\n")


def cells(rows: list[dict], method: str, lrs: list[float], lss: list[float]) -> dict[tuple, np.ndarray]:
    out = {}
    for lr in lrs:
        for ls in lss:
            out[(lr, ls)] = np.array(
                [
                    r["final_return"]
                    for r in rows
                    if r["method"] == method and r["learning_rate"] == lr and r["log_std_init"] == ls
                ]
            )
    return out


def heatmap(path: Path, rows: list[dict], lrs: list[float], lss: list[float], seeds: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(METHODS), figsize=(5.2 * len(METHODS), 4.2), constrained_layout=True)
    vals = [r["final_return"] for r in rows]
    vmin, vmax = (min(vals), max(vals)) if vals else (0, 1)
    for ax, method in zip(axes, METHODS, strict=True):
        c = cells(rows, method, lrs, lss)
        grid = np.array([[iqm(c[(lr, ls)]) if len(c[(lr, ls)]) else np.nan for lr in lrs] for ls in lss])
        im = ax.imshow(grid, cmap="viridis", vmin=vmin, vmax=vmax, origin="lower")
        for i, ls in enumerate(lss):
            for j, lr in enumerate(lrs):
                n = len(c[(lr, ls)])
                text = "not finished" if n == 0 else f"{grid[i, j]:.0f}" + ("" if n >= seeds else f"\n({n} seeds)")
                ax.text(j, i, text, ha="center", va="center", color="w" if n else "k", fontsize=10)
        ax.set_xticks(range(len(lrs)), [f"{lr:g}" for lr in lrs])
        ax.set_yticks(range(len(lss)), [f"{ls:g}" for ls in lss])
        ax.set_xlabel("learning rate")
        ax.set_ylabel("initial log-std")
        ax.set_title(f"{method}: final-return IQM")
    fig.colorbar(im, ax=axes, shrink=0.8, label="final return (IQM over seeds)")
    fig.suptitle("Hopper-v5, 1M steps: robustness to learning rate and initial log-std")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(args: argparse.Namespace, rows: list[dict], lrs: list[float], lss: list[float], seeds: list[int]) -> str:
    n_seeds = len(seeds)
    lines = [
        "# Robustness of PPO vs PC-PPO to learning rate and initial log-std (Hopper-v5, 1M steps)",
        "",
        f"Command: `.venv/bin/python experiments/robustness.py{' --report-only' if args.report_only else ''}` "
        f"(sweep `{args.spec}`, default cell from `{args.reference}`). Machine: {os.cpu_count()} cores, "
        f"{platform.platform()}. Seeds {seeds}; final return = mean episodic return over the last 100k steps; "
        "IQM over seeds; 95% percentile bootstrap CIs. Only finished runs are counted.",
        "",
        "![heatmap](heatmap.png)",
        "",
        "| learning rate | initial log-std | PPO IQM (n) | PC-PPO IQM (n) | PC-PPO − PPO, paired by seed [95% CI] |",
        "|---|---|---|---|---|",
    ]
    by = {m: cells(rows, m, lrs, lss) for m in METHODS}
    for lr in lrs:
        for ls in lss:
            a, b = by["ppo"][(lr, ls)], by["pc-ppo"][(lr, ls)]
            diff = "n/a"
            d = paired_diffs(rows, (lr, ls))
            if len(d) >= 2:
                lo, hi = bootstrap_ci(d)
                diff = f"{d.mean():+.0f} [{lo:.0f}, {hi:.0f}] ({len(d)} pairs)"
            lines.append(f"| {lr:g} | {ls:g} | {_cell(a)} | {_cell(b)} | {diff} |")
    both = [c for c in by["ppo"] if all(len(by[m][c]) >= n_seeds for m in METHODS)]
    lines += [
        "",
        f"## Robustness measures over the {len(both)} cell(s) finished for both methods",
        "",
        "| method | runs | mean | IQM | 95% CI of mean | spread of cell IQMs (max − min) | worst cell IQM | "
        "mean across-seed std | collapsed runs |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    summary = {}
    for m in METHODS:
        if not both:
            break
        f = np.concatenate([by[m][c] for c in both])
        cell_iqms = [iqm(by[m][c]) for c in both]
        stds = [float(np.std(by[m][c], ddof=1)) for c in both]
        ncoll = sum(r["collapsed"] for r in rows if r["method"] == m and _cell_of(r) in both)
        lo, hi = bootstrap_ci(f)
        summary[m] = f
        lines.append(
            f"| {m} | {len(f)} | {f.mean():.0f} | {iqm(f):.0f} | [{lo:.0f}, {hi:.0f}] | "
            f"{max(cell_iqms) - min(cell_iqms):.0f} | {min(cell_iqms):.0f} | {np.mean(stds):.0f} | {ncoll} |"
        )
    if len(summary) == 2:
        lo, hi = bootstrap_diff_ci(summary["pc-ppo"], summary["ppo"])
        lines += [
            "",
            f"PC-PPO − PPO over these runs: {summary['pc-ppo'].mean() - summary['ppo'].mean():+.0f} "
            f"(95% CI [{lo:.0f}, {hi:.0f}], unpaired).",
        ]
    lines += comparison_across_cells(rows, by, both)
    missing = [(lr, ls) for lr in lrs for ls in lss if any(len(by[m][(lr, ls)]) < n_seeds for m in METHODS)]
    if missing:
        lines += [
            "",
            f"**Incomplete**: {len(missing)} of {len(lrs) * len(lss)} cells have fewer than {n_seeds} finished "
            "seeds for a method (" + ", ".join(f"lr {lr:g} / log-std {ls:g}" for lr, ls in missing) + "); rerun "
            "the command to continue the sweep.",
        ]
    lines += ["", "Per-run numbers: `runs.csv`."]
    return "\n".join(lines) + "\n"


def paired_diffs(rows: list[dict], cell: tuple[float, float]) -> np.ndarray:
    """PC-PPO − PPO final return in ``cell``, one value per seed both methods finished."""
    per = {m: {r["seed"]: r["final_return"] for r in rows if r["method"] == m and _cell_of(r) == cell} for m in METHODS}
    return np.array([per["pc-ppo"][s] - per["ppo"][s] for s in sorted(set(per["ppo"]) & set(per["pc-ppo"]))])


def comparison_across_cells(rows: list[dict], by: dict[str, dict[tuple, np.ndarray]], both: list[tuple]) -> list[str]:
    """Report lines that read the cells together, so that one cell's CI is not read alone: the
    pooled paired difference, the sign test over cells, and the per-cell CIs at the Bonferroni
    level ``1 − 0.05 / cells``."""
    if not both:
        return []
    diffs = {c: paired_diffs(rows, c) for c in both}
    pooled = np.concatenate(list(diffs.values()))
    lo, hi = bootstrap_ci(pooled)
    wins = sum(iqm(by["pc-ppo"][c]) > iqm(by["ppo"][c]) for c in both)
    level = 1.0 - 0.05 / len(both)
    strict = []
    for c in both:
        if len(diffs[c]) >= 2:
            clo, chi = bootstrap_ci(diffs[c], level=level)
            if clo > 0 or chi < 0:
                strict.append(f"lr {c[0]:g} / log-std {c[1]:g} ({diffs[c].mean():+.0f} [{clo:.0f}, {chi:.0f}])")
    return [
        "",
        "Read across the cells (so that one cell's CI is not read alone):",
        "",
        f"- PC-PPO − PPO paired by seed within each cell, pooled over the {len(pooled)} pairs: "
        f"{pooled.mean():+.0f} (95% CI [{lo:.0f}, {hi:.0f}], bootstrap over the pairs).",
        f"- PC-PPO's cell IQM is above PPO's in {wins} of {len(both)} cells "
        f"(two-sided sign test p = {sign_test(wins, len(both)):.2f}).",
        f"- Per-cell paired CIs at the Bonferroni level {100 * level:.1f}% (0.05 shared by {len(both)} cells) "
        "that exclude 0: " + ("; ".join(strict) if strict else "none") + ".",
    ]


def _cell_of(r: dict) -> tuple[float, float]:
    return (r["learning_rate"], r["log_std_init"])


def _cell(v: np.ndarray) -> str:
    return "—" if not len(v) else f"{iqm(v):.0f} ({len(v)})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="experiments/robustness_hopper.toml")
    ap.add_argument("--sweep-dir", default="runs/sweeps/robustness-hopper")
    ap.add_argument("--reference", default="results/hopper", help="folder with ppo_seed<s>.csv, pc-ppo_seed<s>.csv")
    ap.add_argument("--out", default="results/robustness")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--report-only", action="store_true", help="do not run anything; report finished trials")
    args = ap.parse_args()
    sweep, out = Path(args.sweep_dir), Path(args.out)
    if not args.report_only:
        run_sweep(args.spec, sweep, args.workers)
    from proxrl.runsets.sweep import load_spec

    spec = load_spec(args.spec)
    lrs, lss, seeds = sorted(spec["grid"][LR]), sorted(spec["grid"][LS]), list(spec["seeds"])
    if not (sweep / "sweep.json").exists():
        raise SystemExit(f"{sweep / 'sweep.json'} does not exist: run without --report-only first")
    rows = collect(sweep, Path(args.reference), seeds)
    out.mkdir(parents=True, exist_ok=True)
    write_runs_csv(out / "runs.csv", rows)
    heatmap(out / "heatmap.png", rows, lrs, lss, len(seeds))
    text = report(args, rows, lrs, lss, seeds)
    (out / "REPORT.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
