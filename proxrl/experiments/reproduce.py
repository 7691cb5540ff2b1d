"""``proxrl reproduce hopper``: the paper's empirical study on Hopper-v5, with several seeds.

Methods (every seed): PPO without entropy bonus (the paper's baseline); PC-PPO, entropy statistic,
k = 0.01, fast update (the paper's method); PC-PPO with the exact update (Algorithm 1); PPO with
an entropy bonus of 0.01 and of 0.001 (the variant the paper says drives the Gaussian's variance
to infinity). Writes one CSV per run, fig1_reward.png, fig2_entropy.png, fig3_entropy_bonus.png,
summary.csv and REPORT.md, and judges each of the paper's claims with the numbers.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from proxrl.analysis import (
    area_under_curve,
    binned_curve,
    bootstrap_ci,
    bootstrap_diff_ci,
    collapsed,
    final_return,
    iqm,
    read_metrics,
)
from proxrl.config import TrainConfig
from proxrl.experiments.runset import Unit, run_units
from proxrl.plotting import plot_metric

__all__ = ["HOPPER_METHODS", "hopper_units", "reproduce_hopper", "summarize"]

R = dataclasses.replace

# each method is a change of the base config (so a base's PPO or proximity settings are kept)
HOPPER_METHODS: dict[str, Callable[[TrainConfig], TrainConfig]] = {
    "ppo": lambda c: R(c, algo="ppo"),
    "pc-ppo": lambda c: R(c, algo="pc-ppo"),
    "pc-ppo-exact": lambda c: R(c, algo="pc-ppo", proximity=R(c.proximity, update="exact")),
    "ppo-ent0.01": lambda c: R(c, algo="ppo", ppo=R(c.ppo, ent_coef=0.01)),
    "ppo-ent0.001": lambda c: R(c, algo="ppo", ppo=R(c.ppo, ent_coef=0.001)),
}


def hopper_units(
    seeds: int, total_steps: int, runs_dir: Path, env: str = "Hopper-v5", base: TrainConfig | None = None
) -> list[Unit]:
    """One unit per (method, seed), seed-major so that a partial set stays balanced."""
    base = base or TrainConfig()
    units = []
    for seed in range(seeds):
        for method, change in HOPPER_METHODS.items():
            cfg = dataclasses.replace(
                change(base),
                env=env,
                seed=seed,
                total_steps=total_steps,
                run_dir=str(runs_dir / f"{method}_seed{seed}"),
                progress=False,
                tensorboard=False,
            )
            units.append(Unit(method, seed, cfg))
    return units


def reproduce_hopper(
    seeds: int = 10,
    total_steps: int = 1_000_000,
    out: Path | str = "results/hopper",
    runs_dir: Path | str = "runs/reproduce-hopper",
    workers: int | None = None,
    env: str = "Hopper-v5",
    base: TrainConfig | None = None,
) -> dict[str, dict[str, float]]:
    """Run (or finish) every unit, then write the figures, summary.csv and REPORT.md under ``out``."""
    out, runs_dir = Path(out), Path(runs_dir)
    out.mkdir(parents=True, exist_ok=True)
    units = hopper_units(seeds, total_steps, runs_dir, env, base)
    t0 = time.time()
    run_units(units, workers or os.cpu_count() or 1)
    for u in units:
        shutil.copy(u.run_dir / "metrics.csv", out / f"{u.method}_seed{u.seed}.csv")
    command = f"proxrl reproduce hopper --seeds {seeds} --total-steps {total_steps} --out {out}"
    return summarize(out, list(HOPPER_METHODS), seeds, env, command, time.time() - t0)


def _method_stats(runs: list[dict[str, np.ndarray]], edges: np.ndarray, window: int) -> dict[str, float]:
    finals = np.array([final_return(m["global_step"], m["episodic_return"], window) for m in runs])
    curves = [binned_curve(m["global_step"], m["episodic_return"], edges) for m in runs]
    last = lambda m, c: float(np.nanmean(m[c][m["global_step"] > m["global_step"].max() - window]))  # noqa: E731
    lo, hi = bootstrap_ci(finals) if len(finals) > 1 else (float("nan"), float("nan"))
    return {
        "seeds": len(runs),
        "final_mean": float(finals.mean()),
        "final_iqm": iqm(finals),
        "final_ci_lo": lo,
        "final_ci_hi": hi,
        "final_std_across_seeds": float(finals.std(ddof=1)) if len(finals) > 1 else 0.0,
        "auc": float(np.mean([area_under_curve(c) for c in curves])),
        "collapses": int(sum(collapsed(c) for c in curves)),
        "final_entropy": float(np.mean([last(m, "entropy") for m in runs])),
        "final_log_std": float(np.mean([last(m, "log_std") for m in runs])),
        "initial_log_std": float(np.mean([m["log_std"][0] for m in runs])),
    }


def _verdict(lo: float, hi: float) -> str:
    if lo > 0:
        return "held"
    if hi < 0:
        return "contradicted"
    return "not shown (95% CI of the difference includes 0)"


def summarize(
    out: Path, methods: list[str], seeds: int, env: str, command: str, wall_s: float
) -> dict[str, dict[str, float]]:
    """Figures, summary.csv and REPORT.md from the per-run CSVs in ``out``."""
    import gymnasium
    import jax

    import proxrl

    groups = {m: [read_metrics(out / f"{m}_seed{s}.csv") for s in range(seeds)] for m in methods}
    max_step = max(float(r["global_step"].max()) for runs in groups.values() for r in runs)
    window = int(min(100_000, max(1, max_step // 10)))
    bin_steps = int(min(50_000, max(1, max_step // 10)))
    edges = np.arange(0, max_step + bin_steps, bin_steps)
    stats = {m: _method_stats(runs, edges, window) for m, runs in groups.items()}

    plot_metric(
        groups,
        "episodic_return",
        out / "fig1_reward.png",
        "episode average reward",
        f"{env}: episodic return (mean over seeds, 95% bootstrap CI)",
        bin_steps,
    )
    plot_metric(
        groups,
        "entropy",
        out / "fig2_entropy.png",
        "policy entropy",
        f"{env}: policy entropy (mean over seeds, 95% bootstrap CI)",
        bin_steps,
    )
    bonus = {m: groups[m] for m in methods if m == "ppo" or m.startswith("ppo-ent")}
    plot_metric(
        bonus,
        "log_std",
        out / "fig3_entropy_bonus.png",
        "mean log-std of the policy",
        f"{env}: entropy bonus vs none (mean log-std)",
        bin_steps,
    )

    cols = list(next(iter(stats.values())))
    with open(out / "summary.csv", "w") as fh:
        fh.write("method," + ",".join(cols) + "\n")
        for m, s in stats.items():
            fh.write(m + "," + ",".join(f"{s[c]:.4g}" for c in cols) + "\n")

    claims = _claims(groups, stats, window)
    lines = [
        f"# Reproduction of the paper's empirical study on {env}",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {os.cpu_count()} cores, {platform.platform()}, Python {platform.python_version()}; "
        f"proxrl {proxrl.__version__}, jax {jax.__version__}, gymnasium {gymnasium.__version__}. "
        f"Wall time of the last invocation: {wall_s / 60:.1f} min.",
        "",
        f"Final return: mean episodic return over the last {window:,} steps of each run. CI: 95% percentile "
        "bootstrap over seeds. AUC: mean of the return curve over training (50k-step bins). Collapse: the "
        "binned return fell below half its best and stayed there.",
        "",
        "| method | seeds | final return | IQM | 95% CI | across-seed std | AUC | collapses | final entropy |"
        " final log-std |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m, s in stats.items():
        lines.append(
            f"| {m} | {s['seeds']} | {s['final_mean']:.0f} | {s['final_iqm']:.0f} | [{s['final_ci_lo']:.0f}, "
            f"{s['final_ci_hi']:.0f}] | {s['final_std_across_seeds']:.0f} | {s['auc']:.0f} | {s['collapses']} | "
            f"{s['final_entropy']:.2f} | {s['final_log_std']:.2f} |"
        )
    lines += ["", "## The paper's claims", "", "| claim | verdict | numbers |", "|---|---|---|"]
    lines += [f"| {c} | {v} | {n} |" for c, v, n in claims]
    lines += ["", "![reward](fig1_reward.png)", "![entropy](fig2_entropy.png)", "![bonus](fig3_entropy_bonus.png)"]
    (out / "REPORT.md").write_text("\n".join(lines) + "\n")
    return stats


def _claims(groups: dict, stats: dict, window: int) -> list[tuple[str, str, str]]:
    out = []
    if "ppo" not in stats or "pc-ppo" not in stats:
        return out
    p, c = stats["ppo"], stats["pc-ppo"]
    last = lambda runs, col: np.array(  # noqa: E731
        [float(np.nanmean(m[col][m["global_step"] > m["global_step"].max() - window])) for m in runs]
    )
    fin = lambda runs: np.array([final_return(m["global_step"], m["episodic_return"], window) for m in runs])  # noqa: E731
    stable = c["collapses"] <= p["collapses"] and c["final_std_across_seeds"] < p["final_std_across_seeds"]
    out.append(
        (
            "PC-PPO learns more stably than PPO",
            "held" if stable else "not shown",
            f"collapses {c['collapses']} vs {p['collapses']}; across-seed std of final return "
            f"{c['final_std_across_seeds']:.0f} vs {p['final_std_across_seeds']:.0f}",
        )
    )
    lo, hi = bootstrap_diff_ci(fin(groups["pc-ppo"]), fin(groups["ppo"]))
    out.append(
        (
            "PC-PPO reaches a higher reward than PPO",
            _verdict(lo, hi),
            f"final return {c['final_mean']:.0f} vs {p['final_mean']:.0f}; difference 95% CI [{lo:.0f}, {hi:.0f}]",
        )
    )
    lo, hi = bootstrap_diff_ci(last(groups["pc-ppo"], "entropy"), last(groups["ppo"], "entropy"))
    out.append(
        (
            "PC-PPO explores more (higher policy entropy) than PPO",
            _verdict(lo, hi),
            f"final entropy {c['final_entropy']:.2f} vs {p['final_entropy']:.2f}; difference 95% CI "
            f"[{lo:.2f}, {hi:.2f}]",
        )
    )
    for m in [m for m in stats if m.startswith("ppo-ent")]:
        s = stats[m]
        rise = s["final_log_std"] - s["initial_log_std"]
        runs = groups[m]
        slopes = [np.polyfit(r["global_step"][-20:], r["log_std"][-20:], 1)[0] * 1e5 for r in runs]
        growing = float(np.mean([x > 0 for x in slopes]))
        diverges = rise > 1.0 and growing >= 0.5
        out.append(
            (
                f"an entropy bonus ({m}) drives the Gaussian's variance to infinity",
                "held" if diverges else "not shown",
                f"mean log-std {s['initial_log_std']:.2f} -> {s['final_log_std']:.2f} (PPO: {p['final_log_std']:.2f});"
                f" still rising at the end in {growing:.0%} of runs",
            )
        )
    return out
