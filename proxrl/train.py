"""``train(config) -> Result``: the one training loop, for PPO and PC-PPO alike.

The loop alternates a host-side rollout (one jitted policy call per vector step, NumPy buffers,
running normalisation) with one jitted update per iteration (:func:`proxrl.onpolicy.make_update`).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import signal
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from proxrl import __version__
from proxrl._jax_setup import configure_jax
from proxrl.algos import algorithm
from proxrl.checkpoint import (
    CheckpointError,
    atomic_write_bytes,
    latest_checkpoint,
    load_checkpoint,
    restore_learner,
    save_checkpoint,
)
from proxrl.config import ConfigError, TrainConfig, from_dict, to_dict, validate
from proxrl.envs import Normalizer, make_vec_env
from proxrl.logger import RunLogger, metric_key
from proxrl.nets import ActorCritic, make_model
from proxrl.onpolicy import Learner, make_update
from proxrl.proximity import build_constraints, init_constraint_states
from proxrl.rollout import Collector, ModelError
from proxrl.updates import StepContext, make_optimizer
from proxrl.updates.common import learning_rate_schedule

__all__ = ["train", "resume", "Result", "ModelError", "build_learner", "configure_jax", "load_run"]


@dataclass
class Result:
    """What :func:`train` returns."""

    config: TrainConfig
    model: ActorCritic
    learner: Learner
    normalizer: Normalizer
    metrics: list[dict[str, float]] = field(default_factory=list)
    run_dir: Path | None = None
    interrupted: bool = False

    @property
    def params(self) -> Any:
        return self.learner.params


def build_learner(
    cfg: TrainConfig, obs_dim: int, act_dim: int, model: ActorCritic | None = None
) -> tuple[ActorCritic, StepContext, Learner]:
    """Model, step context (loss, optimizer, constraints) and the initial learner state for ``cfg``.

    ``model`` defaults to a Gaussian actor-critic of ``obs_dim`` -> ``act_dim``."""
    model = model or ActorCritic.from_config(cfg.policy, obs_dim, act_dim)
    constraints = build_constraints(cfg.constraints(), model)
    epochs, minibatches = cfg.schedule
    schedule = learning_rate_schedule(cfg.ppo, epochs * minibatches, cfg.num_iterations)
    tx = make_optimizer(cfg.ppo, schedule)
    ppo_cfg, loss = cfg.ppo, algorithm(cfg.algo).loss

    def loss_fn(params: Any, batch: Any) -> Any:
        return loss(model, params, batch, ppo_cfg)

    ctx = StepContext(model, loss_fn, tx, cfg.ppo, schedule, constraints, cfg.nonfinite, epochs, minibatches)
    key = jax.random.PRNGKey(cfg.seed)
    k_init, k_learner = jax.random.split(key)
    params = model.init(k_init)
    dummy_obs = jnp.zeros((cfg.minibatch_size, obs_dim), jnp.float32)
    cstates = init_constraint_states(constraints, model, params, dummy_obs)
    learner = Learner(params, tx.init(params), cstates, k_learner, jnp.zeros((), jnp.int32))
    return model, ctx, learner


def _versions() -> dict[str, str]:
    import gymnasium

    return {"proxrl": __version__, "jax": jax.__version__, "gymnasium": gymnasium.__version__}


def train(
    cfg: TrainConfig,
    callback: Callable[[int, dict[str, float]], None] | None = None,
    resume: bool = False,
) -> Result:
    """Train ``cfg.algo`` on ``cfg.env``; returns the final learner state and per-iteration metrics.

    With ``cfg.run_dir`` set, writes ``config.json``, ``metrics.csv``, TensorBoard events under
    ``tb/`` and checkpoints under ``checkpoints/``; ``resume=True`` continues the run in
    ``cfg.run_dir`` exactly from its latest checkpoint. ``callback(iteration, metrics)`` runs after
    every iteration. SIGINT/SIGTERM stop the run after the current iteration with a final
    checkpoint (``Result.interrupted``).
    """
    validate(cfg)
    run_dir = Path(cfg.run_dir) if cfg.run_dir else None
    if resume and run_dir is None:
        raise ConfigError("run_dir", None, "resume needs the run directory of the run to continue")
    if not resume and run_dir is not None and _holds_run(run_dir):
        raise ConfigError(
            "run_dir",
            str(run_dir),
            "already holds a run; continue it with `proxrl resume DIR` or choose a new directory",
        )
    configure_jax()
    envs = make_vec_env(cfg.env, cfg.num_envs, cfg.env_backend)
    try:
        with _StopOnSignal() as stop:
            return _train(cfg, envs, callback, resume, stop)
    finally:
        envs.close()


def resume(run_dir: Path | str, callback: Callable[[int, dict[str, float]], None] | None = None) -> Result:
    """Continue the run in ``run_dir`` from its latest checkpoint, bit-identically where envs allow."""
    path = latest_checkpoint(Path(run_dir) / "checkpoints")
    if path is None:
        raise CheckpointError(f"no checkpoint found in {Path(run_dir) / 'checkpoints'}")
    cfg = from_dict(load_checkpoint(path)["meta"]["config"])
    cfg = dataclasses.replace(cfg, run_dir=str(run_dir))
    return train(cfg, callback, resume=True)


def _holds_run(run_dir: Path) -> bool:
    metrics = run_dir / "metrics.csv"
    return latest_checkpoint(run_dir / "checkpoints") is not None or (metrics.exists() and metrics.stat().st_size > 0)


class _StopOnSignal:
    """SIGINT/SIGTERM set a flag the loop checks after each iteration (a second SIGINT aborts)."""

    def __init__(self) -> None:
        self.requested = False
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> _StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _train(cfg: TrainConfig, envs: Any, callback: Callable | None, resume: bool, stop: _StopOnSignal) -> Result:
    obs_space, act_space = envs.single_observation_space, envs.single_action_space
    model = make_model(cfg.policy, obs_space, act_space)
    model, ctx, learner = build_learner(cfg, model.obs_dim, model.act_dim, model)
    update = make_update(ctx, cfg.num_iterations, cfg.ppo.gamma, cfg.ppo.gae_lambda)
    normalizer = _normalizer(cfg, model.obs_dim)
    collector = Collector(envs, model, normalizer, cfg.ppo.num_steps)
    run_dir = Path(cfg.run_dir) if cfg.run_dir else None
    meta = {"config": to_dict(cfg), "versions": _versions(), "obs_space": str(obs_space), "act_space": str(act_space)}
    rollout_key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 1)
    recent: deque[float] = deque(maxlen=20)
    history: list[dict[str, float]] = []
    start_iteration, elapsed_before = 0, 0.0

    raw = collector.reset(cfg.seed)
    if resume:
        path = latest_checkpoint(run_dir / "checkpoints")
        if path is None:
            raise CheckpointError(f"no checkpoint found in {run_dir / 'checkpoints'}")
        ck = load_checkpoint(path)
        _check_spaces_match(path, ck["meta"], meta)
        if ck["loop"] is None:
            raise CheckpointError(f"{path} holds no rollout state (written by an older proxrl); it cannot be resumed")
        learner = restore_learner(learner, ck["learner"], path)
        normalizer.load_state_dict(ck["normalizer"])
        start_iteration, elapsed_before = int(ck["loop"]["iteration"]), float(ck["loop"]["elapsed"])
        if not collector.load_state_dict(ck["loop"], ck["meta"].get("env_states"), raw):
            warnings.warn(
                f"the state of {cfg.env} could not be captured: resumed training starts from reset environments "
                "and will not be bit-identical to an uninterrupted run",
                stacklevel=3,
            )
        history = truncate_metrics(run_dir / "metrics.csv", start_iteration)
    logger = None
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        if not resume:
            atomic_write_bytes(run_dir / "config.json", (json.dumps(meta, indent=2) + "\n").encode())
        logger = RunLogger(run_dir, cfg.tensorboard, purge_step=collector.global_step + 1 if resume else None)

    def checkpoint(iteration: int) -> None:
        state = collector.state_dict()
        loop = state["loop"] | {"iteration": iteration, "elapsed": time.perf_counter() - start}
        save_checkpoint(
            run_dir / "checkpoints",
            iteration,
            learner,
            normalizer.state_dict(),
            meta | {"global_step": collector.global_step, "iteration": iteration, "env_states": state["env_states"]},
            cfg.keep_checkpoints,
            loop,
        )

    start = time.perf_counter() - elapsed_before
    progress = _Progress(cfg.total_steps, cfg.progress, collector.global_step)
    interrupted = False
    try:
        for it in range(start_iteration, cfg.num_iterations):
            noise = np.asarray(model.noise(jax.random.fold_in(rollout_key, it), (cfg.ppo.num_steps, cfg.num_envs)))
            rollout, ep_returns, ep_lengths = collector.collect(learner.params, noise, it)
            learner, metrics = update(learner, rollout)
            metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
            if cfg.nonfinite == "stop" and (
                metrics["losses/nonfinite"] > 0 or not math.isfinite(metrics["losses/total"])
            ):
                raise ModelError(
                    f"the model produced a non-finite loss or gradient at iteration {it + 1} "
                    f"(loss {metrics['losses/total']}); the last checkpoint on disk is the last good state"
                )
            recent.extend(ep_returns)
            elapsed = time.perf_counter() - start
            global_step = collector.global_step
            row = {
                "iteration": it + 1,
                "charts/episodic_return": float(np.mean(ep_returns)) if ep_returns else math.nan,
                "charts/episodic_length": float(np.mean(ep_lengths)) if ep_lengths else math.nan,
                "charts/episodes": len(ep_returns),
                **metrics,
                "charts/sps": global_step / elapsed,
                "charts/time": elapsed,
            }
            history.append({"global_step": global_step} | row)
            last = it + 1 == cfg.num_iterations
            if logger is not None:
                logger.log(global_step, row)
                if last or stop.requested or (cfg.checkpoint_every and (it + 1) % cfg.checkpoint_every == 0):
                    checkpoint(it + 1)
            progress.update(global_step, row["charts/sps"], float(np.mean(recent)) if recent else math.nan)
            if callback is not None:
                callback(it, row)
            if stop.requested and not last:
                interrupted = True
                break
    finally:
        progress.close()
        if logger is not None:
            logger.close()
    return Result(cfg, model, learner, normalizer, history, run_dir, interrupted)


def _check_spaces_match(path: Path, saved: dict[str, Any], now: dict[str, Any]) -> None:
    if (saved["obs_space"], saved["act_space"]) != (now["obs_space"], now["act_space"]):
        raise CheckpointError(
            f"{path} was written for observation space {saved['obs_space']} and action space {saved['act_space']}, "
            f"but the environment has {now['obs_space']} and {now['act_space']}"
        )


def truncate_metrics(path: Path, iteration: int) -> list[dict[str, float]]:
    """Drop rows of ``metrics.csv`` after ``iteration`` (written after the last checkpoint); return the rest."""
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
        fh.seek(0)
        header = next(csv.reader(fh), None)
    # a row torn by a kill mid-write has missing fields (None): it is dropped with the rows after it
    complete = [r for r in rows if None not in r.values() and None not in r and r.get("iteration")]
    kept = [r for r in complete if int(r["iteration"]) <= iteration]
    if header is not None:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(header)
        for r in kept:
            w.writerow([r[c] for c in header])
        atomic_write_bytes(path, buf.getvalue().encode())
    return [{metric_key(k): float(v) for k, v in r.items() if v != ""} for r in kept]


class _Progress:
    """A rich progress bar: steps, SPS and the recent mean return (no-op when disabled)."""

    def __init__(self, total: int, enabled: bool, completed: int = 0) -> None:
        self._p = None
        if not enabled:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self._p = Progress(
            TextColumn("[bold]train"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[sps]:>6.0f} sps  return {task.fields[ret]:>8.1f}"),
            TimeRemainingColumn(),
        )
        self._task = self._p.add_task("train", total=total, completed=completed, sps=0.0, ret=math.nan)
        self._p.start()

    def update(self, step: int, sps: float, ret: float) -> None:
        if self._p is not None:
            self._p.update(self._task, completed=step, sps=sps, ret=ret)

    def close(self) -> None:
        if self._p is not None:
            self._p.stop()


def load_run(run_dir: Path | str) -> tuple[TrainConfig, ActorCritic, Learner, Normalizer, dict[str, Any]]:
    """Load the latest checkpoint of a run: (config, model, learner, normalizer, meta)."""
    run_dir = Path(run_dir)
    path = latest_checkpoint(run_dir / "checkpoints")
    if path is None:
        raise CheckpointError(f"no checkpoint found in {run_dir / 'checkpoints'}")
    ck = load_checkpoint(path)
    cfg = from_dict(ck["meta"]["config"])
    validate(cfg)
    envs = make_vec_env(cfg.env, 1, cfg.env_backend)
    model = make_model(cfg.policy, envs.single_observation_space, envs.single_action_space)
    obs_dim, act_dim = model.obs_dim, model.act_dim
    now = {"obs_space": str(envs.single_observation_space), "act_space": str(envs.single_action_space)}
    envs.close()
    _check_spaces_match(path, ck["meta"], now)
    model, _, template = build_learner(cfg, obs_dim, act_dim, model)
    learner = restore_learner(template, ck["learner"], path)
    normalizer = _normalizer(cfg, obs_dim)
    normalizer.load_state_dict(ck["normalizer"])
    return cfg, model, learner, normalizer, ck["meta"]


def _normalizer(cfg: TrainConfig, obs_dim: int) -> Normalizer:
    return Normalizer(
        obs_dim, cfg.num_envs, cfg.ppo.gamma, cfg.clip_obs, cfg.clip_reward, cfg.normalize_obs, cfg.normalize_reward
    )
