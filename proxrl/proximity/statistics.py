"""Proximity statistics f(theta): small pure functions of (model, params, obs).

A statistic is registered with :func:`register`; that is all it takes to make it available to
every algorithm, the CLI and the config validation (see docs/proximity.md).

Each statistic declares its ``kind`` (``scalar``, ``vector`` or ``distribution``, which decides
the distances that apply), whether it is ``per_state`` (one value per observation of the batch,
so an EMA of it across batches is meaningless) and whether it needs a Gaussian policy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import jax
import jax.numpy as jnp

__all__ = [
    "Statistic",
    "REGISTRY",
    "register",
    "entropy",
    "mean_action",
    "log_std",
    "std",
    "distribution",
    "value",
    "value_variance",
    "marginal_action_entropy",
]

StatFn = Callable[[Any, Any, jax.Array], Any]


@dataclass(frozen=True)
class Statistic:
    """A registered proximity statistic."""

    name: str
    fn: StatFn
    kind: Literal["scalar", "vector", "distribution"]
    per_state: bool
    needs_gaussian: bool = False

    def __call__(self, model: Any, params: Any, obs: jax.Array) -> Any:
        return self.fn(model, params, obs)


REGISTRY: dict[str, Statistic] = {}


def register(
    name: str,
    kind: Literal["scalar", "vector", "distribution"],
    per_state: bool,
    needs_gaussian: bool = False,
) -> Callable[[StatFn], StatFn]:
    """Decorator: register ``fn(model, params, obs) -> statistic`` under ``name``."""

    def deco(fn: StatFn) -> StatFn:
        REGISTRY[name] = Statistic(name, fn, kind, per_state, needs_gaussian)
        return fn

    return deco


@register("entropy", "scalar", per_state=False)
def entropy(model: Any, params: Any, obs: jax.Array) -> jax.Array:
    """f(theta) = (1/B) sum_s H(pi_theta(.|s)); for a Gaussian mean_s sum_i [log sigma_i(s) + log(2 pi e)/2].

    With a state-independent std this does not depend on the states.
    """
    return jnp.mean(model.entropy(model.dist(params, obs)))


@register("mean_action", "vector", per_state=True, needs_gaussian=True)
def mean_action(model: Any, params: Any, obs: jax.Array) -> jax.Array:
    """f(theta) = mu_theta(s) for every state s of the batch, shape (B, act_dim)."""
    mu, _ = model.dist(params, obs)
    return mu


@register("log_std", "vector", per_state=False, needs_gaussian=True)
def log_std(model: Any, params: Any, obs: jax.Array) -> jax.Array:
    """f(theta) = mean_s log sigma_theta(s), shape (act_dim,)."""
    _, ls = model.dist(params, obs)
    return jnp.mean(ls.reshape(-1, ls.shape[-1]), axis=0)


@register("std", "vector", per_state=False, needs_gaussian=True)
def std(model: Any, params: Any, obs: jax.Array) -> jax.Array:
    """f(theta) = mean_s sigma_theta(s), shape (act_dim,)."""
    _, ls = model.dist(params, obs)
    return jnp.mean(jnp.exp(ls).reshape(-1, ls.shape[-1]), axis=0)


@register("distribution", "distribution", per_state=True)
def distribution(model: Any, params: Any, obs: jax.Array) -> tuple[jax.Array, ...]:
    """f(theta) = pi_theta(.|s) as its parameters per state, (mu, log sigma) or (logits,); pair it with d = KL."""
    return model.dist(params, obs)


@register("value", "vector", per_state=True)
def value(model: Any, params: Any, obs: jax.Array) -> jax.Array:
    """f(theta) = V_theta(s) for every state of the batch, shape (B,)."""
    return model.value(params, obs)


@register("value_variance", "scalar", per_state=False)
def value_variance(model: Any, params: Any, obs: jax.Array) -> jax.Array:
    """f(theta) = Var_s[V_theta(s)] over the batch's states (the paper's "variance of expected reward")."""
    return jnp.var(model.value(params, obs))


@register("marginal_action_entropy", "scalar", per_state=False, needs_gaussian=True)
def marginal_action_entropy(model: Any, params: Any, obs: jax.Array) -> jax.Array:
    """Entropy of the action marginal under the batch's state occupancy, p(a) = E_s[pi(a|s)].

    Approximated by the Gaussian with p's covariance, Sigma = Cov_s[mu(s)] + E_s[diag sigma(s)^2]:
    f(theta) = 1/2 log det(2 pi e Sigma). It grows when the policy acts differently in different
    visited states or more noisily in them (a state-occupancy-weighted exploration statistic).
    """
    mu, ls = model.dist(params, obs)
    mu = mu.reshape(-1, mu.shape[-1])
    centred = mu - mu.mean(axis=0)
    cov = centred.T @ centred / mu.shape[0] + jnp.diag(jnp.mean(jnp.exp(2.0 * ls.reshape(-1, ls.shape[-1])), axis=0))
    _, logdet = jnp.linalg.slogdet(cov)
    d = mu.shape[-1]
    return 0.5 * (logdet + d * jnp.log(2.0 * jnp.pi * jnp.e))
