"""Anchors theta~: state with ``init`` and ``update``, never a trained parameter.

* ``previous``: theta~ = the latest iterate (the point gradient ascent linearises around).
* ``ema``: theta~ <- decay * theta~ + (1 - decay) * theta (decay 0 equals ``previous``).
* ``ema_statistic``: the anchor is a zero-debiased EMA of the statistic itself,
  m <- decay * m + (1 - decay) * f(theta), f~ = m / (1 - decay^n) (what proximity VI did).

The anchor value used in the penalty is always wrapped in ``stop_gradient``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["AnchorState", "anchor_init", "anchor_update", "debiased_statistic"]


class AnchorState(NamedTuple):
    """``params``: anchor parameters (``previous``/``ema``) or ``None``; ``stat``: biased EMA of f
    (``ema_statistic``) or ``None``; ``count``: number of updates so far."""

    params: Any
    stat: Any
    count: jax.Array


def anchor_init(kind: str, params: Any, stat: Any) -> AnchorState:
    """theta~_0 = theta_0 (parameter anchors) or m_0 = 0 (statistic EMA)."""
    count = jnp.zeros((), jnp.int32)
    if kind == "ema_statistic":
        return AnchorState(None, jax.tree.map(jnp.zeros_like, stat), count)
    return AnchorState(jax.tree.map(jnp.array, params), None, count)


def anchor_update(kind: str, decay: float, state: AnchorState, params: Any, stat: Any) -> AnchorState:
    """One anchor update after a gradient step, with the new ``params`` and the statistic ``stat``."""
    count = state.count + 1
    params = jax.lax.stop_gradient(params)
    if kind == "previous":
        return AnchorState(params, None, count)
    if kind == "ema":
        new = jax.tree.map(lambda a, p: decay * a + (1.0 - decay) * p, state.params, params)
        return AnchorState(new, None, count)
    if kind == "ema_statistic":
        stat = jax.lax.stop_gradient(stat)
        new = jax.tree.map(lambda m, s: decay * m + (1.0 - decay) * s, state.stat, stat)
        return AnchorState(None, new, count)
    raise ValueError(f"unknown anchor {kind!r}")


def debiased_statistic(decay: float, state: AnchorState, current: Any) -> Any:
    """f~ = m / (1 - decay^n); before any update (n = 0) the current statistic itself."""
    n = state.count.astype(jnp.float32)
    scale = 1.0 - jnp.asarray(decay, jnp.float32) ** n
    value = jax.tree.map(
        lambda m, c: jnp.where(state.count > 0, m / jnp.where(state.count > 0, scale, 1.0), c),
        state.stat,
        current,
    )
    return jax.lax.stop_gradient(value)
