"""Anchors theta~: ``init``/``update`` pairs with one small state each, never a trained parameter.

* :func:`ema`: theta~ <- decay * theta~ + (1 - decay) * theta (decay 0 equals :func:`previous`).
* :func:`previous`: theta~ = the latest iterate (the point gradient ascent linearises around).
* :func:`ema_statistic`: the anchor is a zero-debiased EMA of the statistic itself,
  m <- decay * m + (1 - decay) * f(theta), f~ = m / (1 - decay^n) (what proximity VI did).

An :class:`Anchor` has three pure functions:

* ``init(params, stat) -> state`` (``stat``: the statistic at ``params``, for its shape),
* ``update(state, params, stat) -> state`` after an optimizer step (``params``: the new parameters;
  ``stat``: the statistic the penalty just saw),
* ``statistic(state, stat_at, current) -> f(theta~)``: the anchor's statistic, wrapped in
  ``stop_gradient``; ``stat_at(params)`` evaluates the statistic at other parameters and ``current``
  is f(theta).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["Anchor", "ParamsAnchorState", "StatisticEmaState", "ema", "previous", "ema_statistic"]


class Anchor(NamedTuple):
    """An anchor as three pure functions (see the module docstring); ``tracks_params`` is False for
    :func:`ema_statistic`, whose state is a statistic, not parameters."""

    init: Callable[[Any, Any], Any]
    update: Callable[[Any, Any, Any], Any]
    statistic: Callable[[Any, Callable[[Any], Any], Any], Any]
    name: str
    tracks_params: bool = True


class ParamsAnchorState(NamedTuple):
    """The anchor parameters theta~ (:func:`ema`, :func:`previous`)."""

    params: Any


class StatisticEmaState(NamedTuple):
    """The biased EMA m of the statistic and the number of updates n (:func:`ema_statistic`)."""

    mean: Any
    count: jax.Array


def _params_init(params: Any, stat: Any) -> ParamsAnchorState:
    """theta~_0 = theta_0."""
    del stat
    return ParamsAnchorState(jax.tree.map(jnp.array, params))


def _params_statistic(state: ParamsAnchorState, stat_at: Callable[[Any], Any], current: Any) -> Any:
    """f(theta~) = stop_gradient(f(stop_gradient(theta~)))."""
    del current
    return jax.lax.stop_gradient(stat_at(jax.lax.stop_gradient(state.params)))


def ema(decay: float) -> Anchor:
    """theta~ <- decay * theta~ + (1 - decay) * theta, decay in [0, 1)."""
    if not 0.0 <= decay < 1.0:
        raise ValueError(f"anchors.ema: decay={decay!r} must be in [0, 1)")

    def update(state: ParamsAnchorState, params: Any, stat: Any) -> ParamsAnchorState:
        del stat
        params = jax.lax.stop_gradient(params)
        return ParamsAnchorState(jax.tree.map(lambda a, p: decay * a + (1.0 - decay) * p, state.params, params))

    return Anchor(_params_init, update, _params_statistic, "ema")


def previous() -> Anchor:
    """theta~ = theta after each update (the previous iterate for the next penalty)."""

    def update(state: ParamsAnchorState, params: Any, stat: Any) -> ParamsAnchorState:
        del state, stat
        return ParamsAnchorState(jax.lax.stop_gradient(params))

    return Anchor(_params_init, update, _params_statistic, "previous")


def ema_statistic(decay: float) -> Anchor:
    """m <- decay * m + (1 - decay) * f(theta), m_0 = 0; f~ = m / (1 - decay^n), and f~ = f(theta) while n = 0."""
    if not 0.0 <= decay < 1.0:
        raise ValueError(f"anchors.ema_statistic: decay={decay!r} must be in [0, 1)")

    def init(params: Any, stat: Any) -> StatisticEmaState:
        del params
        return StatisticEmaState(jax.tree.map(jnp.zeros_like, stat), jnp.zeros((), jnp.int32))

    def update(state: StatisticEmaState, params: Any, stat: Any) -> StatisticEmaState:
        del params
        stat = jax.lax.stop_gradient(stat)
        mean = jax.tree.map(lambda m, s: decay * m + (1.0 - decay) * s, state.mean, stat)
        return StatisticEmaState(mean, state.count + 1)

    def statistic(state: StatisticEmaState, stat_at: Callable[[Any], Any], current: Any) -> Any:
        del stat_at

        def debias(m: jax.Array, c: jax.Array) -> jax.Array:
            dtype = m.dtype if jnp.issubdtype(m.dtype, jnp.floating) else jnp.float32
            scale = 1.0 - jnp.asarray(decay, dtype) ** state.count.astype(dtype)
            return jnp.where(state.count > 0, m / jnp.where(state.count > 0, scale, 1.0), c)

        return jax.lax.stop_gradient(jax.tree.map(debias, state.mean, current))

    return Anchor(init, update, statistic, "ema_statistic", tracks_params=False)
