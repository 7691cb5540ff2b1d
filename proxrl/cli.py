"""The proxrl command: train, resume, eval, reproduce, plot, sweep and summarize (tyro; every field is
documented in --help). Errors are one line on stderr (exit status 2), never a traceback."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import math
import os
import re
import shlex
import signal
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from proxrl.config import INT32_MAX, ConfigError, TrainConfig, closest
from proxrl.errors import ProxrlError, StopNow
from proxrl.plan import resolve
from proxrl.plugins import EnvKwargs, Imports, import_modules

__all__ = ["main", "EvalArgs", "ResumeArgs", "TrainArgs", "check_train_args", "default_run_dir", "one_line"]


@dataclass
class TrainArgs:
    """Train PPO, PC-PPO, A2C or PC-A2C; the run is saved in runs/ALGO-ENV-sSEED-TIME unless --run-dir says
    where (or --no-save)."""

    config: Annotated[TrainConfig, tyro.conf.arg(name="")] = field(default_factory=TrainConfig)
    save: bool = True
    """Save the run (without --run-dir, in runs/ALGO-ENV-sSEED-TIME); --no-save writes nothing to disk."""
    track: bool = False
    """Log the run to Weights & Biases (pip install 'proxrl[wandb]'; WANDB_MODE=offline works without an account)."""
    wandb_project: str = "proxrl"
    """W&B project of --track."""
    wandb_entity: str | None = None
    """W&B entity (team or user) of --track (default: yours)."""
    eval_every: int = 0
    """Every this many iterations, evaluate the policy in deterministic episodes of its own env (logged under
    eval/ in RUN/eval.csv, TensorBoard and W&B; checkpoint_every is lowered to divide it); 0: never."""
    eval_episodes: int = 5
    """Episodes of each --eval-every evaluation."""


@dataclass
class EvalArgs:
    """Evaluate the policy of a run with its saved normaliser: mean +- std return over episodes."""

    run_dir: Annotated[str, tyro.conf.Positional]
    """Run directory written by proxrl train."""
    episodes: int = 10
    """Number of evaluation episodes."""
    seed: int = 12345
    """Seed of the evaluation env."""
    num_envs: int = 1
    """Run the episodes in a vector of this many envs (each env a fixed share of them; env i seeded SEED + i)."""
    deterministic: bool = True
    """The mean (most likely) action; --no-deterministic samples from the policy (seeded by --seed)."""
    video: bool = False
    """Write MP4s of the first --video-episodes episodes to RUN_DIR/videos (one env; needs MuJoCo rendering and
    moviepy: pip install 'proxrl[video]'; on a machine without a GPU MUJOCO_GL=egl with Mesa works)."""
    video_episodes: int = 1
    """Episodes recorded with --video."""
    imports: Imports = ()
    """Modules to import first (besides those the run saved), e.g. one that registers its env."""


@dataclass
class ResumeArgs:
    """Continue a run from its newest intact checkpoint (bit-identical for MuJoCo and classic-control envs)."""

    run_dir: Annotated[str, tyro.conf.Positional]
    """Run directory written by proxrl train."""
    total_steps: int | None = None
    """Extend the run (finished or interrupted) to this many environment steps. Schedules that run to the end
    of training are recomputed for the new length: the annealed learning rate continues as in a run of
    TOTAL_STEPS from the start, i.e. it jumps from near 0 back up to lr * (1 - steps_done / TOTAL_STEPS) and
    anneals to 0 again; a linear k schedule likewise. Without it the run continues to its own total_steps."""
    imports: Imports = ()
    """Modules to import first (besides those the run saved)."""
    checkpoint: str | None = None
    """Resume from this checkpoint file of the run instead of the newest intact one (newer checkpoints are
    renamed aside, never deleted)."""


@dataclass
class ReproduceArgs:
    """Reproduce the paper's empirical study (resumable: rerun the same command to continue)."""

    task: Annotated[Literal["hopper", "discrete"], tyro.conf.Positional]
    """hopper: methods ppo, pc-ppo, pc-ppo-exact, ppo-ent0.01, ppo-ent0.001 on Hopper-v5;
    discrete: methods ppo, ppo-ent0.01, pc-ppo on CartPole-v1 and Acrobot-v1."""
    seeds: int = 10
    """Seeds per method (verdicts on the paper's claims need at least 3)."""
    total_steps: int | None = None
    """Environment steps per run (default: hopper 1,000,000; discrete 200,000)."""
    out: str | None = None
    """Output folder for CSVs, figures, summary.csv and REPORT.md (default runs/reproduce/TASK)."""
    runs_dir: str | None = None
    """Folder of the run directories (default runs/reproduce-TASK)."""
    workers: int | None = None
    """Runs in parallel (default: number of cores)."""
    methods: tuple[str, ...] | None = None
    """Only these methods' runs (outputs are written once all methods are done). hopper: ppo, pc-ppo,
    pc-ppo-exact, ppo-ent0.01, ppo-ent0.001; discrete: ppo, ppo-ent0.01, pc-ppo."""
    env: tuple[str, ...] | None = None
    """Run the task's methods on these env ids instead (e.g. mymodule:MyEnv-v0)."""
    env_kwargs: EnvKwargs = field(default_factory=dict)
    """Keyword arguments of the env's constructor, KEY=VALUE."""
    imports: Imports = ()
    """Modules to import first (they register envs, statistics or distances); repeatable."""


@dataclass
class PlotArgs:
    """Draw mean-over-seeds curves with 95% bootstrap bands for any set of runs."""

    run_dirs: Annotated[tuple[str, ...], tyro.conf.Positional]
    """Run directories (or metrics CSVs); names ending in _seedN are grouped, so are the seeds of proxrl's own
    names (runs/ppo-CartPole-v1-s0-TIME, runs/ppo-CartPole-v1-s1-TIME: the curve ppo-CartPole-v1), and a
    folder of seeds written by --num-seeds (runs/g with runs/g/seed0, runs/g/seed1, ...) is one group."""
    out: str = "plot.png"
    """Output image: .png, .pdf, .svg or another format matplotlib writes (a name without one gets .png; the
    command prints the file it wrote)."""
    column: str = "episodic_return"
    """metrics.csv column to plot (e.g. entropy, log_std)."""
    per_seed: bool = False
    """Also draw each run as a thin line."""
    bins: int = 100
    """Number of step bins of the curves, 1 to 10,000 (fewer when the runs have fewer iterations)."""


@dataclass
class SweepArgs:
    """Grid or random search over config fields from a TOML spec (resumable; see docs/sweeps.md)."""

    spec: Annotated[str, tyro.conf.Positional]
    """TOML spec file."""
    out: str | None = None
    """Sweep folder (default runs/sweeps/<spec name>)."""
    workers: int = 2
    """Trials in parallel with the local backend (1 to 1,024). Ctrl-C (or SIGTERM) launches no more trials and
    lets the running ones checkpoint; rerun the same command to resume."""
    backend: Literal["local", "ray"] = "local"
    """local: processes on this machine; ray: Ray Tune (pip install 'proxrl[ray]')."""
    ray_address: str | None = None
    """Address of an existing Ray cluster (default: a local instance on 127.0.0.1)."""
    imports: Imports = ()
    """Modules to import first (they register envs, statistics or distances); repeatable. The spec's base
    can also set env = "mymodule:MyEnv-v0", env_kwargs = {...} and imports = [...]."""


@dataclass
class SummarizeArgs:
    """Per-configuration aggregates of a sweep: final return mean, IQM and 95% CI, best first."""

    sweep_dir: Annotated[str, tyro.conf.Positional]
    """Folder written by proxrl sweep."""


MAX_WORKERS = 1024
"""The most --workers of a run set (trials or runs in parallel on this machine)."""
MAX_SEEDS = 1000
"""The most --seeds of proxrl reproduce."""
MAX_EVAL_EPISODES = 1_000_000
"""The most --episodes of proxrl eval."""
MAX_EVAL_ENVS = 1024
"""The most --num-envs of proxrl eval (each env is a simulator of its own)."""
MAX_BINS = 10_000
"""The most --bins of proxrl plot."""


def _int_in(name: str, value: Any, least: int, most: int) -> None:
    """ConfigError naming ``name`` unless ``value`` is an integer in [least, most]."""
    if isinstance(value, bool) or not isinstance(value, int) or not least <= value <= most:
        if least == 1:
            raise ConfigError(name, value, f"must be a positive integer (at most {most:,})")
        raise ConfigError(name, value, f"must be an integer in [{least:,}, {most:,}]")


def _not_blank(name: str, value: str, what: str) -> None:
    if not value.strip():
        raise ConfigError(name, value, f"must name {what}")


def _output_folder(name: str, value: str, what: str) -> None:
    """ConfigError unless ``value`` names a folder that is writable or can be created (checked before any
    work; nothing is left behind by the check)."""
    from proxrl.rundir import check_creatable

    _not_blank(name, value, what)
    check_creatable(Path(value), name, "--" + name.replace("_", "-"))


def _existing_folder(name: str, value: str, what: str) -> Path:
    """``value`` as a Path; ConfigError unless it is an existing folder (``what`` says which)."""
    _not_blank(name, value, what)
    p = Path(value)
    if not p.exists():
        raise ConfigError(name, value, f"does not exist; give {what}")
    if not p.is_dir():
        raise ConfigError(name, value, f"is a file, not a folder; give {what}")
    return p


def _jax_entry() -> None:
    """Set JAX's global options (:func:`proxrl._jax_setup.configure_jax`): the command line is an entry point.
    Each command that runs JAX calls it once its arguments are checked and before any ``--import`` (a user
    module may make a JAX array, after which the options no longer apply), so that ``--help`` and errors in
    the arguments answer without importing JAX."""
    from proxrl._jax_setup import configure_jax

    configure_jax()


def _sweep(args: SweepArgs) -> int:
    from proxrl.runsets.sweep import load_spec, run_sweep, sweep_units

    _int_in("workers", args.workers, 1, MAX_WORKERS)
    if args.backend != "ray" and args.ray_address is not None:
        raise ConfigError(
            "ray_address", args.ray_address, "applies to --backend ray only: add --backend ray, or drop --ray-address"
        )
    if args.backend == "ray":
        try:
            import ray.tune  # noqa: F401
        except ImportError as e:
            raise ConfigError("backend", "ray", f"needs Ray Tune: pip install 'proxrl[ray]' ({e})") from None
    spec = load_spec(args.spec)
    _jax_entry()  # before any user module: --import, and the spec's own imports (checked in sweep_units)
    import_modules(args.imports, "import")
    out = args.out if args.out is not None else f"runs/sweeps/{spec.get('name', Path(args.spec).stem)}"
    _output_folder("out", out, "the sweep's folder")
    sweep_units(spec, Path(out))  # every trial's config validated before anything is written
    run_sweep(args.spec, out, args.workers, args.backend, args.ray_address)
    _decided(0)
    print(f"sweep done: {out} (proxrl summarize {out})")
    return 0


def _summarize(args: SummarizeArgs) -> int:
    folder = _existing_folder("sweep_dir", args.sweep_dir, "a folder written by proxrl sweep")
    if not (folder / "sweep.json").is_file():
        raise ConfigError("sweep_dir", args.sweep_dir, "must be a folder written by proxrl sweep (holds no sweep.json)")
    from rich.console import Console
    from rich.table import Table

    from proxrl.runsets.sweep import summarize_sweep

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


def _reproduce(args: ReproduceArgs, argv: list[str]) -> int:
    from proxrl.runsets.reproduce import TASKS, reproduce

    _int_in("seeds", args.seeds, 1, MAX_SEEDS)
    if args.workers is not None:
        _int_in("workers", args.workers, 1, MAX_WORKERS)
    if args.total_steps is not None:
        from proxrl.config import INT64_MAX

        _int_in("total_steps", args.total_steps, 1, INT64_MAX)
    for name, value in (("methods", args.methods), ("env", args.env)):
        if value is not None and not value:
            raise ConfigError(name, value, f"needs at least one value (or leave --{name} out)")
    _jax_entry()
    import_modules(args.imports, "import")
    task = TASKS[args.task]
    base = task.base
    if args.env_kwargs or args.imports:
        base = dataclasses.replace(base, env_kwargs=dict(args.env_kwargs), imports=tuple(args.imports))
    out = args.out if args.out is not None else f"runs/reproduce/{args.task}"
    done = reproduce(
        args.task,
        args.seeds,
        args.total_steps,
        out,
        args.runs_dir,
        args.workers,
        envs=args.env,
        base=base,
        methods=args.methods,
        command=shlex.join(["proxrl", *argv]),
    )
    _decided(0)
    print(f"wrote {out}/REPORT.md" if done is not None else "runs done; other methods remain before the report")
    return 0


def plot_output(out: str) -> Path:
    """The file ``proxrl plot --out OUT`` writes: OUT itself, or OUT.png when OUT has no extension (what the
    command prints); ConfigError for a blank name, a folder, an extension matplotlib cannot write or a
    folder above it that cannot be created."""
    from matplotlib.backend_bases import FigureCanvasBase

    from proxrl.rundir import check_creatable

    _not_blank("out", out, "the image file to write (e.g. plot.png)")
    path = Path(out)
    if path.is_dir() or out.endswith(os.sep):
        raise ConfigError("out", out, "is a folder; give the image file to write (e.g. plot.png)")
    if not path.suffix:
        path = path.with_name(path.name + ".png")
    formats = sorted(FigureCanvasBase.get_supported_filetypes())
    if path.suffix[1:].lower() not in formats:
        raise ConfigError(
            "out",
            out,
            f"has the extension {path.suffix!r}, which matplotlib cannot write: use one of {', '.join(formats)}",
        )
    try:
        check_creatable(path.parent, "out", "--out")
    except ConfigError as e:
        raise ConfigError("out", out, f"its folder {path.parent} {e.allowed}") from None
    if path.exists() and not os.access(path, os.W_OK):
        raise ConfigError("out", out, "is a file this user cannot overwrite")
    return path


def _plot(args: PlotArgs) -> int:
    from proxrl.plotting import group_runs, plot_metric

    if not args.run_dirs:
        raise ConfigError("run_dirs", args.run_dirs, "give at least one run directory (or metrics CSV)")
    _int_in("bins", args.bins, 1, MAX_BINS)
    out = plot_output(args.out)
    groups = group_runs(args.run_dirs)
    columns = sorted({c for runs in groups.values() for m in runs for c in m})
    if not any(args.column in m for runs in groups.values() for m in runs):
        raise ConfigError("column", args.column, f"is not a metrics.csv column{closest(args.column, columns)}")
    plot_metric(groups, args.column, out, args.column, args.column, bins=args.bins, per_seed=args.per_seed)
    _decided(0)
    print(f"wrote {out}")
    return 0


def default_run_dir(cfg: TrainConfig, root: str = "runs") -> str:
    """``runs/<algo>-<env>-s<seed>-<YYYYmmdd-HHMMSS>`` (CleanRL's habit), made unique with a suffix."""
    env = re.sub(r"[^A-Za-z0-9._-]+", "_", cfg.env)
    base = f"{root}/{cfg.algo}-{env}-s{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    path, n = base, 1
    while Path(path).exists():
        n += 1
        path = f"{base}-{n}"
    return path


def _describe_steps(cfg: TrainConfig) -> str:
    steps = cfg.num_iterations * cfg.batch_size
    text = f"{cfg.num_iterations} iterations x {cfg.num_envs} envs x {cfg.onpolicy.num_steps} steps = {steps:,} steps"
    if steps != cfg.total_steps:
        text += f" (total_steps {cfg.total_steps:,} rounded down to whole batches of {cfg.batch_size:,})"
    return text + (f", seeds {cfg.seed}..{cfg.seed + cfg.num_seeds - 1}" if cfg.num_seeds > 1 else "")


def check_train_args(args: TrainArgs) -> None:
    """ConfigError for a setting of the train command's own (--eval-every, --eval-episodes, --run-dir against
    --save), used or not."""
    for name, value, least in (("eval_every", args.eval_every, 0), ("eval_episodes", args.eval_episodes, 1)):
        if not isinstance(value, int) or isinstance(value, bool) or not least <= value <= INT32_MAX:
            raise ConfigError(name, value, f"must be an integer in [{least}, {INT32_MAX:,}]")
    run_dir = args.config.run_dir
    if run_dir is not None:
        if not args.save:
            raise ConfigError("run_dir", run_dir, "conflicts with --no-save (which writes nothing): drop one of them")
        _not_blank(
            "run_dir",
            run_dir,
            "a folder (leave --run-dir out to save in runs/ALGO-ENV-sSEED-TIME, or --no-save to save nothing)",
        )


def _with_eval_checkpoints(cfg: TrainConfig, every: int) -> TrainConfig:
    """``cfg`` with a checkpoint at every ``every``-th iteration (what --eval-every evaluates)."""
    if not cfg.run_dir:
        raise ConfigError("eval_every", every, "needs a saved run (it evaluates the run's checkpoints): drop --no-save")
    if cfg.num_seeds > 1:
        raise ConfigError("eval_every", every, "is for single-seed runs (num_seeds 1)")
    if not isinstance(every, int) or every < 0:
        raise ConfigError("eval_every", every, "must be an integer >= 0")
    ck = math.gcd(cfg.checkpoint_every, every) if cfg.checkpoint_every else every
    if ck != cfg.checkpoint_every:
        print(f"--eval-every {every}: checkpoint_every set to {ck} (was {cfg.checkpoint_every})")
    return dataclasses.replace(cfg, checkpoint_every=ck)


def _resume_point(run_dir: str, checkpoint: str | None = None) -> tuple[TrainConfig, int, int]:
    """The config of the run in ``run_dir`` and the (iteration, step) its resume starts from ((0, 0) for
    a run without any checkpoint: it starts over, :func:`proxrl.rundir.starts_over`)."""
    from proxrl.checkpoint import load_checkpoint
    from proxrl.rundir import resume_checkpoints, resume_config, seed_configs, starts_over

    if str(run_dir):
        _existing_folder("run_dir", str(run_dir), "the folder of a run written by proxrl train")
    cfg = resume_config(run_dir, checkpoint)
    if starts_over(seed_configs(cfg), checkpoint):
        return cfg, 0, 0
    meta = load_checkpoint(resume_checkpoints(seed_configs(cfg), checkpoint)[0])["meta"]
    return cfg, int(meta["iteration"]), int(meta["global_step"])


def kept_checkpoint(cfg: TrainConfig) -> str:
    """What a stopped run left to resume and how, read from disk (the newest intact checkpoint of every
    seed), in words: 'checkpoint written in RUN (iteration 4): proxrl resume RUN'."""
    from proxrl.checkpoint import scan_checkpoints
    from proxrl.rundir import seed_configs

    if not cfg.run_dir:
        return "nothing was saved (--no-save)"
    its = []
    for m in seed_configs(cfg):
        intact, _ = scan_checkpoints(Path(m.run_dir) / "checkpoints")
        its.append(int(intact[0][1]["meta"]["iteration"]) if intact else 0)
    if min(its) == 0:
        return f"no checkpoint was written before the stop: `proxrl resume {cfg.run_dir}` starts the run over"
    return f"checkpoint written in {cfg.run_dir} (iteration {min(its)}): proxrl resume {cfg.run_dir}"


def _train(args: TrainArgs | None, resume_args: ResumeArgs | None = None) -> int:
    callback = None
    if resume_args is not None:
        _jax_entry()
        from proxrl.train import train

        resume_dir = resume_args.run_dir
        cfg, iteration, step = _resume_point(resume_dir, resume_args.checkpoint)
        if resume_args.total_steps is not None:
            new = dataclasses.replace(cfg, total_steps=resume_args.total_steps)
            if resume_args.total_steps < cfg.batch_size or new.num_iterations < iteration:
                raise ConfigError(
                    "total_steps", resume_args.total_steps, f"must be at least the {step:,} steps the run has done"
                )
            cfg = new
        if iteration:
            print(f"{resume_dir}: resumed from checkpoint {iteration} at step {step:,} ({_describe_steps(cfg)})")
        else:
            print(f"{resume_dir}: no checkpoint, starting the run over from iteration 0 ({_describe_steps(cfg)})")
        try:
            result = train(cfg, resume=True, checkpoint=resume_args.checkpoint)
        except StopNow as e:
            return _stopped_now(cfg, e)
    else:
        assert args is not None
        check_train_args(args)
        cfg = args.config
        if args.save and cfg.run_dir is None:
            cfg = dataclasses.replace(cfg, run_dir=default_run_dir(cfg))
        elif not args.save:
            cfg = dataclasses.replace(cfg, run_dir=None)
        evaluator = None
        if args.eval_every:
            cfg = _with_eval_checkpoints(cfg, args.eval_every)
            from proxrl.periodic_eval import PeriodicEval

            evaluator = PeriodicEval(
                cfg.run_dir or "", args.eval_every, args.eval_episodes, tensorboard=cfg.tensorboard
            )
        if cfg.imports or ":" in cfg.env:  # user modules run while the config is checked: JAX's options first
            _jax_entry()
        plan = resolve(cfg)  # validated once (train takes the plan), before the description divides by the batch
        _jax_entry()
        from proxrl.train import train

        where = f"run dir {cfg.run_dir}" if cfg.run_dir else "not saved (--no-save)"
        print(f"proxrl train: {cfg.algo} on {cfg.env}, {_describe_steps(cfg)}; {where}", flush=True)
        tracker = None
        if args.track:
            from proxrl.tracking import WandbTracker

            tracker = WandbTracker(cfg, args.wandb_project, args.wandb_entity)
        if tracker is not None or evaluator is not None:

            def callback(iteration: int, metrics: dict[str, float]) -> None:
                row = evaluator(iteration, metrics) if evaluator is not None else None
                if tracker is not None:
                    tracker.log(iteration, metrics | {k: v for k, v in (row or {}).items() if k.startswith("eval/")})

        try:
            result = train(plan, callback)
        except StopNow as e:
            return _stopped_now(cfg, e)
        finally:
            if tracker is not None:
                tracker.finish()
            if evaluator is not None:
                evaluator.close()
    cfg = result.config
    if result.interrupted:
        step = _last(result).get("global_step", 0)
        line = f"interrupted at {step:,.0f} steps; {kept_checkpoint(cfg)}"
        _decided(130)
        print(line, flush=True)
        return 130
    _decided(0)
    for r in result.members or [result]:
        last = _last(r)
        rets = [m["charts/episodic_return"] for m in r.metrics[-10:] if not math.isnan(m["charts/episodic_return"])]
        mean_ret = sum(rets) / len(rets) if rets else float("nan")
        seed = f"seed {r.config.seed}: " if result.members else ""
        sps = last.get("charts/sps", 0) * max(1, len(result.members))
        print(
            f"{seed}done: {last.get('global_step', 0):.0f} steps, {sps:.0f} steps/s{' (all seeds)' if seed else ''}, "
            f"mean episodic return (last 10 iterations) {mean_ret:.1f}"
            + (f", run dir {r.config.run_dir}" if r.config.run_dir else "")
        )
    if cfg.run_dir:
        more = cfg.num_iterations * cfg.batch_size * 2
        print(f"run saved in {cfg.run_dir}")
        print(f"  evaluate: proxrl eval {cfg.run_dir}")
        print(f"  train longer: proxrl resume {cfg.run_dir} --total-steps {more}")
        print(f"  in Python: proxrl.load({cfg.run_dir!r}).predict(obs)")
    return 0


def _stopped_now(cfg: TrainConfig, e: StopNow) -> int:
    """A second SIGINT/SIGTERM stopped the run at once: say so and what was kept; exit status 130."""
    line = f"proxrl: {str(e).split(';')[0]}; {kept_checkpoint(cfg)}"
    _decided(130)
    print(line, file=sys.stderr, flush=True)
    return 130


def _last(result: Any) -> dict[str, float]:
    r = result.members[0] if result.members else result
    return r.metrics[-1] if r.metrics else {}


def _eval(args: EvalArgs) -> int:
    run = _existing_folder("run_dir", args.run_dir, "the folder of a run written by proxrl train")
    _int_in("episodes", args.episodes, 1, MAX_EVAL_EPISODES)
    _int_in("num_envs", args.num_envs, 1, MAX_EVAL_ENVS)
    _int_in("seed", args.seed, 0, INT32_MAX)  # Gymnasium's seeds are >= 0
    _int_in("video_episodes", args.video_episodes, 1, args.episodes)
    if not (run / "checkpoints").is_dir():
        raise ConfigError("run_dir", args.run_dir, "must be a run directory written by proxrl train (no checkpoints/)")
    _jax_entry()
    import_modules(args.imports, "import")
    from proxrl.evaluate import evaluate

    returns, video = evaluate(
        Path(args.run_dir),
        args.episodes,
        args.seed,
        args.video,
        num_envs=args.num_envs,
        deterministic=args.deterministic,
        video_episodes=args.video_episodes,
    )
    import numpy as np

    how = "deterministic" if args.deterministic else "stochastic"
    where = f", {args.num_envs} envs" if args.num_envs > 1 else ""
    print(f"{args.episodes} episodes: return {np.mean(returns):.1f} +- {np.std(returns):.1f} ({how}{where})")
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


DEBUG_FLAG = "--debug"
"""Anywhere on the command line (or ``PROXRL_DEBUG=1`` in the environment): an error of proxrl's is raised
with its traceback instead of printed as one line."""


def debug_requested(argv: list[str]) -> tuple[bool, list[str]]:
    """(whether ``--debug`` is in ``argv`` or ``PROXRL_DEBUG`` is set to 1, ``argv`` without ``--debug``)."""
    rest = [a for a in argv if a != DEBUG_FLAG]
    return len(rest) < len(argv) or os.environ.get("PROXRL_DEBUG", "") == "1", rest


def one_line(error: BaseException) -> str:
    """``proxrl: error: <message>``, the message's line breaks and runs of spaces made single spaces."""
    return "proxrl: error: " + " ".join(str(error).split())


OS_ERROR_HINTS = {
    errno.EACCES: "this user may not read or write it: check its permissions (ls -l) or use a folder you own",
    errno.EPERM: "this user may not change it: check its permissions (ls -l) or use a folder you own",
    errno.ENOSPC: "the disk is full: free space on it, or use a folder on another disk",
    errno.EDQUOT: "your disk quota is used up: free space in it, or use a folder elsewhere",
    errno.EROFS: "the file system is read-only: use a folder on a writable one",
    errno.ENOENT: "it does not exist",
    errno.ENOTDIR: "a folder above it is a file",
    errno.EISDIR: "it is a folder",
}
"""What to do about an OSError of the command's files (the one-line error of :func:`os_error_message`)."""


def os_error_message(e: OSError) -> str:
    """One line for an OSError the command met on a file of the user's: the file, the system's reason (with
    its errno name) and what to do. An OSError raised with a message of proxrl's own keeps it."""
    if e.errno is None or e.strerror is None:
        return str(e)
    name = errno.errorcode.get(e.errno, str(e.errno))
    where = f"{os.fsdecode(e.filename)}: " if e.filename is not None else ""
    if e.filename2 is not None:
        where = f"{os.fsdecode(e.filename)} -> {os.fsdecode(e.filename2)}: "
    hint = OS_ERROR_HINTS.get(e.errno)
    return f"{where}{e.strerror} ({name})" + (f"; {hint}" if hint else "")


_OUTCOME: dict[str, Any] = {}
"""The status the command has decided on (``status``), set just before it prints its last line: a signal
after it (Ctrl-C again while the command is finishing) keeps that status and prints nothing more."""


def _decided(status: int) -> None:
    _OUTCOME["status"] = status


class _Terminated(KeyboardInterrupt):
    """SIGTERM outside the handling of train and of the run sets (which install their own): treated as Ctrl-C."""


def _raise_terminated(signum: int, frame: Any) -> None:
    raise _Terminated("SIGTERM")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the proxrl command; returns the exit status (2 for an error of proxrl's or of the
    operating system about the user's files, printed as one line on stderr; with ``--debug`` or
    ``PROXRL_DEBUG=1`` it is raised with its traceback instead). A SIGINT or SIGTERM that the command does
    not handle itself (before training starts, or late, after a stop was said) ends it with status 130, or
    the status it had already decided, without a traceback; on the command line (``argv`` None) both are
    ignored once the status is known, while the process exits."""
    status: int | None = None
    while True:  # a signal that lands while the command ends, even here, keeps the status it had decided
        try:
            if status is None:
                status = _main(argv)
            if argv is None:
                _ignore_late_signals()
            return status
        except KeyboardInterrupt:
            if status is None:
                status = _OUTCOME.get("status", 130)


def _ignore_late_signals() -> None:
    """Hold SIGINT and SIGTERM from now on, then ignore them (a pending one is then dropped)."""
    with contextlib.suppress(AttributeError, OSError, ValueError):  # no pthread_sigmask on Windows
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _main(argv: list[str] | None) -> int:
    debug, args = debug_requested(sys.argv[1:] if argv is None else list(argv))
    _OUTCOME.clear()
    term = None
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        term = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        return _command(args)
    except (ProxrlError, OSError) as e:
        if debug:
            raise
        _decided(2)
        print(one_line(os_error_message(e) if isinstance(e, OSError) else e), file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        from proxrl.runsets.runset import RunSetInterrupted

        if isinstance(e, RunSetInterrupted) and "status" not in _OUTCOME:  # a run set said what is on disk
            _decided(130)
            print(e.line, flush=True)
        if "status" not in _OUTCOME:
            _decided(130)
            what = "SIGTERM" if isinstance(e, _Terminated) else "SIGINT"
            line = f"proxrl: {what}: stopped (nothing was training yet); rerun the same command to start again"
            print(line, file=sys.stderr)
        return _OUTCOME["status"]
    finally:
        if argv is not None and term is not None:  # in a Python process (tests, notebooks): as it was
            signal.signal(signal.SIGTERM, term)


SUBCOMMANDS: dict[str, type] = {
    "train": TrainArgs,
    "resume": ResumeArgs,
    "eval": EvalArgs,
    "reproduce": ReproduceArgs,
    "plot": PlotArgs,
    "sweep": SweepArgs,
    "summarize": SummarizeArgs,
}
DESCRIPTION = (
    "proxrl: proximity-constrained reinforcement learning (--debug anywhere, or PROXRL_DEBUG=1: an error shows "
    "its traceback instead of one line)"
)

FOREIGN_FLAGS = {
    "--env-id": ("CleanRL's", "--env", "e.g. --env Hopper-v5"),
    "--total-timesteps": ("CleanRL's and Stable-Baselines3's", "--total-steps", "e.g. --total-steps 1e6"),
    "--n-envs": ("Stable-Baselines3's", "--num-envs", "e.g. --num-envs 8"),
    "--n-steps": ("Stable-Baselines3's", "--ppo.num-steps", "steps per env per rollout"),
    "--learning-rate": ("CleanRL's", "--ppo.learning-rate", "or --a2c.learning-rate"),
    "--ent-coef": ("CleanRL's", "--ppo.ent-coef", "or --a2c.ent-coef"),
}
"""Flags of other libraries' scripts and the flag of proxrl's that does the same (only where the subcommand
has no flag of that name itself)."""


def foreign_flag(name: str, argv: list[str]) -> str | None:
    """A one-line error for the first flag of another library in ``argv`` (:data:`FOREIGN_FLAGS`) that
    subcommand ``name`` takes under another name, else None."""
    if name not in ("train", "reproduce"):
        return None
    for arg in argv:
        if arg == "--":
            return None
        flag = arg.split("=", 1)[0]
        if flag in FOREIGN_FLAGS:
            whose, ours, example = FOREIGN_FLAGS[flag]
            if name == "reproduce" and ours != "--env":
                continue
            return f"{flag} is {whose} flag; proxrl {name}'s is {ours} ({example}; proxrl {name} --help lists them all)"
    return None


def _int_flags(cls: type, prefix: str = "") -> set[str]:
    """The command-line flags of the integer settings of dataclass ``cls`` (int, int | None, int | "auto")."""
    import typing

    out = set()
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if f.name == "config" and hint is TrainConfig:  # tyro.conf.arg(name=""): its fields are top-level flags
            out |= _int_flags(TrainConfig, "")
        elif dataclasses.is_dataclass(hint):
            out |= _int_flags(hint, f"{prefix}{f.name}.")
        elif hint is int or int in typing.get_args(hint):
            out.add("--" + (prefix + f.name).replace("_", "-"))
    return out


_FLOAT_SYNTAX = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def integer_valued_floats(cls: type, argv: list[str]) -> list[str]:
    """``argv`` with the value of each integer flag of ``cls`` written as an integer-valued float (``1e6``,
    ``2.5e5``, ``1000.0``: SB3's ``learn(1e6)``) replaced by the integer itself (exactly: decimal, not
    float); other values are left to tyro, which refuses them (``1.5``)."""
    from decimal import Decimal, InvalidOperation

    flags = _int_flags(cls)

    def as_int(value: str) -> str:
        if not _FLOAT_SYNTAX.match(value) or value.lstrip("+-").isdigit():
            return value
        try:
            d = Decimal(value)
        except InvalidOperation:
            return value
        return str(int(d)) if d == d.to_integral_value() and abs(d) < Decimal(2) ** 64 else value

    out = list(argv)
    for i, arg in enumerate(out):
        if arg == "--":
            break
        flag, eq, value = arg.partition("=")
        if flag in flags:
            if eq:
                out[i] = f"{flag}={as_int(value)}"
            elif i + 1 < len(out):
                out[i + 1] = as_int(out[i + 1])
    return out


def _command(argv: list[str]) -> int:
    """Parse ``argv`` (tyro: a usage error exits with status 2) and run the command.

    Nothing here imports JAX, Flax, Optax, Gymnasium or MuJoCo before the arguments are parsed: ``--help``
    and a usage error answer without them (tests/test_startup.py); the commands import what they use."""
    moved = moved_flag(argv)
    if moved is not None:
        print(f"proxrl: error: {moved}", file=sys.stderr)
        return 2
    name, rest = (argv[0], argv[1:]) if argv and argv[0] in SUBCOMMANDS else (None, argv)
    if name is None:  # proxrl --help, no subcommand or a mistyped one: tyro's list of subcommands
        cmd = tyro.extras.subcommand_cli_from_dict(SUBCOMMANDS, args=argv, prog="proxrl", description=DESCRIPTION)
    else:  # one subcommand's parser: a mistyped flag gets suggestions from this subcommand only
        foreign = foreign_flag(name, rest)
        if foreign is not None:
            print(f"proxrl: error: {foreign}", file=sys.stderr)
            return 2
        rest = integer_valued_floats(SUBCOMMANDS[name], rest)
        cmd = tyro.cli(SUBCOMMANDS[name], args=rest, prog=f"proxrl {name}")
    shown, warnings.showwarning = warnings.showwarning, _one_line_warning
    try:
        if isinstance(cmd, TrainArgs):
            return _train(cmd)
        if isinstance(cmd, ResumeArgs):
            if str(cmd.run_dir):  # as _resume_point checks it (a blank one gets resume_config's own error)
                _existing_folder("run_dir", cmd.run_dir, "the folder of a run written by proxrl train")
            _jax_entry()
            import_modules(cmd.imports, "import")
            return _train(None, cmd)
        if isinstance(cmd, ReproduceArgs):
            return _reproduce(cmd, argv)
        if isinstance(cmd, PlotArgs):
            return _plot(cmd)
        if isinstance(cmd, SweepArgs):
            return _sweep(cmd)
        if isinstance(cmd, SummarizeArgs):
            return _summarize(cmd)
        return _eval(cmd)
    finally:
        warnings.showwarning = shown


if __name__ == "__main__":
    sys.exit(main())
