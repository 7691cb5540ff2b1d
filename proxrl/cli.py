"""Command line: ``proxrl train``, ``proxrl resume`` and ``proxrl eval`` (tyro; every field is documented in --help)."""

from __future__ import annotations

import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from proxrl.checkpoint import CheckpointError
from proxrl.config import ConfigError, TrainConfig
from proxrl.evaluate import RenderUnavailable

__all__ = ["main", "EvalArgs", "ResumeArgs"]


@dataclass
class EvalArgs:
    """Evaluate the deterministic (mean-action) policy of a run with its saved normaliser."""

    run_dir: Annotated[str, tyro.conf.Positional]
    """Run directory written by ``proxrl train``."""
    episodes: int = 10
    """Number of evaluation episodes."""
    seed: int = 12345
    """Seed of the evaluation env."""
    video: bool = False
    """Write an MP4 of the first episode to RUN_DIR/videos (needs MuJoCo rendering and moviepy)."""


@dataclass
class ResumeArgs:
    """Continue a run from its newest intact checkpoint (bit-identical for MuJoCo and classic-control envs)."""

    run_dir: Annotated[str, tyro.conf.Positional]
    """Run directory written by ``proxrl train``."""
    checkpoint: str | None = None
    """Resume from this checkpoint file of the run instead of the newest intact one (newer checkpoints are
    renamed aside, never deleted)."""


@dataclass
class ReproduceArgs:
    """Reproduce the paper's empirical study (resumable: rerun the same command to continue)."""

    task: Annotated[Literal["hopper", "discrete"], tyro.conf.Positional]
    """hopper: PPO, PC-PPO fast and exact, PPO with entropy bonus 0.01 / 0.001 on Hopper-v5;
    discrete: PPO, PPO + entropy bonus, PC-PPO on CartPole-v1 and Acrobot-v1."""
    seeds: int = 10
    """Seeds per method."""
    total_steps: int | None = None
    """Environment steps per run (default: hopper 1,000,000; discrete 200,000)."""
    out: str | None = None
    """Output folder for CSVs, figures, summary.csv and REPORT.md (default results/TASK)."""
    runs_dir: str | None = None
    """Folder of the run directories (default runs/reproduce-TASK)."""
    workers: int | None = None
    """Runs in parallel (default: number of cores)."""
    methods: tuple[str, ...] | None = None
    """Only these methods' runs (outputs are written once all methods are done)."""


@dataclass
class PlotArgs:
    """Draw mean-over-seeds curves with 95% bootstrap bands for any set of runs."""

    run_dirs: Annotated[tuple[str, ...], tyro.conf.Positional]
    """Run directories (or metrics CSVs); names ending in _seedN are grouped."""
    out: str = "plot.png"
    """Output PNG."""
    column: str = "episodic_return"
    """metrics.csv column to plot (e.g. entropy, log_std)."""


@dataclass
class SweepArgs:
    """Grid or random search over config fields from a TOML spec (resumable; see docs/sweeps.md)."""

    spec: Annotated[str, tyro.conf.Positional]
    """TOML spec file."""
    out: str | None = None
    """Sweep folder (default runs/sweeps/<spec name>)."""
    workers: int = 2
    """Trials in parallel with the local backend."""
    backend: Literal["local", "ray"] = "local"
    """local: processes on this machine; ray: Ray Tune (pip install 'proxrl[ray]')."""
    ray_address: str | None = None
    """Address of an existing Ray cluster (default: a local instance on 127.0.0.1)."""


@dataclass
class SummarizeArgs:
    """Per-configuration aggregates of a sweep: final return mean, IQM and 95% CI, best first."""

    sweep_dir: Annotated[str, tyro.conf.Positional]
    """Folder written by proxrl sweep."""


def _sweep(args: SweepArgs) -> int:
    from proxrl.experiments.sweep import load_spec, run_sweep

    out = args.out or f"runs/sweeps/{load_spec(args.spec).get('name', Path(args.spec).stem)}"
    run_sweep(args.spec, out, args.workers, args.backend, args.ray_address)
    print(f"sweep done: {out} (proxrl summarize {out})")
    return 0


def _summarize(args: SummarizeArgs) -> int:
    from rich.console import Console
    from rich.table import Table

    from proxrl.experiments.sweep import summarize_sweep

    rows = summarize_sweep(args.sweep_dir)
    table = Table(title=f"{args.sweep_dir}: final return per configuration (best first)")
    cols = [c for c in dict.fromkeys(k for r in rows for k in r) if c != "config_id"]
    for c in cols:
        table.add_column(c)
    for r in rows:
        table.add_row(*[f"{r[c]:.4g}" if isinstance(r.get(c), float) else str(r.get(c, "")) for c in cols])
    Console().print(table)
    print(f"wrote {Path(args.sweep_dir) / 'summary.csv'}")
    return 0


def _reproduce(args: ReproduceArgs) -> int:
    from proxrl.experiments.reproduce import reproduce

    out = args.out or f"results/{args.task}"
    done = reproduce(args.task, args.seeds, args.total_steps, out, args.runs_dir, args.workers, methods=args.methods)
    print(f"wrote {out}/REPORT.md" if done is not None else "runs done; other methods remain before the report")
    return 0


def _plot(args: PlotArgs) -> int:
    from proxrl.plotting import group_runs, plot_metric

    plot_metric(group_runs(args.run_dirs), args.column, args.out, args.column, args.column)
    print(f"wrote {args.out}")
    return 0


def _train(cfg: TrainConfig, resume_dir: str | None = None, checkpoint: str | None = None) -> int:
    from proxrl.train import resume, train

    result = resume(resume_dir, checkpoint=checkpoint) if resume_dir is not None else train(cfg)
    cfg = result.config
    if result.interrupted:
        step = _last(result).get("global_step", 0)
        print(f"interrupted at {step} steps; checkpoint written: proxrl resume {cfg.run_dir}")
        return 130
    for r in result.members or [result]:
        last = _last(r)
        rets = [m["charts/episodic_return"] for m in r.metrics[-10:] if not math.isnan(m["charts/episodic_return"])]
        mean_ret = sum(rets) / len(rets) if rets else float("nan")
        seed = f"seed {r.config.seed}: " if result.members else ""
        sps = last.get("charts/sps", 0) * max(1, len(result.members))
        print(
            f"{seed}done: {last.get('global_step', 0)} steps, {sps:.0f} steps/s{' (all seeds)' if seed else ''}, "
            f"mean episodic return (last 10 iterations) {mean_ret:.1f}"
            + (f", run dir {r.config.run_dir}" if r.config.run_dir else "")
        )
    return 0


def _last(result: Any) -> dict[str, float]:
    r = result.members[0] if result.members else result
    return r.metrics[-1] if r.metrics else {}


def _eval(args: EvalArgs) -> int:
    from proxrl.evaluate import evaluate

    returns, video = evaluate(Path(args.run_dir), args.episodes, args.seed, args.video)
    import numpy as np

    print(f"{args.episodes} episodes: return {np.mean(returns):.1f} +- {np.std(returns):.1f}")
    if video:
        print(f"video: {video}")
    return 0


MOVED_FLAGS = {"--proximity.update": "--update", "--proximity.exact.": "--exact."}
"""Flags of proxrl 0.1 that moved: the update and the exact update's settings belong to the run."""


def moved_flag(argv: list[str]) -> str | None:
    """A one-line error for the first flag of ``argv`` that moved (see :data:`MOVED_FLAGS`), else None."""
    for arg in argv:
        for old, new in MOVED_FLAGS.items():
            if arg.startswith(old):
                flag = arg.split("=", 1)[0]
                return f"{flag} has moved to {new + flag[len(old) :] if old.endswith('.') else new}"
    return None


def _one_line_warning(message: Any, category: type[Warning], *args: Any, **kwargs: Any) -> None:
    print(f"proxrl: warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``proxrl`` command."""
    from proxrl._jax_setup import configure_jax

    configure_jax()  # the command line is an entry point: it may set JAX's global options
    moved = moved_flag(sys.argv[1:] if argv is None else argv)
    if moved is not None:
        print(f"proxrl: error: {moved}", file=sys.stderr)
        return 2
    cmd = tyro.extras.subcommand_cli_from_dict(
        {
            "train": TrainConfig,
            "resume": ResumeArgs,
            "eval": EvalArgs,
            "reproduce": ReproduceArgs,
            "plot": PlotArgs,
            "sweep": SweepArgs,
            "summarize": SummarizeArgs,
        },
        args=argv,
        prog="proxrl",
        description="proxrl: proximity-constrained reinforcement learning",
    )
    shown, warnings.showwarning = warnings.showwarning, _one_line_warning
    try:
        if isinstance(cmd, TrainConfig):
            return _train(cmd)
        if isinstance(cmd, ResumeArgs):
            return _train(TrainConfig(), cmd.run_dir, cmd.checkpoint)
        if isinstance(cmd, ReproduceArgs):
            return _reproduce(cmd)
        if isinstance(cmd, PlotArgs):
            return _plot(cmd)
        if isinstance(cmd, SweepArgs):
            return _sweep(cmd)
        if isinstance(cmd, SummarizeArgs):
            return _summarize(cmd)
        return _eval(cmd)
    except (ConfigError, CheckpointError, RenderUnavailable) as e:
        print(f"proxrl: error: {e}", file=sys.stderr)
        return 2
    finally:
        warnings.showwarning = shown


if __name__ == "__main__":
    sys.exit(main())
