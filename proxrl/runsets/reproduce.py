"""``proxrl reproduce hopper|discrete``: the paper's empirical study, with several seeds.

hopper (Hopper-v5), every seed: PPO without entropy bonus (the paper's baseline); PC-PPO, entropy
statistic, k = 0.01, fast update (the paper's method); PC-PPO with the exact update (Algorithm 1);
PPO with an entropy bonus of 0.01 and of 0.001 (the variant the paper says drives the Gaussian's
variance to infinity).

discrete (CartPole-v1, Acrobot-v1, Categorical policy): PPO, PPO with an entropy bonus of 0.01 and
PC-PPO with the entropy statistic -- the paper's preliminary claim that in a finite action space
the bonus and PC-PPO perform similarly.

Writes one CSV per run, fig1_reward.png, fig2_entropy.png, fig3_entropy_bonus.png, summary.csv and
REPORT.md (per env for discrete), and judges each claim with the numbers.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
from proxrl.config import ConfigError, PPOConfig, TrainConfig, validate
from proxrl.plotting import plot_metric
from proxrl.rundir import check_creatable
from proxrl.runsets.runset import Unit, run_units, unit_status

__all__ = ["DISCRETE_METHODS", "HOPPER_METHODS", "TASKS", "reproduce", "reproduce_hopper", "summarize", "task_units"]

R = dataclasses.replace

MIN_SEEDS_FOR_VERDICTS = 3
"""Fewer seeds per method than this: REPORT.md gives no verdicts (a 95% CI over 1 or 2 seeds means nothing)."""

# each method is a change of the base config (so a base's PPO or proximity settings are kept)
HOPPER_METHODS: dict[str, Callable[[TrainConfig], TrainConfig]] = {
    "ppo": lambda c: R(c, algo="ppo"),
    "pc-ppo": lambda c: R(c, algo="pc-ppo"),
    "pc-ppo-exact": lambda c: R(c, algo="pc-ppo", update="exact"),
    "ppo-ent0.01": lambda c: R(c, algo="ppo", ppo=R(c.ppo, ent_coef=0.01)),
    "ppo-ent0.001": lambda c: R(c, algo="ppo", ppo=R(c.ppo, ent_coef=0.001)),
}

DISCRETE_METHODS: dict[str, Callable[[TrainConfig], TrainConfig]] = {
    "ppo": lambda c: R(c, algo="ppo"),
    "ppo-ent0.01": lambda c: R(c, algo="ppo", ppo=R(c.ppo, ent_coef=0.01)),
    "pc-ppo": lambda c: R(c, algo="pc-ppo"),
}

# CleanRL's classic-control PPO settings (4 envs x 128 steps, 4 epochs x 4 minibatches, lr 2.5e-4)
DISCRETE_BASE = TrainConfig(
    num_envs=4,
    ppo=PPOConfig(learning_rate=2.5e-4, num_steps=128, num_epochs=4, num_minibatches=4),
)


@dataclass(frozen=True)
class Task:
    """A reproduction: its envs, methods, base config and default length."""

    envs: tuple[str, ...]
    methods: dict[str, Callable[[TrainConfig], TrainConfig]]
    base: TrainConfig
    total_steps: int


TASKS = {
    "hopper": Task(("Hopper-v5",), HOPPER_METHODS, TrainConfig(), 1_000_000),
    "discrete": Task(("CartPole-v1", "Acrobot-v1"), DISCRETE_METHODS, DISCRETE_BASE, 200_000),
}


def task_units(
    methods: dict[str, Callable[[TrainConfig], TrainConfig]],
    seeds: int,
    total_steps: int,
    runs_dir: Path,
    env: str,
    base: TrainConfig,
) -> list[Unit]:
    """One unit per (method, seed), seed-major so that a partial set stays balanced."""
    units = []
    for seed in range(seeds):
        for method, change in methods.items():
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


def reproduce(
    task: str,
    seeds: int = 10,
    total_steps: int | None = None,
    out: Path | str | None = None,
    runs_dir: Path | str | None = None,
    workers: int | None = None,
    envs: tuple[str, ...] | None = None,
    base: TrainConfig | None = None,
    methods: tuple[str, ...] | None = None,
    command: str | None = None,
) -> dict[str, dict[str, dict[str, float]]] | None:
    """Run (or finish) every unit of ``task``, then write figures, summary.csv and REPORT.md.

    With one env the outputs go in ``out`` (default ``runs/reproduce/TASK``); with several, in
    ``out/<env>``. Returns per env the per-method statistics. ``methods`` runs only those methods (to
    spread a study over several invocations); the outputs are written once every method's runs are
    done. ``command`` is recorded in REPORT.md (default: the equivalent ``proxrl reproduce`` command).
    With fewer than :data:`MIN_SEEDS_FOR_VERDICTS` seeds the report has the table and the curves but
    no verdicts on the paper's claims.
    """
    if task not in TASKS:
        raise ConfigError("task", task, f"must be one of {', '.join(TASKS)}")
    spec = TASKS[task]
    unknown = set(methods or ()) - set(spec.methods)
    if unknown:
        raise ConfigError("methods", sorted(unknown), f"must be among {', '.join(spec.methods)}")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ConfigError("seeds", seeds, "must be an integer >= 1 (seeds per method)")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError("workers", workers, "must be an integer >= 1 (runs in parallel)")
    total_steps = spec.total_steps if total_steps is None else total_steps  # 0 is an error, not the default
    for name, folder in (("out", out), ("runs_dir", runs_dir)):
        if folder is not None and not str(folder).strip():
            raise ConfigError(name, str(folder), "must name a folder")
    out = Path(f"runs/reproduce/{task}" if out is None else out)
    runs_dir = Path(f"runs/reproduce-{task}" if runs_dir is None else runs_dir)
    envs = envs or spec.envs
    base = base or spec.base
    many = len(envs) > 1
    units = {
        env: task_units(spec.methods, seeds, total_steps, runs_dir / env if many else runs_dir, env, base)
        for env in envs
    }
    chosen = [u for us in units.values() for u in us if methods is None or u.method in methods]
    for name, folder in (("out", out), ("runs_dir", runs_dir)):  # before any work; nothing left behind
        check_creatable(folder, name, "--" + name.replace("_", "-"))
    for u in chosen:  # every run's config, before the first one trains
        validate(u.config)
    t0 = time.time()
    run_units(chosen, workers or os.cpu_count() or 1)
    wall = time.time() - t0
    if methods is not None and any(unit_status(u) != "done" for us in units.values() for u in us):
        return None
    if command is None:
        command = (
            f"proxrl reproduce {task} --seeds {seeds} --total-steps {total_steps} --out {out} --runs-dir {runs_dir}"
            + (f" --env {' '.join(envs)}" if envs != spec.envs else "")
        )
    results = {}
    for env, us in units.items():
        env_out = out / env if many else out
        env_out.mkdir(parents=True, exist_ok=True)
        for u in us:
            shutil.copy(u.run_dir / "metrics.csv", env_out / f"{u.method}_seed{u.seed}.csv")
        results[env] = summarize(env_out, list(spec.methods), seeds, env, command, wall)
    if many:
        lines = [f"# Reproduction: {task}", "", f"Command: `{command}`", ""]
        lines += [f"- [{env}]({env}/REPORT.md)" for env in envs]
        (out / "REPORT.md").write_text("\n".join(lines) + "\n")
    return results


def reproduce_hopper(seeds: int = 10, total_steps: int = 1_000_000, **kw: Any) -> dict[str, dict[str, float]]:
    """``proxrl reproduce hopper``; keyword ``env`` runs the same study on another env."""
    env = kw.pop("env", "Hopper-v5")
    return reproduce("hopper", seeds, total_steps, envs=(env,), **kw)[env]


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
        "final_log_std": float(np.mean([last(m, "log_std") for m in runs])) if "log_std" in runs[0] else np.nan,
        "initial_log_std": float(np.mean([m["log_std"][0] for m in runs])) if "log_std" in runs[0] else np.nan,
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
    if "log_std" in groups["ppo"][0]:
        plot_metric(
            bonus,
            "log_std",
            out / "fig3_entropy_bonus.png",
            "mean log-std of the policy",
            f"{env}: entropy bonus vs none (mean log-std)",
            bin_steps,
        )
    else:  # a Categorical policy has no std: show the bonus runs' entropy against PC-PPO's
        bonus |= {m: groups[m] for m in methods if m.startswith("pc-")}
        plot_metric(
            bonus,
            "entropy",
            out / "fig3_entropy_bonus.png",
            "policy entropy",
            f"{env}: entropy bonus vs PC-PPO",
            bin_steps,
        )

    cols = list(next(iter(stats.values())))
    with open(out / "summary.csv", "w") as fh:
        fh.write("method," + ",".join(cols) + "\n")
        for m, s in stats.items():
            fh.write(m + "," + ",".join(f"{s[c]:.4g}" for c in cols) + "\n")

    gaussian = "log_std" in groups["ppo"][0]
    claims = []
    if seeds >= MIN_SEEDS_FOR_VERDICTS:
        claims = _claims(groups, stats, window) if gaussian else _discrete_claims(groups, stats, window)
    lines = [
        f"# Reproduction of the paper's empirical study on {env}",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {os.cpu_count()} cores, {platform.platform()}, Python {platform.python_version()}; "
        f"proxrl {proxrl.__version__}, jax {jax.__version__}, gymnasium {gymnasium.__version__}. "
        f"Wall time of this invocation: {wall_s / 60:.1f} min (runs finished before it are skipped); the runs' own "
        "wall times add up to "
        f"{sum(float(r['time'][-1]) for rs in groups.values() for r in rs) / 3600:.1f} h "
        f"({len(methods)} methods x {seeds} seeds, run {os.cpu_count()} at a time).",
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
    lines += ["", "## The paper's claims", ""]
    if seeds >= MIN_SEEDS_FOR_VERDICTS:
        lines += ["| claim | verdict | numbers |", "|---|---|---|"]
        lines += [f"| {c} | {v} | {n} |" for c, v, n in claims]
    else:
        lines += [
            f"No verdicts: {seeds} seed(s) per method, and a verdict needs at least {MIN_SEEDS_FOR_VERDICTS} "
            "(rerun with --seeds 3 or more; finished runs are kept). The table and the curves above are complete."
        ]
    lines += ["", "![reward](fig1_reward.png)", "![entropy](fig2_entropy.png)", "![bonus](fig3_entropy_bonus.png)"]
    (out / "REPORT.md").write_text("\n".join(lines) + "\n")
    return stats


def _finals(runs: list, window: int) -> np.ndarray:
    return np.array([final_return(m["global_step"], m["episodic_return"], window) for m in runs])


def _discrete_claims(groups: dict, stats: dict, window: int) -> list[tuple[str, str, str]]:
    """The paper's preliminary finite-action claim: entropy bonus and PC-PPO perform similarly."""
    b, c = stats["ppo-ent0.01"], stats["pc-ppo"]
    lo, hi = bootstrap_diff_ci(_finals(groups["pc-ppo"], window), _finals(groups["ppo-ent0.01"], window))
    scale = max(abs(b["final_mean"]), abs(c["final_mean"]), 1e-8)
    similar = lo <= 0 <= hi
    out = [
        (
            "an entropy bonus and PC-PPO (entropy) reach similar reward in a finite action space",
            "held" if similar else "not held (the 95% CI of the difference excludes 0)",
            f"final return PC-PPO {c['final_mean']:.1f} vs bonus {b['final_mean']:.1f}; difference 95% CI "
            f"[{lo:.1f}, {hi:.1f}] (width {(hi - lo) / scale:.0%} of the return)",
        )
    ]
    ent = lambda runs: np.array(  # noqa: E731
        [float(np.nanmean(m["entropy"][m["global_step"] > m["global_step"].max() - window])) for m in runs]
    )
    for name, label in (("ppo-ent0.01", "the entropy bonus"), ("pc-ppo", "PC-PPO")):
        lo, hi = bootstrap_diff_ci(ent(groups[name]), ent(groups["ppo"]))
        out.append(
            (
                f"{label} keeps more entropy than PPO",
                _verdict(lo, hi),
                f"final entropy {stats[name]['final_entropy']:.3f} vs PPO {stats['ppo']['final_entropy']:.3f}; "
                f"difference 95% CI [{lo:.3f}, {hi:.3f}]",
            )
        )
    return out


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
