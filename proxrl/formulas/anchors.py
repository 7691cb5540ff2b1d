"""Anchors theta~, written once for JAX and PyTorch: ``init``/``update``/``statistic`` with one small state.

* :func:`ema`: theta~ <- decay * theta~ + (1 - decay) * theta (decay 0 equals :func:`previous`).
* :func:`previous`: theta~ = the latest iterate (the point gradient ascent linearises around).
* :func:`ema_statistic`: the anchor is a zero-debiased EMA of the statistic itself,
  m <- decay * m + (1 - decay) * f(theta), f~ = m / (1 - decay^n) (what proximity VI did).
* ``initial`` (:mod:`proxrl.formulas.initial`): theta~ = theta_0, never moved.

An :class:`Anchor` has three functions, none of which modifies its arguments:

* ``init(params, stat) -> state`` (``stat``: the statistic at ``params``, for its shape),
* ``update(state, params, stat) -> state`` after an optimizer step (``params``: the new parameters;
  ``stat``: the statistic the penalty just saw),
* ``statistic(state, stat_at, current) -> f(theta~)``: the anchor's statistic, without a gradient;
  ``stat_at(params)`` evaluates the statistic at other parameters and ``current`` is f(theta).

``params`` is what the framework's constraint holds: a JAX pytree (:mod:`proxrl.proximity`) or an
``nn.Module`` (:mod:`proxrl.torch`; the state then holds ``{name: tensor}``). Each function takes the
array namespace of its arguments (:func:`proxrl.formulas.xp.namespace`): ``xp.snapshot(params)`` is a
copy of the parameters without a gradient, ``xp.params(params)`` the parameters without a gradient,
``xp.tree_map`` maps over them and ``xp.no_grad(fn, x)`` evaluates ``fn(x)`` without a gradient.
:func:`register` adds an anchor to ``proxrl.registry.registry("anchor")``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

from proxrl.formulas.xp import namespace
from proxrl.registry import NoParams, registry

__all__ = [
    "Anchor",
    "DecayParams",
    "ParamsAnchorState",
    "StatisticEmaState",
    "ema",
    "ema_statistic",
    "params_init",
    "params_statistic",
    "previous",
    "register",
]


class Anchor(NamedTuple):
    """An anchor as three functions (see the module docstring); ``tracks_params`` is False for an anchor
    whose state is a statistic, not parameters (:func:`ema_statistic`)."""

    init: Callable[[Any, Any], Any]
    update: Callable[[Any, Any, Any], Any]
    statistic: Callable[[Any, Callable[[Any], Any], Any], Any]
    name: str
    tracks_params: bool = True


class ParamsAnchorState(NamedTuple):
    """The anchor parameters theta~ (:func:`ema`, :func:`previous`, ``initial``)."""

    params: Any


class StatisticEmaState(NamedTuple):
    """The biased EMA m of the statistic and the number of updates n (:func:`ema_statistic`)."""

    mean: Any
    count: Any


def register(name: str, *, params: type = NoParams, tracks_params: bool = True, **info: Any) -> Callable:
    """Decorator: register ``build(**params) -> Anchor`` as the anchor ``name`` of ``registry("anchor")``.

    ``tracks_params``: whether its state is parameters (False for a statistic EMA, which a per-state
    statistic cannot use); ``info`` may hold ``follows_params(params) -> bool``: whether, moved at every
    step, it equals the current parameters (the fast update's penalty then has zero gradient)."""
    return registry("anchor").register(name, params=params, tracks_params=tracks_params, **info)


def params_init(params: Any, stat: Any) -> ParamsAnchorState:
    """theta~_0 = theta_0 (a copy, without a gradient)."""
    del stat
    return ParamsAnchorState(namespace(params).snapshot(params))


def params_statistic(state: ParamsAnchorState, stat_at: Callable[[Any], Any], current: Any) -> Any:
    """f(theta~), evaluated without a gradient reaching theta~ or f(theta~)."""
    return namespace(current, state.params).no_grad(stat_at, state.params)


@dataclass(frozen=True)
class DecayParams:
    """An EMA's decay."""

    decay: float = 0.99
    """EMA decay, in [0, 1) (0: the latest value)."""


def _check_decay(decay: float, who: str) -> None:
    if not 0.0 <= decay < 1.0:
        raise ValueError(f"anchors.{who}: decay={decay!r} must be in [0, 1)")


@register("ema", params=DecayParams, follows_params=lambda p: p.decay == 0)
def ema(decay: float) -> Anchor:
    """theta~ <- decay * theta~ + (1 - decay) * theta, decay in [0, 1)."""
    _check_decay(decay, "ema")

    def update(state: ParamsAnchorState, params: Any, stat: Any) -> ParamsAnchorState:
        del stat
        xp = namespace(params)
        new = xp.params(params)
        return ParamsAnchorState(xp.tree_map(lambda a, p: decay * a + (1.0 - decay) * p, state.params, new))

    return Anchor(params_init, update, params_statistic, "ema")


@register("previous", follows_params=lambda p: True)
def previous() -> Anchor:
    """theta~ = theta after each update (the previous iterate for the next penalty)."""

    def update(state: ParamsAnchorState, params: Any, stat: Any) -> ParamsAnchorState:
        del state, stat
        return ParamsAnchorState(namespace(params).snapshot(params))

    return Anchor(params_init, update, params_statistic, "previous")


@register("ema_statistic", params=DecayParams, tracks_params=False)
def ema_statistic(decay: float) -> Anchor:
    """m <- decay * m + (1 - decay) * f(theta), m_0 = 0; f~ = m / (1 - decay^n), and f~ = f(theta) while n = 0."""
    _check_decay(decay, "ema_statistic")

    def init(params: Any, stat: Any) -> StatisticEmaState:
        del params
        xp = namespace(stat)
        return StatisticEmaState(xp.tree_map(xp.zeros_like, stat), xp.zeros((), xp.int32))

    def update(state: StatisticEmaState, params: Any, stat: Any) -> StatisticEmaState:
        del params
        xp = namespace(stat)
        stat = xp.tree_map(xp.stop_gradient, stat)
        mean = xp.tree_map(lambda m, s: decay * m + (1.0 - decay) * s, state.mean, stat)
        return StatisticEmaState(mean, state.count + 1)

    def statistic(state: StatisticEmaState, stat_at: Callable[[Any], Any], current: Any) -> Any:
        del stat_at
        xp = namespace(current)

        def debias(m: Any, c: Any) -> Any:
            dtype = m.dtype if xp.is_floating(m) else xp.float32
            count = xp.like(state.count, m)  # on the statistic's device (PyTorch)
            scale = 1.0 - xp.like(xp.asarray(decay, dtype), m) ** xp.astype(count, dtype)
            return xp.where(count > 0, m / xp.where(count > 0, scale, 1.0), c)

        return xp.tree_map(xp.stop_gradient, xp.tree_map(debias, state.mean, current))

    return Anchor(init, update, statistic, "ema_statistic", tracks_params=False)
