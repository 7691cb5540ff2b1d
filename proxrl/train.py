"""``train(config) -> Result``: training on the host's Gymnasium envs, for every algorithm.

:class:`HostRollouts` is the host rollout source of the one training loop, :func:`proxrl.loop.run_loop`:
one jitted policy call per vector step, NumPy buffers and running normalisation
(:class:`proxrl.rollout.Collector`), then one jitted update per iteration
(:func:`proxrl.onpolicy.make_update`). :mod:`proxrl.ondevice` is the other source.
"""

from __future__ import annotations

import math
import sys
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from proxrl._jax_setup import configure_jax
from proxrl.checkpoint import restore_learner
from proxrl.config import TrainConfig, from_dict, likely_causes
from proxrl.env_backends import env_backend
from proxrl.envs import Normalizer, build_vec_env, normalizer_settings
from proxrl.learner import build_learner
from proxrl.loop import Iteration, StopOnSignal, run_loop
from proxrl.nets import ActorCritic, make_model
from proxrl.onpolicy import Learner, act_seeds, make_update
from proxrl.plan import Plan, resolve
from proxrl.policy import newest_checkpoint
from proxrl.result import Result
from proxrl.rollout import Collector
from proxrl.rows import ModelError
from proxrl.rundir import check_run_dir, check_spaces_match, resume_config, seed_configs

__all__ = [
    "train",
    "resume",
    "Result",
    "ModelError",
    "build_learner",
    "configure_jax",
    "load_run",
    "seed_configs",
]


def train(
    cfg: TrainConfig | Plan,
    callback: Callable[[int, dict[str, float]], None] | None = None,
    resume: bool = False,
    checkpoint: Path | str | None = None,
) -> Result:
    """Train ``cfg.algo`` on ``cfg.env``; returns the final learner state and per-iteration metrics.

    With ``cfg.run_dir`` set, writes ``config.json``, ``metrics.csv``, TensorBoard events under
    ``tb/`` and checkpoints under ``checkpoints/``; ``resume=True`` continues the run in
    ``cfg.run_dir`` exactly from its newest intact checkpoint (or ``checkpoint``, see
    :func:`proxrl.rundir.choose_checkpoints`). ``callback(iteration, metrics)`` runs after
    every iteration (once per seed, with ``metrics["seed"]``, when ``cfg.num_seeds > 1``).
    SIGINT/SIGTERM, at any moment, stop the run after the current iteration with a checkpoint of it
    (``Result.interrupted``); a second one stops it at once, keeping the last checkpoint
    (:class:`proxrl.loop.StopNow` is raised, or the process exits 130 from inside a long compiled
    call: :class:`proxrl.loop.StopOnSignal`). A run directory that cannot be written raises
    :class:`proxrl.checkpoint.StorageError`; ``resume=True`` on a run without any checkpoint starts it
    over from iteration 0 (:func:`proxrl.rundir.starts_over`).

    ``cfg.env_backend == "jax"`` trains fully on the device (:func:`proxrl.ondevice.train_on_device`).
    ``cfg.num_seeds > 1`` trains that many seeds in this process; each seed is a run of its own in
    ``run_dir/seed<s>`` (resumable together with ``proxrl resume run_dir``); ``Result.members``
    holds one :class:`Result` per seed and ``Result.learner`` the stacked learner states.

    A :class:`ModelError` names the settings that are its likely cause (:func:`proxrl.config.likely_causes`).

    ``cfg`` is resolved once into a :class:`proxrl.plan.Plan` (validated, the env backend and the env
    processes chosen); a plan (:func:`proxrl.plan.resolve`, as the command line makes) is taken as it is.
    """
    plan = resolve(cfg)
    try:
        return _train_planned(plan, callback, resume, checkpoint)
    except ModelError as e:
        causes = likely_causes(plan.config)
        if not causes:
            raise
        raise ModelError(f"{e}{causes}") from e


def _train_planned(
    plan: Plan,
    callback: Callable[[int, dict[str, float]], None] | None,
    resume: bool,
    checkpoint: Path | str | None,
) -> Result:
    """:func:`train` of a resolved plan."""
    if plan.on_device:  # the on-device rollout source, in the same loop
        from proxrl.ondevice import train_on_device

        return train_on_device(plan, callback=callback, resume=resume, checkpoint=checkpoint)
    cfg = plan.config
    check_run_dir(cfg, resume)
    configure_jax()
    with StopOnSignal() as stop:  # from before the envs start, so that no signal goes unanswered
        envs = build_vec_env(
            plan.backend, cfg.env, cfg.num_envs * cfg.num_seeds, plan.processes, env_kwargs=cfg.env_kwargs
        )
        try:
            return _train(cfg, envs, callback, resume, stop, checkpoint)
        finally:
            envs.close()


def resume(
    run_dir: Path | str,
    callback: Callable[[int, dict[str, float]], None] | None = None,
    checkpoint: Path | str | None = None,
) -> Result:
    """Continue the run (or group of seeds) in ``run_dir`` from its newest intact checkpoint (or from
    ``checkpoint``), bit-identically where envs allow. Damaged newer files are renamed aside and named
    in a :class:`proxrl.rundir.CheckpointFallback` warning; another run's checkpoint is refused."""
    cfg = resume_config(run_dir, checkpoint)
    return train(cfg, callback, resume=True, checkpoint=checkpoint)


class HostRollouts:
    """The host rollout source of :func:`proxrl.loop.run_loop`: a Gymnasium vector env (all seeds' envs in
    one, block by block), :class:`proxrl.rollout.Collector` with its running normalisers, and the jitted
    update; one iteration per call."""

    name = "host"
    iterations_per_call = 1

    def __init__(self, cfg: TrainConfig, members: list[TrainConfig], envs: Any, model: ActorCritic, update: Any):
        S = len(members)
        self.model, self.update, self.envs = model, update, envs
        self.normalizers = [_normalizer(m, model.obs_dim) for m in members]
        policy = None if S == 1 else (lambda params, obs, noise: act_seeds(model, S, params, obs, noise))
        self.collector = Collector(envs, model, self.normalizers, cfg.onpolicy.num_steps, policy, env_id=cfg.env)
        self.rollout_keys = [jax.random.fold_in(jax.random.PRNGKey(m.seed), 1) for m in members]
        self.shape = (cfg.onpolicy.num_steps, cfg.num_envs)
        self.raw = self.collector.reset([m.seed for m in members])

    @property
    def global_step(self) -> int:
        return self.collector.global_step

    def run(self, learner: Learner, first: int, count: int) -> tuple[Learner, list[Iteration]]:
        it = first
        noise = np.concatenate(
            [np.asarray(self.model.noise(jax.random.fold_in(k, it), self.shape)) for k in self.rollout_keys], axis=1
        )
        rollout, ep_returns, ep_lengths = self.collector.collect(learner.params, noise, it)
        learner, metrics = self.update(learner, rollout)
        metrics = jax.device_get(metrics)
        episodes = [
            (float(np.mean(r)) if r else math.nan, float(np.mean(n)) if n else math.nan, len(r))
            for r, n in zip(ep_returns, ep_lengths, strict=True)
        ]
        returns = [r for rets in ep_returns for r in rets]
        return learner, [Iteration(metrics, episodes, returns, self.collector.global_step)]

    def checkpoint_state(self, s: int) -> dict[str, Any]:
        state = self.collector.state_dict(s)
        loop = state.pop("loop")
        return {"normalizer": self.normalizers[s].state_dict(), "loop": loop, "meta": state}

    def load_checkpoints(self, checkpoints: list[dict[str, Any]]) -> bool:
        for n, ck in zip(self.normalizers, checkpoints, strict=True):
            n.load_state_dict(ck["normalizer"])
        loops = [ck["loop"] for ck in checkpoints]
        env_states = [ck["meta"].get("env_states") for ck in checkpoints]
        return self.collector.load_state_dict(loops, env_states, self.raw)

    def normalizer(self, s: int) -> Normalizer:
        return self.normalizers[s]

    def timing(self) -> None:
        return None


def _train(
    cfg: TrainConfig,
    envs: Any,
    callback: Callable | None,
    resume: bool,
    stop: StopOnSignal,
    explicit: Path | str | None = None,
) -> Result:
    members = seed_configs(cfg)
    obs_space, act_space = envs.single_observation_space, envs.single_action_space
    model = make_model(cfg.policy, obs_space, act_space)
    built = [build_learner(m, model.obs_dim, model.act_dim, model) for m in members]
    update = make_update(built[0][1], cfg.onpolicy.gamma, cfg.onpolicy.gae_lambda, cfg.num_seeds)
    source = HostRollouts(cfg, members, envs, model, update)
    spaces = {"obs_space": str(obs_space), "act_space": str(act_space)}
    templates = [b[2] for b in built]
    return run_loop(cfg, members, model, templates, source, spaces, callback, resume, stop, explicit)


def load_run(run_dir: Path | str) -> tuple[TrainConfig, ActorCritic, Learner, Normalizer, dict[str, Any]]:
    """Load the newest intact checkpoint of a run, its whole learner state included: (config, model,
    learner, normalizer, meta). The config is resolved (:func:`proxrl.plan.resolve`) and the env made
    once to check its spaces; to predict, :func:`proxrl.load` builds only the policy."""
    path, ck = newest_checkpoint(run_dir)
    plan = resolve(from_dict(ck["meta"]["config"]))
    cfg = plan.config
    envs = build_vec_env(env_backend(plan.backend.host), cfg.env, 1, env_kwargs=cfg.env_kwargs)
    model = make_model(cfg.policy, envs.single_observation_space, envs.single_action_space)
    obs_dim, act_dim = model.obs_dim, model.act_dim
    now = {"obs_space": str(envs.single_observation_space), "act_space": str(envs.single_action_space)}
    envs.close()
    check_spaces_match(path, ck["meta"], now)
    model, _, template = build_learner(cfg, obs_dim, act_dim, model)
    learner = restore_learner(template, ck["learner"], path)
    normalizer = _normalizer(cfg, obs_dim)
    normalizer.load_state_dict(ck["normalizer"])
    return cfg, model, learner, normalizer, ck["meta"]


def _normalizer(cfg: TrainConfig, obs_dim: int) -> Normalizer:
    return Normalizer(obs_dim, **normalizer_settings(cfg))


class _CallableModule(types.ModuleType):
    """``proxrl.train`` is this module, and calling it is :func:`train`: ``proxrl.train(cfg)``."""

    def __call__(self, cfg: TrainConfig, *args: Any, **kwargs: Any) -> Result:
        return train(cfg, *args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
