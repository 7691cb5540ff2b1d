"""PPO vs PC-PPO on several tasks: one table of final return with 95% CIs (finished trials only).

    .venv/bin/python experiments/tasks.py                 # run / continue the sweep, then report
    .venv/bin/python experiments/tasks.py --report-only   # report the trials finished so far

The sweep (``--spec``, default experiments/tasks_mujoco.toml: Walker2d-v5, HalfCheetah-v5, Ant-v5)
is a resumable run set. Writes under ``--out``: ``runs.csv`` (one row per finished run: env, method,
seed, final return, final entropy), ``<env>_reward.png`` per env, and ``REPORT.md`` (per env and
method: runs, final return mean / IQM / 95% CI, final entropy; PC-PPO - PPO paired by seed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np

from proxrl.analysis import bootstrap_ci, final_return, iqm, read_metrics
from proxrl.config import from_dict
from proxrl.experiments.sweep import load_spec, run_sweep, trial_finished
from proxrl.plotting import plot_metric


def finished_runs(sweep: Path) -> list[tuple[dict, dict]]:
    """(trial, metrics) of every trial that reached its last iteration."""
    out = []
    for t in json.loads((sweep / "sweep.json").read_text())["trials"]:
        path = Path(t["run_dir"]) / "metrics.csv"
        if not path.exists():
            continue
        cfg, m = from_dict(t["config"]), read_metrics(path)
        if trial_finished(m, cfg):
            out.append((t, m))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="experiments/tasks_mujoco.toml")
    ap.add_argument("--sweep-dir", default=None, help="default runs/sweeps/<spec name>")
    ap.add_argument("--out", default="results/tasks")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    spec = load_spec(args.spec)
    sweep = Path(args.sweep_dir or f"runs/sweeps/{spec['name']}")
    if not args.report_only:
        run_sweep(args.spec, sweep, args.workers)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = finished_runs(sweep)
    envs, methods = spec["grid"]["env"], spec["grid"]["algo"]
    rows = []
    for t, m in runs:
        o = t["overrides"]
        ret = final_return(m["global_step"], m["episodic_return"])
        rows.append(
            {
                "env": o["env"],
                "method": o["algo"],
                "seed": t["seed"],
                "final_return": ret,
                "final_entropy": float(np.nanmean(m["entropy"][-20:])),
            }
        )
    with open(out / "runs.csv", "w") as fh:
        fh.write("env,method,seed,final_return,final_entropy\n")
        for r in sorted(rows, key=lambda r: (r["env"], r["method"], r["seed"])):
            fh.write(f"{r['env']},{r['method']},{r['seed']},{r['final_return']},{r['final_entropy']}\n")
    lines = [
        "# PPO vs PC-PPO on more MuJoCo tasks (1M steps)",
        "",
        f"Command: `.venv/bin/python experiments/tasks.py{' --report-only' if args.report_only else ''}` "
        f"(sweep `{args.spec}`). Machine: {os.cpu_count()} cores, {platform.platform()}. Seeds {spec['seeds']}; "
        "final return = mean episodic return over the last 100k steps; 95% percentile bootstrap CIs over seeds; "
        "only finished runs are counted.",
        "",
        "| env | method | runs | final return | IQM | 95% CI | final entropy | PC-PPO − PPO, paired [95% CI] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for env in envs:
        per = {k: {r["seed"]: r for r in rows if r["env"] == env and r["method"] == k} for k in methods}
        for k in methods:
            f = np.array([r["final_return"] for r in per[k].values()])
            if not len(f):
                lines.append(f"| {env} | {k} | 0 | | | | | |")
                continue
            lo, hi = bootstrap_ci(f) if len(f) > 1 else (float("nan"), float("nan"))
            ent = np.mean([r["final_entropy"] for r in per[k].values()])
            diff = ""
            if k == "pc-ppo" and "ppo" in per:
                common = sorted(set(per["ppo"]) & set(per["pc-ppo"]))
                if len(common) >= 2:
                    d = np.array([per["pc-ppo"][s]["final_return"] - per["ppo"][s]["final_return"] for s in common])
                    dlo, dhi = bootstrap_ci(d)
                    diff = f"{d.mean():+.0f} [{dlo:.0f}, {dhi:.0f}] ({len(common)} pairs)"
            lines.append(
                f"| {env} | {k} | {len(f)} | {f.mean():.0f} | {iqm(f):.0f} | [{lo:.0f}, {hi:.0f}] | "
                f"{ent:.2f} | {diff} |"
            )
        groups = {
            k: [m for t, m in runs if t["overrides"]["env"] == env and t["overrides"]["algo"] == k] for k in methods
        }
        groups = {k: v for k, v in groups.items() if v}
        if groups:
            plot_metric(groups, "episodic_return", out / f"{env}_reward.png", "episodic return", f"{env}")
    lines += [""] + [f"![{env}]({env}_reward.png)" for env in envs if (out / f"{env}_reward.png").exists()]
    missing = len(spec["seeds"]) * len(envs) * len(methods) - len(rows)
    if missing:
        lines += ["", f"**Incomplete**: {missing} runs not finished yet; rerun the command to continue the sweep."]
    lines += ["", "Per-run numbers: `runs.csv`."]
    (out / "REPORT.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
