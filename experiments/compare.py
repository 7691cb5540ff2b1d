"""A sweep compared with reference runs: runs (or finishes) the sweep, then writes a report folder.

    .venv/bin/python experiments/compare.py --spec experiments/a2c_hopper.toml --group-by algo \\
        --reference results/hopper:ppo --out results/a2c --title "PPO vs A2C vs PC-A2C on Hopper-v5"

Each sweep configuration is named by its ``--group-by`` field; reference methods are read from
``DIR/<method>_seed<s>.csv`` (same seeds). Writes one CSV per run, reward.png, entropy.png,
sweep_summary.csv and REPORT.md (final return mean / IQM / 95% CI and final entropy per method,
and each sweep method against the first reference method).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
from pathlib import Path

import numpy as np

from proxrl.analysis import bootstrap_ci, final_entropy, final_return, iqm, read_metrics, verdict
from proxrl.plotting import plot_metric
from proxrl.runsets.sweep import load_spec, run_sweep, summarize_sweep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", required=True)
    ap.add_argument("--group-by", required=True, help="the swept field that names each method")
    ap.add_argument("--reference", default="", help="DIR:method,method — reference runs' CSVs")
    ap.add_argument("--sweep-dir", default=None)
    ap.add_argument("--out", required=True)
    ap.add_argument("--title", default="")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = load_spec(args.spec).get("name", Path(args.spec).stem)
    sweep = run_sweep(args.spec, args.sweep_dir or f"runs/sweeps/{name}", args.workers)
    summarize_sweep(sweep)
    shutil.copy(sweep / "summary.csv", out / "sweep_summary.csv")
    manifest = json.loads((sweep / "sweep.json").read_text())
    seeds = sorted({t["seed"] for t in manifest["trials"]})
    groups: dict[str, list] = {}
    if args.reference:
        ref_dir, methods = args.reference.split(":")
        for method in methods.split(","):
            for s in seeds:
                shutil.copy(Path(ref_dir) / f"{method}_seed{s}.csv", out / f"{method}_seed{s}.csv")
            groups[method] = [read_metrics(out / f"{method}_seed{s}.csv") for s in seeds]
    for t in manifest["trials"]:
        name = str(t["overrides"][args.group_by])
        dst = out / f"{name}_seed{t['seed']}.csv"
        shutil.copy(Path(t["run_dir"]) / "metrics.csv", dst)
        groups.setdefault(name, []).append(read_metrics(dst))
    env = manifest["trials"][0]["config"]["env"]
    title = args.title or f"{env}: {', '.join(groups)}"
    plot_metric(groups, "episodic_return", out / "reward.png", "episodic return", title)
    plot_metric(groups, "entropy", out / "entropy.png", "", f"{env}: policy entropy")
    finals = {k: np.array([final_return(m["global_step"], m["episodic_return"]) for m in v]) for k, v in groups.items()}
    ent = {k: np.array([final_entropy(m["entropy"]) for m in v]) for k, v in groups.items()}
    base = manifest["spec"].get("base", {})
    lines = [
        f"# {title}",
        "",
        f"Command: `.venv/bin/python experiments/compare.py --spec {args.spec} --group-by {args.group_by}"
        + (f" --reference {args.reference}" if args.reference else "")
        + f" --out {args.out}`",
        f"Machine: {os.cpu_count()} cores, {platform.platform()}. Sweep base settings: "
        + ", ".join(f"`{k}={v}`" for k, v in base.items())
        + f"; seeds {seeds}.",
        "Final return: mean episodic return over the last 100k steps; 95% percentile bootstrap CI over seeds "
        "(descriptive); final entropy (nats, summed over action dimensions): mean over the last 20 iterations. "
        "Differences: the one verdict rule (docs/statistics.md), paired by seed: envelope of the 95% t and BCa "
        "intervals, exact sign-flip permutation p.",
        "",
        "| method | seeds | final return | IQM | 95% CI | final entropy |",
        "|---|---|---|---|---|---|",
    ]
    for k, f in finals.items():
        lo, hi = bootstrap_ci(f)
        lines.append(f"| {k} | {len(f)} | {f.mean():.0f} | {iqm(f):.0f} | [{lo:.0f}, {hi:.0f}] | {ent[k].mean():.2f} |")
    names = list(groups)
    lines.append("")
    for i, k in enumerate(names):
        for ref in names[:i]:
            lines.append(_difference(k, ref, finals, ent))
    lines += ["", "![reward](reward.png)", "![entropy](entropy.png)"]
    (out / "REPORT.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def _difference(k: str, ref: str, finals: dict, ent: dict) -> str:
    """``k`` minus ``ref`` on final return and final entropy under the rule (paired by seed when both have as
    many runs, else unpaired): above, below or inconclusive, with the interval and the permutation p."""
    paired = len(finals[k]) == len(finals[ref])

    def one(a, b, digits):
        v = verdict(a, b, paired=paired)
        word = {"holds": "above", "contradicted": "below"}.get(v["verdict"], "inconclusive")
        return (
            f"{v['diff']:+.{digits}f} (95% CI [{v['ci'][0]:.{digits}f}, {v['ci'][1]:.{digits}f}], permutation "
            f"p = {v['p_perm']:.3f}: {word})"
        )

    return (
        f"- {k} minus {ref}: final return {one(finals[k], finals[ref], 0)}; final entropy {one(ent[k], ent[ref], 2)}."
    )


if __name__ == "__main__":
    main()
