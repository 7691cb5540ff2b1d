"""``train(config) -> Result``: the one training loop, for PPO and PC-PPO alike.

The loop alternates a host-side rollout (one jitted policy call per vector step, NumPy buffers,
running normalisation) with one jitted update per iteration (:func:`proxrl.onpolicy.make_update`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from proxrl import __version__
from proxrl.algos.ppo import ppo_loss
from proxrl.checkpoint import latest_checkpoint, load_checkpoint, restore_learner, save_checkpoint
from proxrl.config import TrainConfig, to_dict, validate
from proxrl.envs import EnvError, Normalizer, make_vec_env
from proxrl.logger import RunLogger
from proxrl.nets import ActorCritic
from proxrl.onpolicy import Learner, Rollout, act, make_update
from proxrl.proximity import build_constraints, init_constraint_states
from proxrl.updates import StepContext, make_optimizer
from proxrl.updates.common import learning_rate_schedule

__all__ = ["train", "Result", "ModelError", "build_learner", "configure_jax"]


class ModelError(FloatingPointError):
    """The model produced a non-finite loss or gradient."""


def configure_jax() -> None:
    """Synchronous CPU dispatch: cuts each small jitted call (the rollout's policy) by ~30 us."""
    jax.config.update("jax_cpu_enable_async_dispatch", False)


@dataclass
class Result:
    """What :func:`train` returns."""

    config: TrainConfig
    model: ActorCritic
    learner: Learner
    normalizer: Normalizer
    metrics: list[dict[str, float]] = field(default_factory=list)
    run_dir: Path | None = None

    @property
    def params(self) -> Any:
        return self.learner.params


def build_learner(cfg: TrainConfig, obs_dim: int, act_dim: int) -> tuple[ActorCritic, StepContext, Learner]:
    """Model, step context (loss, optimizer, constraints) and the initial learner state for ``cfg``."""
    model = ActorCritic.from_config(cfg.policy, obs_dim, act_dim)
    constraints = build_constraints(cfg.constraints(), model)
    steps_per_iteration = cfg.ppo.num_epochs * cfg.ppo.num_minibatches
    schedule = learning_rate_schedule(cfg.ppo, steps_per_iteration, cfg.num_iterations)
    tx = make_optimizer(cfg.ppo, schedule)
    ppo_cfg = cfg.ppo

    def loss_fn(params: Any, batch: Any) -> Any:
        return ppo_loss(model, params, batch, ppo_cfg)

    ctx = StepContext(model, loss_fn, tx, cfg.ppo, schedule, constraints)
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


def train(cfg: TrainConfig, callback: Callable[[int, dict[str, float]], None] | None = None) -> Result:
    """Train ``cfg.algo`` on ``cfg.env``; returns the final learner state and per-iteration metrics.

    With ``cfg.run_dir`` set, writes ``config.json``, ``metrics.csv``, TensorBoard events under
    ``tb/`` and checkpoints under ``checkpoints/``. ``callback(iteration, metrics)`` runs after
    every iteration.
    """
    validate(cfg)
    configure_jax()
    envs = make_vec_env(cfg.env, cfg.num_envs)
    try:
        return _train(cfg, envs, callback)
    finally:
        envs.close()


def _train(cfg: TrainConfig, envs: Any, callback: Callable | None) -> Result:
    obs_space, act_space = envs.single_observation_space, envs.single_action_space
    obs_dim, act_dim = int(obs_space.shape[0]), int(act_space.shape[0])
    model, ctx, learner = build_learner(cfg, obs_dim, act_dim)
    update = make_update(ctx, cfg.num_iterations, cfg.ppo.gamma, cfg.ppo.gae_lambda)
    T, N = cfg.ppo.num_steps, cfg.num_envs
    normalizer = Normalizer(
        obs_dim, N, cfg.ppo.gamma, cfg.clip_obs, cfg.clip_reward, cfg.normalize_obs, cfg.normalize_reward
    )
    run_dir = Path(cfg.run_dir) if cfg.run_dir else None
    logger = None
    meta = {"config": to_dict(cfg), "versions": _versions(), "obs_space": str(obs_space), "act_space": str(act_space)}
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.json").write_text(json.dumps(meta, indent=2) + "\n")
        logger = RunLogger(run_dir, cfg.tensorboard)

    rollout_key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 1)
    low, high = act_space.low.astype(np.float32), act_space.high.astype(np.float32)
    obs_buf = np.zeros((T, N, obs_dim), np.float32)
    act_buf = np.zeros((T, N, act_dim), np.float32)
    rew_buf = np.zeros((T, N), np.float32)
    done_buf = np.zeros((T, N), np.float32)
    trunc_buf = np.zeros((T, N), np.float32)
    final_buf = np.zeros((T, N, obs_dim), np.float32)
    ep_ret, ep_len = np.zeros(N), np.zeros(N, np.int64)
    recent = deque(maxlen=20)

    raw, _ = envs.reset(seed=cfg.seed)
    _check_finite_obs(raw, 0)
    obs = normalizer.obs(raw)
    history: list[dict[str, float]] = []
    global_step = 0
    start = time.perf_counter()
    progress = _Progress(cfg.total_steps, cfg.progress)
    try:
        for it in range(cfg.num_iterations):
            noise = np.asarray(jax.random.normal(jax.random.fold_in(rollout_key, it), (T, N, act_dim)))
            params = learner.params
            final_buf.fill(0.0)
            ep_returns, ep_lengths = [], []
            for t in range(T):
                obs_buf[t] = obs
                a = np.asarray(act(model, params, obs, noise[t]))
                act_buf[t] = a
                raw, reward, term, trunc, info = envs.step(np.clip(a, low, high))
                global_step += N
                _check_finite_step(raw, reward, global_step)
                done = term | trunc
                ep_ret += reward
                ep_len += 1
                if done.any():
                    for i in np.flatnonzero(done):
                        ep_returns.append(float(ep_ret[i]))
                        ep_lengths.append(int(ep_len[i]))
                        if trunc[i] and not term[i]:
                            final_buf[t, i] = normalizer.apply_obs(info["final_obs"][i][None])[0]
                    ep_ret[done] = 0.0
                    ep_len[done] = 0
                rew_buf[t] = normalizer.reward(reward, done)
                done_buf[t] = done
                trunc_buf[t] = trunc & ~term
                obs = normalizer.obs(raw)
            rollout = Rollout(obs_buf, act_buf, rew_buf, done_buf, trunc_buf, final_buf, obs)
            learner, metrics = update(learner, rollout)
            metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
            if not math.isfinite(metrics["losses/total"]):
                raise ModelError(f"the model produced a non-finite loss at iteration {it}: {metrics['losses/total']}")
            recent.extend(ep_returns)
            elapsed = time.perf_counter() - start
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
            if logger is not None:
                logger.log(global_step, row)
                last = it + 1 == cfg.num_iterations
                if last or (cfg.checkpoint_every and (it + 1) % cfg.checkpoint_every == 0):
                    save_checkpoint(
                        run_dir / "checkpoints",
                        it + 1,
                        learner,
                        normalizer.state_dict(),
                        meta | {"global_step": global_step, "iteration": it + 1},
                        cfg.keep_checkpoints,
                    )
            progress.update(global_step, row["charts/sps"], float(np.mean(recent)) if recent else math.nan)
            if callback is not None:
                callback(it, row)
    finally:
        progress.close()
        if logger is not None:
            logger.close()
    return Result(cfg, model, learner, normalizer, history, run_dir)


def _check_finite_obs(obs: np.ndarray, step: int) -> None:
    if not np.isfinite(obs).all():
        env_idx = int(np.argwhere(~np.isfinite(obs))[0][0])
        raise EnvError(f"the environment returned a non-finite observation (env {env_idx}, step {step})")


def _check_finite_step(obs: np.ndarray, reward: np.ndarray, step: int) -> None:
    _check_finite_obs(obs, step)
    if not np.isfinite(reward).all():
        env_idx = int(np.flatnonzero(~np.isfinite(reward))[0])
        raise EnvError(f"the environment returned a non-finite reward {reward[env_idx]} (env {env_idx}, step {step})")


class _Progress:
    """A rich progress bar: steps, SPS and the recent mean return (no-op when disabled)."""

    def __init__(self, total: int, enabled: bool) -> None:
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
        self._task = self._p.add_task("train", total=total, sps=0.0, ret=math.nan)
        self._p.start()

    def update(self, step: int, sps: float, ret: float) -> None:
        if self._p is not None:
            self._p.update(self._task, completed=step, sps=sps, ret=ret)

    def close(self) -> None:
        if self._p is not None:
            self._p.stop()


def load_run(run_dir: Path | str) -> tuple[TrainConfig, ActorCritic, Learner, Normalizer, dict[str, Any]]:
    """Load the latest checkpoint of a run: (config, model, learner, normalizer, meta)."""
    from proxrl.checkpoint import CheckpointError
    from proxrl.config import from_dict

    run_dir = Path(run_dir)
    path = latest_checkpoint(run_dir / "checkpoints")
    if path is None:
        raise CheckpointError(f"no checkpoint found in {run_dir / 'checkpoints'}")
    ck = load_checkpoint(path)
    cfg = from_dict(ck["meta"]["config"])
    validate(cfg)
    envs = make_vec_env(cfg.env, 1)
    obs_dim = int(envs.single_observation_space.shape[0])
    act_dim = int(envs.single_action_space.shape[0])
    spaces = (str(envs.single_observation_space), str(envs.single_action_space))
    envs.close()
    if spaces != (ck["meta"]["obs_space"], ck["meta"]["act_space"]):
        raise CheckpointError(
            f"{path} was written for spaces {ck['meta']['obs_space']} / {ck['meta']['act_space']}, "
            f"but {cfg.env} now has {spaces[0]} / {spaces[1]}"
        )
    model, _, template = build_learner(cfg, obs_dim, act_dim)
    learner = restore_learner(template, ck["learner"], path)
    normalizer = Normalizer(obs_dim, cfg.num_envs, cfg.ppo.gamma, cfg.clip_obs, cfg.clip_reward)
    normalizer.normalize_obs, normalizer.normalize_reward = cfg.normalize_obs, cfg.normalize_reward
    normalizer.load_state_dict(ck["normalizer"])
    return cfg, model, learner, normalizer, ck["meta"]


def replace(cfg: TrainConfig, **changes: Any) -> TrainConfig:
    """dataclasses.replace, re-exported for notebooks."""
    return dataclasses.replace(cfg, **changes)
