"""Magnitudes k: ``init``/``update`` controllers with a small state holding the current ``k``.

:func:`as_magnitude` turns what a user passes as ``k`` into a controller:

* a float: :func:`constant` (the paper: k = 0.01);
* an ``optax.Schedule`` (any ``count -> k`` function): :func:`schedule`, k_n = s(n) after n updates;
* a :class:`Magnitude` (``init() -> state``, ``update(state, distance) -> state``) as it is.

Built in: :func:`constant`, :func:`exponential` (k_{n+1} = decay * k_n), :func:`linear`
(k_n = k_0 + (k_final - k_0) min(n / N, 1)) and :func:`adaptive` (k doubles when the mean distance
exceeds 1.5 x target and halves below target / 1.5, the KL-penalty PPO rule of Schulman et al.
2017). ``update`` receives the mean distance since the last update; when it is called is the
caller's choice (proxrl's trainer: once per iteration).
"""

from __future__ import annotations

import numbers
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

__all__ = [
    "Magnitude",
    "MagnitudeState",
    "as_magnitude",
    "constant",
    "schedule",
    "linear",
    "exponential",
    "adaptive",
]


class MagnitudeState(NamedTuple):
    """The current magnitude ``k`` and the number of updates so far."""

    k: jax.Array
    count: jax.Array


class Magnitude(NamedTuple):
    """A k controller: ``init() -> MagnitudeState``, ``update(state, distance) -> MagnitudeState``."""

    init: Callable[[], MagnitudeState]
    update: Callable[[MagnitudeState, jax.Array], MagnitudeState]
    name: str = "custom"


def _start(k0: float) -> Callable[[], MagnitudeState]:
    def init() -> MagnitudeState:
        return MagnitudeState(jnp.asarray(k0, jnp.float32), jnp.zeros((), jnp.int32))

    return init


def _check_k(k: float, who: str) -> None:
    if not (isinstance(k, numbers.Real) and not isinstance(k, bool) and 0.0 <= float(k) < float("inf")):
        raise ValueError(f"magnitudes.{who}: k={k!r} must be a finite number >= 0")


def constant(k: float) -> Magnitude:
    """k_n = k for every n."""
    _check_k(k, "constant")

    def update(state: MagnitudeState, distance: jax.Array) -> MagnitudeState:
        del distance
        return state

    return Magnitude(_start(k), update, "constant")


def schedule(fn: Callable[[jax.Array], Any]) -> Magnitude:
    """k_n = fn(n) after n updates (``fn``: an ``optax.Schedule`` or any ``count -> k`` function)."""

    def init() -> MagnitudeState:
        count = jnp.zeros((), jnp.int32)
        return MagnitudeState(jnp.asarray(fn(count), jnp.float32), count)

    def update(state: MagnitudeState, distance: jax.Array) -> MagnitudeState:
        del distance
        count = state.count + 1
        return MagnitudeState(jnp.asarray(fn(count), state.k.dtype), count)

    return Magnitude(init, update, "schedule")


def linear(k0: float, k_final: float, num_updates: int) -> Magnitude:
    """k_n = k_0 + (k_final - k_0) * min(n / num_updates, 1)."""
    _check_k(k0, "linear")
    _check_k(k_final, "linear")

    def update(state: MagnitudeState, distance: jax.Array) -> MagnitudeState:
        del distance
        count = state.count + 1
        frac = jnp.minimum(count.astype(jnp.float32) / num_updates, 1.0)
        return MagnitudeState(jnp.asarray(k0 + (k_final - k0) * frac, state.k.dtype), count)

    return Magnitude(_start(k0), update, "linear")


def exponential(k0: float, decay: float) -> Magnitude:
    """k_{n+1} = decay * k_n."""
    _check_k(k0, "exponential")

    def update(state: MagnitudeState, distance: jax.Array) -> MagnitudeState:
        del distance
        return MagnitudeState(state.k * decay, state.count + 1)

    return Magnitude(_start(k0), update, "exponential")


def adaptive(k0: float, target: float) -> Magnitude:
    """k_{n+1} = 2 k_n if distance > 1.5 target, k_n / 2 if distance < target / 1.5, else k_n."""
    _check_k(k0, "adaptive")
    if not target > 0:
        raise ValueError(f"magnitudes.adaptive: target={target!r} must be > 0")

    def update(state: MagnitudeState, distance: jax.Array) -> MagnitudeState:
        k = state.k
        up = distance > 1.5 * target
        down = distance < target / 1.5
        return MagnitudeState(jnp.where(up, k * 2.0, jnp.where(down, k * 0.5, k)), state.count + 1)

    return Magnitude(_start(k0), update, "adaptive")


def as_magnitude(k: float | Callable[[jax.Array], Any] | Magnitude) -> Magnitude:
    """A float is :func:`constant`, a callable :func:`schedule`, a :class:`Magnitude` itself."""
    if isinstance(k, Magnitude):
        return k
    if isinstance(k, numbers.Real) and not isinstance(k, bool):
        return constant(float(k))
    if callable(k):
        return schedule(k)
    raise TypeError(f"k={k!r}: pass a float, an optax.Schedule (count -> k) or a proxrl.proximity.magnitudes.Magnitude")
