"""Distances d(a, b) between the anchor's statistic ``a = f(theta~)`` and the current ``b = f(theta)``.

Elementwise distances are averaged over the elements of the statistic, so d is a scalar.
All satisfy d(a, a) = 0 with zero gradient in b at b = a.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp

from proxrl.distributions import categorical_kl, gaussian_kl

__all__ = ["Distance", "REGISTRY", "squared", "absolute", "huber", "inverse_huber", "kl", "make_distance"]


@dataclass(frozen=True)
class Distance:
    """A registered distance; ``needs_distribution`` marks distances between distributions (KL)."""

    name: str
    fn: Callable[..., jax.Array]
    needs_distribution: bool = False


REGISTRY: dict[str, Distance] = {}


def _register(name: str, needs_distribution: bool = False) -> Callable:
    def deco(fn: Callable) -> Callable:
        REGISTRY[name] = Distance(name, fn, needs_distribution)
        return fn

    return deco


@_register("squared")
def squared(a: jax.Array, b: jax.Array) -> jax.Array:
    """d(a, b) = mean (a - b)^2."""
    return jnp.mean((a - b) ** 2)


def _abs(x: jax.Array) -> jax.Array:
    """|x| with derivative sign(x), i.e. 0 at x = 0 (jnp.abs has derivative 1 there)."""
    return x * jax.lax.stop_gradient(jnp.sign(x))


@_register("absolute")
def absolute(a: jax.Array, b: jax.Array) -> jax.Array:
    """d(a, b) = mean |a - b|."""
    return jnp.mean(_abs(a - b))


@_register("huber")
def huber(a: jax.Array, b: jax.Array, delta: float = 1.0) -> jax.Array:
    """d(a, b) = mean h(a - b), h(x) = x^2/2 for |x| <= delta, delta (|x| - delta/2) beyond."""
    x = _abs(a - b)
    return jnp.mean(jnp.where(x <= delta, 0.5 * x**2, delta * (x - 0.5 * delta)))


@_register("inverse_huber")
def inverse_huber(a: jax.Array, b: jax.Array) -> jax.Array:
    """d(a, b) = mean g(a - b), g(x) = |x| for |x| <= 1, x^2/2 + 1/2 beyond (proximity VI's choice)."""
    x = _abs(a - b)
    return jnp.mean(jnp.where(x <= 1.0, x, 0.5 * x**2 + 0.5))


@_register("kl", needs_distribution=True)
def kl(a: tuple[jax.Array, ...], b: tuple[jax.Array, ...]) -> jax.Array:
    """d(a, b) = mean_s KL(pi_anchor(.|s) || pi_theta(.|s)), for Gaussian (mu, log sigma) or Categorical (logits,)."""
    if len(a) == 1:
        return jnp.mean(categorical_kl(a[0], b[0]))
    return jnp.mean(gaussian_kl(a[0], a[1], b[0], b[1]))


def make_distance(name: str, **params: Any) -> Callable[[Any, Any], jax.Array]:
    """The distance ``name`` with its parameters bound (only Huber has one: ``delta``)."""
    fn = REGISTRY[name].fn
    return partial(fn, delta=params.get("delta", 1.0)) if name == "huber" else fn
