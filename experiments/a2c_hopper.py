"""A2C vs PC-A2C vs PPO on Hopper-v5 (issue 7): runs the sweep, then writes results/a2c.

    .venv/bin/python experiments/a2c_hopper.py            # sweep experiments/a2c_hopper.toml + report

The A2C runs come from ``proxrl sweep experiments/a2c_hopper.toml`` (resumable); the PPO runs are
the reproduction's (results/hopper/ppo_seed*.csv, same seeds and steps).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
from pathlib import Path

import numpy as np

from proxrl.analysis import bootstrap_ci, bootstrap_diff_ci, final_return, iqm, read_metrics
from proxrl.experiments.sweep import run_sweep
from proxrl.plotting import plot_metric


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--spec", default="experiments/a2c_hopper.toml")
    ap.add_argument("--sweep-dir", default="runs/sweeps/a2c-hopper")
    ap.add_argument("--ppo", default="results/hopper")
    ap.add_argument("--out", default="results/a2c")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sweep = run_sweep(args.spec, args.sweep_dir, args.workers)
    manifest = json.loads((sweep / "sweep.json").read_text())
    groups: dict[str, list] = {}
    for t in manifest["trials"]:
        algo = t["overrides"]["algo"]
        dst = out / f"{algo}_seed{t['seed']}.csv"
        shutil.copy(Path(t["run_dir"]) / "metrics.csv", dst)
        groups.setdefault(algo, []).append(read_metrics(dst))
    seeds = sorted({t["seed"] for t in manifest["trials"]})
    for s in seeds:
        shutil.copy(Path(args.ppo) / f"ppo_seed{s}.csv", out / f"ppo_seed{s}.csv")
    groups = {"ppo": [read_metrics(out / f"ppo_seed{s}.csv") for s in seeds]} | groups
    plot_metric(groups, "episodic_return", out / "reward.png", "episodic return", "Hopper-v5: PPO, A2C, PC-A2C")
    plot_metric(groups, "entropy", out / "entropy.png", "policy entropy", "Hopper-v5: policy entropy")
    finals = {k: np.array([final_return(m["global_step"], m["episodic_return"]) for m in v]) for k, v in groups.items()}
    ent = {k: np.array([float(np.nanmean(m["entropy"][-20:])) for m in v]) for k, v in groups.items()}
    lines = [
        "# PPO vs A2C vs PC-A2C on Hopper-v5, 1M steps",
        "",
        "Command: `.venv/bin/python experiments/a2c_hopper.py` (A2C runs: `proxrl sweep experiments/a2c_hopper.toml`;"
        " PPO runs: results/hopper).",
        f"Machine: {os.cpu_count()} cores, {platform.platform()}. A2C settings: 8 envs x 16 steps, RMSprop 7e-4 "
        "constant, no advantage normalisation, GAE lambda 1 (Stable-Baselines3's A2C defaults but for the batch "
        "shape); PC-A2C adds the default constraint (entropy, squared, EMA 0.99, k = 0.01, fast).",
        "Final return: mean episodic return over the last 100k steps; 95% percentile bootstrap CI over seeds.",
        "",
        "| method | seeds | final return | IQM | 95% CI | final entropy |",
        "|---|---|---|---|---|---|",
    ]
    for k, f in finals.items():
        lo, hi = bootstrap_ci(f)
        lines.append(f"| {k} | {len(f)} | {f.mean():.0f} | {iqm(f):.0f} | [{lo:.0f}, {hi:.0f}] | {ent[k].mean():.2f} |")
    lo, hi = bootstrap_diff_ci(finals["pc-a2c"], finals["a2c"])
    elo, ehi = bootstrap_diff_ci(ent["pc-a2c"], ent["a2c"])
    lines += [
        "",
        f"PC-A2C minus A2C: final return {finals['pc-a2c'].mean() - finals['a2c'].mean():+.0f} (95% CI [{lo:.0f}, "
        f"{hi:.0f}]); final entropy {ent['pc-a2c'].mean() - ent['a2c'].mean():+.2f} (95% CI [{elo:.2f}, {ehi:.2f}]).",
        "",
        "![reward](reward.png)",
        "![entropy](entropy.png)",
    ]
    (out / "REPORT.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
