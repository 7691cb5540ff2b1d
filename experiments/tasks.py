"""PPO vs PC-PPO on several tasks: one table of final return with 95% CIs (finished trials only).

    .venv/bin/python experiments/tasks.py                 # run / continue the sweep, then report
    .venv/bin/python experiments/tasks.py --report-only   # report the trials finished so far

The sweep (``--spec``, default experiments/tasks_mujoco.toml: Walker2d-v5, HalfCheetah-v5, Ant-v5)
is a resumable run set. ``--reference DIR:ENV`` (default ``results/hopper:Hopper-v5``) adds a task
already run elsewhere with the same configs and seeds (``DIR/<method>_seed<s>.csv``), so the table
covers Hopper too. Writes under ``--out``: ``runs.csv`` (one row per finished run: env, method, seed,
final return, final entropy, collapsed), ``<env>_reward.png`` and ``<env>_entropy.png`` per env,
and ``REPORT.md`` (per env and method: runs, final return mean / IQM / 95% CI, across-seed std,
collapsed runs, final entropy; PC-PPO - PPO paired by seed, for the return and the entropy).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np

from proxrl.analysis import binned_curve, bootstrap_ci, collapsed, final_entropy, final_return, iqm, read_metrics
from proxrl.config import from_dict
from proxrl.plotting import plot_metric
from proxrl.runsets.sweep import load_spec, run_sweep, trial_finished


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


def run_row(env: str, method: str, seed: int, m: dict[str, np.ndarray], total: int) -> dict:
    """The numbers of one run: final return (last 100k steps), final entropy (last 20 iterations),
    and whether its binned return curve collapsed (analysis.collapsed)."""
    curve = binned_curve(m["global_step"], m["episodic_return"], np.arange(0, total + 50_000, 50_000))
    return {
        "env": env,
        "method": method,
        "seed": seed,
        "final_return": final_return(m["global_step"], m["episodic_return"]),
        "final_entropy": final_entropy(m["entropy"]),
        "collapsed": bool(collapsed(curve)),
    }


def paired(per: dict[str, dict[int, dict]], key: str) -> str:
    """PC-PPO − PPO of ``key``, paired by seed, with a 95% bootstrap CI (empty with < 2 pairs)."""
    common = sorted(set(per.get("ppo", {})) & set(per.get("pc-ppo", {})))
    if len(common) < 2:
        return ""
    d = np.array([per["pc-ppo"][s][key] - per["ppo"][s][key] for s in common])
    lo, hi = bootstrap_ci(d)
    f = ".0f" if key == "final_return" else ".2f"
    return f"{d.mean():+{f}} [{lo:{f}}, {hi:{f}}] ({len(common)} pairs)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="experiments/tasks_mujoco.toml")
    ap.add_argument("--sweep-dir", default=None, help="default runs/sweeps/<spec name>")
    ap.add_argument("--out", default="results/tasks")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument(
        "--reference", default="results/hopper:Hopper-v5", help="DIR:ENV, runs of ENV as DIR/<method>_seed<s>.csv"
    )
    args = ap.parse_args()
    spec = load_spec(args.spec)
    sweep = Path(args.sweep_dir or f"runs/sweeps/{spec['name']}")
    if not args.report_only:
        run_sweep(args.spec, sweep, args.workers)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = finished_runs(sweep)
    envs, methods = list(spec["grid"]["env"]), spec["grid"]["algo"]
    rows = [
        run_row(t["overrides"]["env"], t["overrides"]["algo"], t["seed"], m, from_dict(t["config"]).total_steps)
        for t, m in runs
    ]
    curves = {(t["overrides"]["env"], t["overrides"]["algo"]): [] for t, _ in runs}
    for t, m in runs:
        curves[(t["overrides"]["env"], t["overrides"]["algo"])].append(m)
    if args.reference:
        ref_dir, ref_env = args.reference.split(":")
        total = int(spec["base"]["total_steps"])
        for k in methods:
            for s in spec["seeds"]:
                path = Path(ref_dir) / f"{k}_seed{s}.csv"
                if path.exists():
                    m = read_metrics(path)
                    rows.append(run_row(ref_env, k, s, m, total))
                    curves.setdefault((ref_env, k), []).append(m)
        envs = [ref_env, *envs]
    with open(out / "runs.csv", "w") as fh:
        fh.write("env,method,seed,final_return,final_entropy,collapsed\n")
        for r in sorted(rows, key=lambda r: (r["env"], r["method"], r["seed"])):
            fh.write(
                ",".join(str(r[c]) for c in ("env", "method", "seed", "final_return", "final_entropy", "collapsed"))
            )
            fh.write("\n")
    lines = [
        "# PPO vs PC-PPO on more MuJoCo tasks (1M steps)",
        "",
        f"Command: `.venv/bin/python experiments/tasks.py{' --report-only' if args.report_only else ''}` "
        f"(sweep `{args.spec}`"
        + (
            f"; {args.reference.split(':')[1]} from `{args.reference.split(':')[0]}`, the same configs and seeds"
            if args.reference
            else ""
        )
        + f"). Machine: {os.cpu_count()} cores, {platform.platform()}. Seeds {spec['seeds']}; "
        "final return = mean episodic return over the last 100k steps; 95% percentile bootstrap CIs over seeds; "
        "only finished runs are counted.",
        "",
        "| env | method | runs | final return | IQM | 95% CI | across-seed std | collapsed | final entropy "
        "| PC-PPO − PPO return, paired [95% CI] | PC-PPO − PPO entropy, paired [95% CI] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for env in envs:
        per = {k: {r["seed"]: r for r in rows if r["env"] == env and r["method"] == k} for k in methods}
        for k in methods:
            f = np.array([r["final_return"] for r in per[k].values()])
            if not len(f):
                lines.append(f"| {env} | {k} | 0 | | | | | | | | |")
                continue
            lo, hi = bootstrap_ci(f) if len(f) > 1 else (float("nan"), float("nan"))
            std = float(np.std(f, ddof=1)) if len(f) > 1 else float("nan")
            ent = np.mean([r["final_entropy"] for r in per[k].values()])
            ncoll = sum(r["collapsed"] for r in per[k].values())
            dr, de = (paired(per, "final_return"), paired(per, "final_entropy")) if k == "pc-ppo" else ("", "")
            lines.append(
                f"| {env} | {k} | {len(f)} | {f.mean():.0f} | {iqm(f):.0f} | [{lo:.0f}, {hi:.0f}] | {std:.0f} | "
                f"{ncoll} | {ent:.2f} | {dr} | {de} |"
            )
        groups = {k: curves[(env, k)] for k in methods if curves.get((env, k))}
        if groups:
            plot_metric(groups, "episodic_return", out / f"{env}_reward.png", "episodic return", f"{env}")
            plot_metric(groups, "entropy", out / f"{env}_entropy.png", "policy entropy", f"{env}")
    for env in envs:
        if (out / f"{env}_reward.png").exists():
            lines += ["", f"![{env} return]({env}_reward.png) ![{env} entropy]({env}_entropy.png)"]
    missing = len(spec["seeds"]) * len(envs) * len(methods) - len(rows)
    if missing:
        lines += ["", f"**Incomplete**: {missing} runs not finished yet; rerun the command to continue the sweep."]
    lines += ["", "Per-run numbers: `runs.csv`."]
    (out / "REPORT.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
