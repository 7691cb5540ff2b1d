"""The on-policy learner: rollout arrays -> advantages (GAE, time-limit bootstrap) -> update epochs.

One jitted function, :func:`make_update`'s ``update``, does everything between two rollouts: values
and log-probs of the rollout, the truncation bootstrap, GAE as a reverse ``lax.scan``, and
``num_epochs`` x ``num_minibatches`` gradient steps (fast or exact) with a per-epoch shuffle as
nested ``lax.scan``s, then the per-iteration anchor and magnitude updates.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from proxrl import aot
from proxrl.batch import Batch, Rollout
from proxrl.updates import STEPS, StepContext
from proxrl.updates.common import advance_anchors

__all__ = ["Rollout", "Learner", "gae", "explained_variance", "make_update", "act", "act_seeds", "split_seeds"]


class Learner(NamedTuple):
    """Everything the update changes: the whole learner state (checkpointed as is)."""

    params: Any
    opt_state: Any
    constraints: tuple
    key: jax.Array
    iteration: jax.Array


def gae(
    rewards: jax.Array,
    values: jax.Array,
    dones: jax.Array,
    last_value: jax.Array,
    gamma: float,
    lam: float,
) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation over time-major arrays.

    delta_t = r_t + gamma V(s_{t+1}) (1 - done_t) - V(s_t);  A_t = delta_t + gamma lam (1 - done_t) A_{t+1}.
    Truncation is handled by the caller adding gamma V(final obs) to r_t, so a truncated step is a
    done step whose reward already carries the bootstrap. Returns (advantages, returns = A + V).
    """
    next_values = jnp.concatenate([values[1:], last_value[None]], axis=0)
    not_done = 1.0 - dones
    deltas = rewards + gamma * next_values * not_done - values

    def step(carry: jax.Array, x: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        delta, nd = x
        carry = delta + gamma * lam * nd * carry
        return carry, carry

    _, adv = jax.lax.scan(step, jnp.zeros_like(last_value), (deltas, not_done), reverse=True)
    return adv, adv + values


def explained_variance(pred: jax.Array, target: jax.Array) -> jax.Array:
    """1 - Var[target - pred] / Var[target] (nan when Var[target] = 0)."""
    var = jnp.var(target)
    return jnp.where(var == 0, jnp.nan, 1.0 - jnp.var(target - pred) / var)


def make_update(ctx: StepContext, gamma: float, gae_lambda: float, num_seeds: int = 1) -> Callable:
    """Build the jitted ``update(learner, rollout) -> (learner, metrics)`` of one iteration.

    With ``num_seeds > 1`` the learner is stacked per seed (leading axis), the rollout holds the
    seeds' env blocks side by side (T, num_seeds * E, ...), and the update is ``jax.vmap`` of the
    single-seed one: every seed is updated independently, in one call."""
    step_fn = STEPS[ctx.update] if ctx.constraints.constraints else STEPS["fast"]
    model = ctx.model

    def prepare(params: Any, r: Rollout) -> Batch:
        T, N = r.rewards.shape
        values = model.value(params, r.obs)
        rewards = r.rewards + gamma * model.value(params, r.final_obs) * r.truncated
        last_value = model.value(params, r.last_obs)
        adv, returns = gae(rewards, values, r.dones, last_value, gamma, gae_lambda)
        logp = model.log_prob(model.dist(params, r.obs), r.actions)
        flat = lambda x: x.reshape((T * N,) + x.shape[2:])  # noqa: E731
        return Batch(flat(r.obs), flat(r.actions), flat(logp), flat(values), flat(adv), flat(returns))

    def update(learner: Learner, rollout: Rollout) -> tuple[Learner, dict[str, jax.Array]]:
        batch = prepare(learner.params, rollout)
        n = batch.obs.shape[0]
        mb = n // ctx.num_minibatches
        key, ek = jax.random.split(learner.key)

        def minibatch(carry: tuple, xs: tuple) -> tuple:
            params, opt_state, cstates = carry
            mbatch, k = xs
            params, opt_state, cstates, m, d = step_fn(ctx, params, opt_state, cstates, mbatch, k)
            return (params, opt_state, cstates), (m, d)

        def epoch(carry: tuple, k: jax.Array) -> tuple:
            kp, ks = jax.random.split(k)
            perm = jax.random.permutation(kp, n)
            shuffled = jax.tree.map(lambda x: x[perm].reshape((ctx.num_minibatches, mb) + x.shape[1:]), batch)
            return jax.lax.scan(minibatch, carry, (shuffled, jax.random.split(ks, ctx.num_minibatches)))

        carry = (learner.params, learner.opt_state, learner.constraints)
        (params, opt_state, cstates), (metrics, dists) = jax.lax.scan(
            epoch, carry, jax.random.split(ek, ctx.num_epochs)
        )
        metrics = jax.tree.map(jnp.mean, metrics)
        cons = ctx.constraints
        if cons.constraints:
            # per-iteration anchors (and the statistic EMA) see the first minibatch's states
            _, auxes = cons.penalty(cstates, params, ctx.policy_fn, batch.obs[:mb])
            cstates = advance_anchors(ctx, cstates, params, auxes, "iteration")
            # k moves once per iteration, on each constraint's mean distance over the iteration's steps
            cstates = cons.update_magnitude(cstates, [jnp.mean(d) for d in dists])
        metrics["losses/explained_variance"] = explained_variance(batch.values, batch.returns)
        # the schedule's value in this iteration, from the learner's own count (not the optimizer's state)
        metrics["charts/learning_rate"] = ctx.schedule(learner.iteration * (ctx.num_epochs * ctx.num_minibatches))
        new = Learner(params, opt_state, cstates, key, learner.iteration + 1)
        return new, metrics

    key = None if ctx.program_key is None else f"{ctx.program_key}|gamma={gamma}|lambda={gae_lambda}"
    if num_seeds == 1:
        return aot.jit(update, "update", key, donate_argnums=(0,))

    def update_seeds(learner: Learner, rollout: Rollout) -> tuple[Learner, dict[str, jax.Array]]:
        return jax.vmap(update)(learner, split_seeds(rollout, num_seeds))

    return aot.jit(update_seeds, "update_seeds", key and f"{key}|seeds={num_seeds}", donate_argnums=(0,))


def split_seeds(rollout: Rollout, num_seeds: int) -> Rollout:
    """(T, S * E, ...) env blocks -> (S, T, E, ...) per seed; ``last_obs`` (S * E, d) -> (S, E, d)."""

    def split(x: jax.Array) -> jax.Array:
        T, N = x.shape[:2]
        return jnp.swapaxes(x.reshape((T, num_seeds, N // num_seeds) + x.shape[2:]), 0, 1)

    last = rollout.last_obs
    fields = [split(x) for x in rollout[:-1]]
    return Rollout(*fields, last.reshape((num_seeds, last.shape[0] // num_seeds) + last.shape[1:]))


@partial(jax.jit, static_argnums=0)
def act(model: Any, params: Any, obs: jax.Array, noise: jax.Array) -> jax.Array:
    """A sample of pi(.|s) from pre-drawn noise (Gaussian: mu + sigma * eps; Categorical: Gumbel-max).

    One jitted call per vector step of the rollout."""
    return model.sample(model.dist(params, obs), noise)


@partial(jax.jit, static_argnums=(0, 1))
def act_seeds(model: Any, num_seeds: int, params: Any, obs: jax.Array, noise: jax.Array) -> jax.Array:
    """:func:`act` for ``num_seeds`` seeds at once: params stacked per seed, obs and noise in env blocks
    (S * E, ...); one call for every seed."""
    blocks = lambda x: x.reshape((num_seeds, x.shape[0] // num_seeds) + x.shape[1:])  # noqa: E731
    a = jax.vmap(lambda p, o, n: model.sample(model.dist(p, o), n))(params, blocks(obs), blocks(noise))
    return a.reshape((obs.shape[0],) + a.shape[2:])
