"""Fully on-device training: a JAX environment, the rollout and proxrl's update inside one ``jax.jit``.

:func:`train_on_device` is :func:`proxrl.train.train` with the host loop taken out. The rollout is
a ``lax.scan`` over ``num_steps`` steps of the vmapped JAX environment (:mod:`proxrl.jax_envs`)
that reproduces what :class:`proxrl.rollout.Collector` computes on the host:

* running observation normalisation and reward scaling (:class:`JaxNormalizer`, the same update
  rules as :class:`proxrl.envs.Normalizer`, in float32), one set of statistics for all envs;
* SAME_STEP autoreset: an env whose episode ended is reset in the same step (a fresh random reset
  per episode), and the next observation is the new episode's first one;
* the truncation bootstrap: where an episode ended by the time limit alone, ``final_obs`` holds its
  true last observation, normalised with the statistics of that moment (no update), else 0;
* episode bookkeeping: the raw return and length of every episode that finished.

It builds the same time-major :class:`proxrl.onpolicy.Rollout` and hands it to the update that
:func:`proxrl.onpolicy.make_update` builds from :func:`proxrl.learner.build_learner`'s learner: the same
model, losses, proximity terms, optimizer and schedules as the host loop, not a copy of them.
``iterations_per_call`` iterations (rollout + update each) run as one ``lax.scan`` in one compiled
call; the host only times the calls and turns the stacked metrics into rows.

Not supported here (``ConfigError``): ``num_seeds > 1``, a ``run_dir`` (no checkpoints or logs are
written), Discrete actions. The environment's and policy's non-finite checks are counted on the
device and raised after the call that saw them (the host loop raises at the step).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from proxrl._jax_setup import configure_jax
from proxrl.checkpoint import CheckpointError
from proxrl.config import ConfigError, TrainConfig
from proxrl.envs import EnvError, Normalizer, merge_moments, normalizer_settings, scale_obs, scale_reward
from proxrl.learner import build_learner
from proxrl.loop import Iteration, StopOnSignal, run_loop
from proxrl.nets import ActorCritic
from proxrl.onpolicy import Learner, Rollout, make_update
from proxrl.plan import Plan, resolve
from proxrl.result import DeviceTiming, Result
from proxrl.rows import ModelError
from proxrl.rundir import check_run_dir, resume_config

__all__ = [
    "JaxNormalizer",
    "NormState",
    "RolloutState",
    "make_rollout",
    "make_trainer",
    "DeviceRollouts",
    "train_on_device",
    "resume_on_device",
]


class NormState(NamedTuple):
    """The running statistics of :class:`JaxNormalizer` (a pytree)."""

    obs_mean: jax.Array  # (obs_dim,)
    obs_var: jax.Array  # (obs_dim,)
    obs_count: jax.Array  # ()
    ret_mean: jax.Array  # ()
    ret_var: jax.Array  # ()
    ret_count: jax.Array  # ()
    returns: jax.Array  # (num_envs,) discounted return of each env's current episode


def _rms_update(mean: jax.Array, var: jax.Array, count: jax.Array, x: jax.Array) -> tuple[jax.Array, ...]:
    """Merge the batch ``x`` (first axis = samples) into (mean, var, count) with the host's rule
    (:func:`proxrl.envs.merge_moments`)."""
    return merge_moments(mean, var, count, x.mean(axis=0), x.var(axis=0), x.shape[0])


@dataclass(frozen=True)
class JaxNormalizer:
    """:class:`proxrl.envs.Normalizer` as pure JAX functions of a :class:`NormState`.

    Same rules, same order: ``obs`` updates the statistics with the batch and then normalises it,
    ``(obs - mean) / sqrt(var + eps)`` clipped to ``clip_obs``; ``reward`` accumulates
    ``R <- gamma R + r``, updates the return statistics with R, scales ``r / sqrt(Var[R] + eps)``
    clipped to ``clip_reward`` and zeroes R where the episode ended. The difference is precision:
    float32 on the device (JAX's default) where the host uses float64.
    """

    obs_dim: int
    num_envs: int
    gamma: float
    clip_obs: float = 10.0
    clip_reward: float = 10.0
    normalize_obs: bool = True
    normalize_reward: bool = True
    epsilon: float = 1e-8

    @classmethod
    def from_config(cls, cfg: TrainConfig, obs_dim: int) -> JaxNormalizer:
        return cls(obs_dim, **normalizer_settings(cfg))

    def init(self) -> NormState:
        """The statistics of a fresh :class:`proxrl.envs.Normalizer` (count 1e-4, mean 0, var 1)."""
        f = jnp.float32
        return NormState(
            jnp.zeros(self.obs_dim, f),
            jnp.ones(self.obs_dim, f),
            jnp.asarray(1e-4, f),
            jnp.zeros((), f),
            jnp.ones((), f),
            jnp.asarray(1e-4, f),
            jnp.zeros(self.num_envs, f),
        )

    def apply_obs(self, s: NormState, obs: jax.Array) -> jax.Array:
        """Normalise with the current statistics, no update."""
        obs = jnp.asarray(obs, jnp.float32)
        if not self.normalize_obs:
            return obs
        return scale_obs(jnp, obs, s.obs_mean, s.obs_var, self.epsilon, self.clip_obs)

    def obs(self, s: NormState, obs: jax.Array) -> tuple[NormState, jax.Array]:
        """Update the statistics with the batch ``obs`` (N, obs_dim), then normalise it."""
        obs = jnp.asarray(obs, jnp.float32)
        if not self.normalize_obs:
            return s, obs
        mean, var, count = _rms_update(s.obs_mean, s.obs_var, s.obs_count, obs)
        s = s._replace(obs_mean=mean, obs_var=var, obs_count=count)
        return s, self.apply_obs(s, obs)

    def reward(self, s: NormState, reward: jax.Array, done: jax.Array) -> tuple[NormState, jax.Array]:
        """Scale the rewards (N,) by the running std of the discounted return; ``done`` (N,) bool."""
        reward = jnp.asarray(reward, jnp.float32)
        if not self.normalize_reward:
            return s, reward
        returns = s.returns * self.gamma + reward
        mean, var, count = _rms_update(s.ret_mean, s.ret_var, s.ret_count, returns)
        scaled = scale_reward(jnp, reward, var, self.epsilon, self.clip_reward)
        s = s._replace(ret_mean=mean, ret_var=var, ret_count=count, returns=jnp.where(done, 0.0, returns))
        return s, scaled

    def to_host(self, s: NormState) -> Normalizer:
        """The equivalent :class:`proxrl.envs.Normalizer` (float64), e.g. to evaluate on Gymnasium."""
        n = Normalizer(
            self.obs_dim,
            self.num_envs,
            self.gamma,
            self.clip_obs,
            self.clip_reward,
            self.normalize_obs,
            self.normalize_reward,
            self.epsilon,
        )
        g = {k: np.asarray(v, np.float64) for k, v in s._asdict().items()}
        n.load_state_dict(
            {
                "obs_mean": g["obs_mean"],
                "obs_var": g["obs_var"],
                "obs_count": g["obs_count"],
                "ret_mean": g["ret_mean"],
                "ret_var": g["ret_var"],
                "ret_count": g["ret_count"],
                "returns": g["returns"],
            }
        )
        return n


EXTRA_METRICS = (
    "charts/episodes",
    "charts/episodic_return",
    "charts/episodic_length",
    "env/nonfinite",
    "policy/nonfinite_actions",
)


class RolloutState(NamedTuple):
    """The environment side of training, all on the device (what :class:`proxrl.rollout.Collector` holds)."""

    env: Any  # the vmapped EnvState of the num_envs envs
    norm: NormState
    obs: jax.Array  # (N, obs_dim) normalised current observation
    ep_ret: jax.Array  # (N,) raw return of the current episodes
    ep_len: jax.Array  # (N,) their lengths
    key: jax.Array  # for the environments' resets


class Carry(NamedTuple):
    """Everything that goes from one iteration to the next."""

    learner: Learner
    rollout: RolloutState


def _where_done(done: jax.Array, new: Any, old: Any) -> Any:
    """Per env: ``new`` where ``done`` else ``old`` (done has the leading env axis)."""
    return jax.tree.map(lambda n, o: jnp.where(done.reshape(done.shape + (1,) * (o.ndim - 1)), n, o), new, old)


def make_rollout(
    env: Any, model: ActorCritic, norm: JaxNormalizer, num_envs: int
) -> tuple[Callable[[jax.Array], RolloutState], Callable[..., tuple[RolloutState, Rollout, dict[str, jax.Array]]]]:
    """``reset(key) -> RolloutState`` and ``collect(params, state, noise) -> (state, rollout, info)``.

    ``collect`` is one rollout of ``num_envs`` envs as a ``lax.scan`` over the steps of ``noise``
    (num_steps, num_envs, ...), the policy's pre-drawn noise; ``info`` holds, per step and
    env, the return and length of the episode that ended there (0 elsewhere) and the counts of
    non-finite observations/rewards (``bad_env``) and actions (``bad_action``). Pure functions:
    jit or scan them as you like.
    """
    N = num_envs
    low, high = jnp.asarray(env.action_low, jnp.float32), jnp.asarray(env.action_high, jnp.float32)
    v_reset, v_step = jax.vmap(env.reset), jax.vmap(env.step)

    def reset(key: jax.Array) -> RolloutState:
        key, k0 = jax.random.split(key)
        states = v_reset(jax.random.split(k0, N))
        ns, obs = norm.obs(norm.init(), states.obs)
        return RolloutState(states, ns, obs, jnp.zeros(N, jnp.float32), jnp.zeros(N, jnp.int32), key)

    def env_step(params: Any, c: RolloutState, noise: jax.Array) -> tuple[RolloutState, dict[str, jax.Array]]:
        a = model.sample(model.dist(params, c.obs), noise)
        nxt = v_step(c.env, jnp.clip(a, low, high))
        term, trunc = nxt.terminated, nxt.truncated
        done = term | trunc
        boot = trunc & ~term  # bootstrap from the true final observation
        key, rk = jax.random.split(c.key)
        states = _where_done(done, v_reset(jax.random.split(rk, N)), nxt)  # SAME_STEP autoreset
        ep_ret, ep_len = c.ep_ret + nxt.reward, c.ep_len + 1
        final = jnp.where(boot[:, None], norm.apply_obs(c.norm, nxt.obs), 0.0)
        ns, reward = norm.reward(c.norm, nxt.reward, done)
        ns, obs = norm.obs(ns, states.obs)
        out = {
            "obs": c.obs,
            "actions": a,
            "rewards": reward,
            "dones": done.astype(jnp.float32),
            "truncated": boot.astype(jnp.float32),
            "final_obs": final,
            "ep_ret": jnp.where(done, ep_ret, 0.0),
            "ep_len": jnp.where(done, ep_len, 0),
            "bad_env": jnp.sum(~(jnp.all(jnp.isfinite(nxt.obs), axis=-1) & jnp.isfinite(nxt.reward))),
            "bad_action": jnp.sum(~jnp.all(jnp.isfinite(a), axis=-1)),
        }
        c = RolloutState(states, ns, obs, jnp.where(done, 0.0, ep_ret), jnp.where(done, 0, ep_len), key)
        return c, out

    def collect(params: Any, c: RolloutState, noise: jax.Array) -> tuple[RolloutState, Rollout, dict[str, jax.Array]]:
        c, out = jax.lax.scan(lambda c, n: env_step(params, c, n), c, noise)
        fields = ("obs", "actions", "rewards", "dones", "truncated", "final_obs")
        rollout = Rollout(*(out.pop(k) for k in fields), c.obs)
        return c, rollout, out

    return reset, collect


@dataclass
class Trainer:
    """The jitted pieces of an on-device run (see :func:`make_trainer`)."""

    cfg: TrainConfig
    env: Any
    model: ActorCritic
    normalizer: JaxNormalizer
    init: Callable[[Learner], Carry]
    run: Callable[[Carry, jax.Array], tuple[Carry, dict[str, jax.Array]]]
    learner: Learner
    iterations_per_call: int


def make_trainer(cfg: TrainConfig | Plan, env: Any = None, iterations_per_call: int = 1) -> Trainer:
    """Build (not yet compile) the jitted ``init(learner)`` and ``run(carry, iterations)`` of an
    on-device run of ``cfg``.

    ``env`` defaults to ``proxrl.jax_envs.make(cfg.env)``; ``run`` performs the iterations numbered
    by the int32 vector ``iterations`` (0-based) as one ``lax.scan`` and donates its carry. When
    ``iterations_per_call`` does not divide ``cfg.num_iterations``, iterations numbered
    ``>= cfg.num_iterations`` are skipped (NaN metrics), so the last, partial call needs no second
    compile. A config is resolved first (:func:`proxrl.plan.resolve`), a plan taken as it is.
    """
    plan = resolve(cfg)
    cfg = plan.config
    if cfg.num_seeds != 1:
        raise ConfigError("num_seeds", cfg.num_seeds, "the on-device trainer trains one seed (num_seeds=1)")
    if not isinstance(iterations_per_call, int) or isinstance(iterations_per_call, bool) or iterations_per_call < 1:
        raise ConfigError("iterations_per_call", iterations_per_call, "must be a positive integer")
    if env is None:
        env = plan.backend.make(cfg.env, cfg.num_envs) if plan.on_device else _jax_port(cfg.env)
    T, N = cfg.onpolicy.num_steps, cfg.num_envs
    model, ctx, learner = build_learner(cfg, env.obs_dim, env.act_dim)
    update = make_update(ctx, cfg.onpolicy.gamma, cfg.onpolicy.gae_lambda)
    norm = JaxNormalizer.from_config(cfg, env.obs_dim)
    reset, collect = make_rollout(env, model, norm, N)
    seed_key = jax.random.PRNGKey(cfg.seed)
    rollout_key = jax.random.fold_in(seed_key, 1)  # the host loop's noise key: the same action noise
    num_iterations = cfg.num_iterations

    def init(learner: Learner) -> Carry:
        learner = jax.tree.map(jnp.copy, learner)  # the run donates its carry; the caller keeps its learner
        return Carry(learner, reset(jax.random.fold_in(seed_key, 2)))

    def iteration(c: Carry, it: jax.Array) -> tuple[Carry, dict[str, jax.Array]]:
        noise = model.noise(jax.random.fold_in(rollout_key, it), (T, N))
        rs, rollout, out = collect(c.learner.params, c.rollout, noise)
        learner, metrics = update(c.learner, rollout)
        episodes = jnp.sum(rollout.dones)
        metrics = dict(metrics)
        metrics["charts/episodes"] = episodes
        metrics["charts/episodic_return"] = jnp.where(episodes > 0, jnp.sum(out["ep_ret"]) / episodes, jnp.nan)
        metrics["charts/episodic_length"] = jnp.where(episodes > 0, jnp.sum(out["ep_len"]) / episodes, jnp.nan)
        metrics["env/nonfinite"] = jnp.sum(out["bad_env"]).astype(jnp.float32)
        metrics["policy/nonfinite_actions"] = jnp.sum(out["bad_action"]).astype(jnp.float32)
        return Carry(learner, rs), metrics

    def skip(c: Carry, it: jax.Array) -> tuple[Carry, dict[str, jax.Array]]:
        # the metrics' structure from the update alone (tracing it, not the environment, a second time)
        o, a = (T, N, env.obs_dim), (T, N, env.act_dim)
        f32 = lambda *shape: jax.ShapeDtypeStruct(shape, jnp.float32)  # noqa: E731
        rollout = Rollout(f32(*o), f32(*a), f32(T, N), f32(T, N), f32(T, N), f32(*o), f32(N, env.obs_dim))
        shapes = jax.eval_shape(update, c.learner, rollout)[1] | {k: f32() for k in EXTRA_METRICS}
        return c, jax.tree.map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), shapes)

    def maybe_iteration(c: Carry, it: jax.Array) -> tuple[Carry, dict[str, jax.Array]]:
        return jax.lax.cond(it < num_iterations, iteration, skip, c, it)

    # the skip branch only where a last call is partial: it costs ~10% more compile time on the CPU
    body = iteration if num_iterations % iterations_per_call == 0 else maybe_iteration

    def run(c: Carry, iterations: jax.Array) -> tuple[Carry, dict[str, jax.Array]]:
        return jax.lax.scan(body, c, iterations)

    return Trainer(
        cfg, env, model, norm, jax.jit(init), jax.jit(run, donate_argnums=(0,)), learner, iterations_per_call
    )


class DeviceRollouts:
    """The on-device rollout source of :func:`proxrl.loop.run_loop`: ``iterations_per_call`` iterations
    (rollout and update) per compiled call of :func:`make_trainer`'s ``run``, the
    :class:`RolloutState` kept on the device between calls.

    Building it compiles ``init`` and ``run`` (their times are in :meth:`timing`, not in the loop's).
    A checkpoint holds the RolloutState's arrays (the envs' states, the float32 normaliser, the
    current observations and episode counters, the reset key), so resume is exact.
    """

    name = "device"

    def __init__(self, trainer: Trainer) -> None:
        self.tr = trainer
        self.iterations_per_call = trainer.iterations_per_call
        self.batch_size = trainer.cfg.batch_size
        self.its = jnp.arange(self.iterations_per_call, dtype=jnp.int32)
        t0 = time.perf_counter()
        init = trainer.init.lower(trainer.learner).compile()
        t_init_compile = time.perf_counter() - t0
        t0 = time.perf_counter()
        carry = jax.block_until_ready(init(trainer.learner))
        self.init_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        self.run_compiled = trainer.run.lower(carry, self.its).compile()
        self.compile_s = t_init_compile + time.perf_counter() - t0
        self.state: RolloutState = carry.rollout
        self.global_step = 0
        self.call_s: list[float] = []
        self._owned = False  # whether the learner handed to run() came from an earlier call (donatable)

    def run(self, learner: Learner, first: int, count: int) -> tuple[Learner, list[Iteration]]:
        if not self._owned:  # the caller's arrays (a template or a restored checkpoint): donate a copy
            learner = jax.tree.map(jnp.array, learner)
            self._owned = True
        t0 = time.perf_counter()
        carry, metrics = self.run_compiled(Carry(learner, self.state), self.its + first)
        metrics = jax.device_get(metrics)
        self.call_s.append(time.perf_counter() - t0)
        self.state = carry.rollout
        outs = []
        for j in range(count):
            it = first + j
            m = {k: v[j] for k, v in metrics.items()}
            if m["env/nonfinite"] > 0:
                raise EnvError(f"the environment returned a non-finite observation or reward in iteration {it + 1}")
            if m["policy/nonfinite_actions"] > 0:
                raise ModelError(f"the policy produced a non-finite action in iteration {it + 1}")
            ret, length, n = (
                float(m.pop(k)) for k in ("charts/episodic_return", "charts/episodic_length", "charts/episodes")
            )
            self.global_step = (it + 1) * self.batch_size
            outs.append(Iteration(m, [(ret, length, n)], [ret] if n > 0 else [], self.global_step))
        return carry.learner, outs

    def checkpoint_state(self, s: int) -> dict[str, Any]:
        leaves = jax.device_get(jax.tree.leaves(self.state))
        loop = {f"state_{i:03d}": np.asarray(x) for i, x in enumerate(leaves)} | {"global_step": self.global_step}
        return {"normalizer": self.normalizer(0).state_dict(), "loop": loop, "meta": {}}

    def load_checkpoints(self, checkpoints: list[dict[str, Any]]) -> bool:
        (ck,) = checkpoints
        leaves, treedef = jax.tree.flatten(self.state)
        saved = [ck["loop"].get(f"state_{i:03d}") for i in range(len(leaves))]
        if any(x is None for x in saved):
            raise CheckpointError(
                f"the checkpoint holds {sum(x is not None for x in saved)} rollout state arrays, not {len(leaves)}"
            )
        for i, (x, y) in enumerate(zip(leaves, saved, strict=True)):
            if np.shape(x) != np.shape(y):
                raise CheckpointError(
                    f"rollout state array {i} has shape {np.shape(y)} where {np.shape(x)} is expected"
                )
        self.state = jax.tree.unflatten(treedef, [jnp.asarray(y, x.dtype) for x, y in zip(leaves, saved, strict=True)])
        self.global_step = int(ck["loop"]["global_step"])
        return True

    def normalizer(self, s: int) -> Normalizer:
        return self.tr.normalizer.to_host(self.state.norm)

    def timing(self) -> DeviceTiming:
        device = str(jax.tree.leaves(self.state)[0].devices().pop())
        return DeviceTiming(self.compile_s, self.init_s, list(self.call_s), self.iterations_per_call, device)


def train_on_device(
    cfg: TrainConfig | Plan,
    env: Any = None,
    iterations_per_call: int | None = None,
    callback: Callable[[int, dict[str, float]], None] | None = None,
    resume: bool = False,
    checkpoint: Path | str | None = None,
) -> Result:
    """Train ``cfg`` with the rollout and the update on the device, ``iterations_per_call`` per call
    (default ``cfg.device_iterations``; ``proxrl train --env-backend jax`` comes here).

    ``cfg.num_envs`` JAX envs (``env``, default ``proxrl.jax_envs.make(cfg.env)``) step in
    ``cfg.onpolicy.num_steps``-step rollouts for ``cfg.num_iterations`` iterations, in the training
    loop of :func:`proxrl.train.train` (:func:`proxrl.loop.run_loop`): the same rows (``charts/sps``
    and ``charts/time`` are those of the end of the call that ran the iteration; times exclude the
    compile, reported in ``Result.timing``), ``callback(iteration, row)``, and with ``cfg.run_dir``
    the same ``metrics.csv``, TensorBoard events and checkpoints (every ``cfg.checkpoint_every``
    iterations, checked at the end of each call), SIGINT/SIGTERM handling and exact resume
    (``resume=True`` continues the run in ``cfg.run_dir``). Raises :class:`~proxrl.envs.EnvError` /
    :class:`~proxrl.rows.ModelError` after a call whose rollout saw a non-finite observation/reward /
    action, and ModelError for a non-finite loss with ``cfg.nonfinite='stop'``. A config is resolved
    first (:func:`proxrl.plan.resolve`), a plan taken as it is.
    """
    plan = resolve(cfg)
    cfg = plan.config
    check_run_dir(cfg, resume)
    configure_jax()
    with StopOnSignal() as stop:
        tr = make_trainer(plan, env, cfg.device_iterations if iterations_per_call is None else iterations_per_call)
        source = DeviceRollouts(tr)
        spaces = _spaces(cfg.env, tr.env)
        return run_loop(cfg, [cfg], tr.model, [tr.learner], source, spaces, callback, resume, stop, checkpoint)


def _jax_port(env_id: str) -> Any:
    """The JAX port of ``env_id`` for a run whose envs are not the jax backend's (a host config with an ``env``)."""
    from proxrl.jax_envs import make

    return make(env_id)


def _spaces(env_id: str, env: Any) -> dict[str, str]:
    """The spaces a checkpoint records: the Gymnasium env's that ``env`` ports (so that eval and
    ``proxrl.load`` find them), else a description of the JAX env."""
    import gymnasium as gym

    if env_id in gym.registry:
        g = gym.make(env_id)
        try:
            if g.observation_space.shape == (env.obs_dim,) and g.action_space.shape == (env.act_dim,):
                return {"obs_space": str(g.observation_space), "act_space": str(g.action_space)}
        finally:
            g.close()
    name = type(env).__name__
    return {"obs_space": f"{name} obs ({env.obs_dim},)", "act_space": f"{name} action ({env.act_dim},)"}


def resume_on_device(
    run_dir: Path | str,
    env: Any = None,
    iterations_per_call: int | None = None,
    callback: Callable[[int, dict[str, float]], None] | None = None,
    checkpoint: Path | str | None = None,
) -> Result:
    """Continue the on-device run in ``run_dir`` exactly from its newest intact checkpoint (or ``checkpoint``)."""
    cfg = resume_config(run_dir, checkpoint)
    return train_on_device(cfg, env, iterations_per_call, callback, resume=True, checkpoint=checkpoint)
