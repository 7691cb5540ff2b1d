"""Learning quality of proxrl PPO (and PC-PPO) on Hopper-v5: several seeds, two batch shapes.

    .venv/bin/python experiments/ppo_hopper.py --seeds 5 --total-steps 1000000 --workers 2

Each run is a resumable unit (``proxrl.runsets.runset``) in its own process (``--workers`` at a
time): killed and restarted, the script skips finished runs and resumes the others. The 8x256 PPO
and PC-PPO runs live in runs/reproduce-hopper and are shared with ``proxrl reproduce hopper``.
Writes under ``--out``: one CSV per run, summary.csv,
curves.png and REPORT.md (final return = mean episodic return over the last 100k steps).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import shutil
from pathlib import Path

import numpy as np

from proxrl.analysis import bootstrap_ci, bootstrap_diff_ci, final_return, iqm, read_metrics
from proxrl.config import TrainConfig
from proxrl.plotting import plot_metric
from proxrl.runsets.runset import Unit, run_units, unit_status

R = dataclasses.replace

# variant -> (name of its run in the shared runs folder, change of the default config). The 8x256
# PPO and PC-PPO runs are the same runs as `proxrl reproduce hopper`'s "ppo" and "pc-ppo".
VARIANTS = {
    "ppo_8x256": ("ppo", lambda c: R(c, algo="ppo")),
    "ppo_1x2048": ("ppo_1x2048", lambda c: R(c, algo="ppo", num_envs=1, ppo=R(c.ppo, num_steps=2048))),
    "pc-ppo_8x256": ("pc-ppo", lambda c: R(c, algo="pc-ppo")),
}


def units(args: argparse.Namespace, seeds: range) -> list[Unit]:
    out = []
    for seed in seeds:
        for variant in args.variants:
            name, change = VARIANTS[variant]
            cfg = R(
                change(TrainConfig()),
                env=args.env,
                seed=seed,
                total_steps=args.total_steps,
                run_dir=str(Path(args.runs) / f"{name}_seed{seed}"),
                progress=False,
                tensorboard=False,
            )
            out.append(Unit(variant, seed, cfg))
    return out


def summarize(args: argparse.Namespace) -> None:
    out = Path(args.out)
    rows, lines, groups = [], [], {}
    rows_by_name, sps_by_name, finals_by_name = {}, {}, {}
    for name in args.variants:
        finals, runs, sps = [], [], []
        for seed in range(args.seeds):
            p = out / f"{name}_seed{seed}.csv"
            if not p.exists():
                continue
            m = read_metrics(p)
            finals.append(final_return(m["global_step"], m["episodic_return"]))
            sps.append(float(m["global_step"][-1] / m["time"][-1]))
            runs.append(m)
        if not finals:
            continue
        finals = np.array(finals)
        lo, hi = bootstrap_ci(finals) if len(finals) > 1 else (np.nan, np.nan)
        rows.append(
            (name, len(finals), finals.mean(), lo, hi, iqm(finals), finals.std(ddof=1) if len(finals) > 1 else 0)
        )
        rows_by_name[name], sps_by_name[name], finals_by_name[name] = rows[-1], float(np.median(sps)), finals
        lines.append(
            f"| {name} | {len(finals)} | {finals.mean():.0f} | [{lo:.0f}, {hi:.0f}] | {iqm(finals):.0f} | "
            + ", ".join(f"{v:.0f}" for v in finals)
            + f" | {np.median(sps):.0f} |"
        )
        groups[name] = runs
    title = f"proxrl on {args.env}: mean over seeds, 95% bootstrap CI"
    plot_metric(groups, "episodic_return", out / "curves.png", "episodic return", title)
    with open(out / "summary.csv", "w") as fh:
        fh.write("variant,seeds,final_mean,ci95_lo,ci95_hi,final_iqm,final_std\n")
        for r in rows:
            fh.write(",".join(str(v) if isinstance(v, (str, int)) else f"{v:.2f}" for v in r) + "\n")
    import jax

    import proxrl

    report = [
        f"# proxrl PPO / PC-PPO on {args.env}, {args.total_steps:,} steps",
        "",
        f"Command: `.venv/bin/python experiments/ppo_hopper.py --seeds {args.seeds} --total-steps {args.total_steps}"
        f" --workers {args.workers}`",
        f"Machine: {os.cpu_count()} cores, {platform.platform()}; proxrl {proxrl.__version__}, jax {jax.__version__}.",
        "Final return = mean episodic return over the last 100k steps of each run; mean over seeds with a 95% "
        "percentile-bootstrap CI; IQM = interquartile mean.",
        "",
        "| variant | seeds | final return (mean) | 95% CI | IQM | per seed | steps/s (median; machine shared) |",
        "|---|---|---|---|---|---|---|",
        *lines,
        "",
        "![curves](curves.png)",
        "",
        *_shape_decision(rows_by_name, sps_by_name, finals_by_name),
        "",
        "Provenance: each run is `proxrl train` with the variant's flags and the defaults otherwise; the "
        "8x256 PPO and PC-PPO runs live in `runs/reproduce-hopper/{ppo,pc-ppo}_seedN` and are also the "
        "reproduction's (results/hopper). Steps/s were measured while other runs and tests shared the 2 cores, "
        "so they understate an idle machine (see results/bench for throughput measured side by side).",
    ]
    (out / "REPORT.md").write_text("\n".join(report) + "\n")
    print("\n".join(report))


def _shape_decision(rows: dict, sps: dict, finals: dict) -> list[str]:
    """The evidence for the default batch shape: 8 envs x 256 steps against 1 env x 2048 steps."""
    if "ppo_8x256" not in rows or "ppo_1x2048" not in rows:
        return []
    lo, hi = bootstrap_diff_ci(finals["ppo_8x256"], finals["ppo_1x2048"])
    speed = sps["ppo_8x256"] / sps["ppo_1x2048"]
    same = lo <= 0 <= hi
    return [
        "## Default batch shape",
        "",
        f"8 x 256 minus 1 x 2048, final return: {rows['ppo_8x256'][2] - rows['ppo_1x2048'][2]:+.0f} "
        f"(95% bootstrap CI of the difference [{lo:.0f}, {hi:.0f}]); throughput 8 x 256 / 1 x 2048 = {speed:.2f}x.",
        (
            "The learning quality is not distinguishable at these seeds and 8 x 256 trains about "
            f"{speed:.1f}x faster, so proxrl's default is 8 envs x 256 steps (observation and reward statistics "
            "are shared across the 8 envs, unlike CleanRL's per-env wrappers that learned worse in this shape)."
            if same and speed > 1
            else "The two shapes differ in learning quality here; see the table before changing the default."
        ),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--env", default="Hopper-v5")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--total-steps", type=int, default=1_000_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS))
    ap.add_argument("--out", default="results/ppo_hopper")
    ap.add_argument("--runs", default="runs/reproduce-hopper")
    ap.add_argument("--summary-only", action="store_true")
    args = ap.parse_args()
    Path(args.out).mkdir(parents=True, exist_ok=True)
    todo = units(args, range(args.seeds))
    if not args.summary_only:
        run_units(todo, args.workers)
    for u in todo:
        if unit_status(u) == "done":
            shutil.copy(u.run_dir / "metrics.csv", Path(args.out) / f"{u.method}_seed{u.seed}.csv")
    summarize(args)


if __name__ == "__main__":
    main()
