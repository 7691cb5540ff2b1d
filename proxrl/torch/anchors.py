"""Anchors theta~ in PyTorch: ``init``/``update``/``statistic`` triples with one small state each.

The same anchors as :mod:`proxrl.proximity.anchors`; parameters are an ``nn.Module``'s, held as a
detached copy ``{name: tensor}`` of its ``named_parameters()``:

* :func:`ema`: theta~ <- decay * theta~ + (1 - decay) * theta (decay 0 equals :func:`previous`).
* :func:`previous`: theta~ = the latest iterate.
* :func:`ema_statistic`: the anchor is a zero-debiased EMA of the statistic itself,
  m <- decay * m + (1 - decay) * f(theta), f~ = m / (1 - decay^n).

An :class:`Anchor` has three functions, none of which modifies its arguments:

* ``init(module, stat) -> state`` (``stat``: the statistic at the module's parameters, for its shape),
* ``update(state, module, stat) -> state`` after an optimizer step,
* ``statistic(state, stat_at, current) -> f(theta~)``, detached; ``stat_at(params)`` evaluates the
  statistic at the parameters ``{name: tensor}`` (``torch.func.functional_call``), ``current`` is f(theta).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import torch
from torch import nn

from proxrl.torch._tree import tree_map

__all__ = ["Anchor", "ParamsAnchorState", "StatisticEmaState", "ema", "previous", "ema_statistic", "module_params"]


class Anchor(NamedTuple):
    """An anchor as three functions (see the module docstring); ``tracks_params`` is False for
    :func:`ema_statistic`, whose state is a statistic, not parameters."""

    init: Callable[[Any, Any], Any]
    update: Callable[[Any, Any, Any], Any]
    statistic: Callable[[Any, Callable[[Any], Any], Any], Any]
    name: str
    tracks_params: bool = True


class ParamsAnchorState(NamedTuple):
    """The anchor parameters theta~ as ``{parameter name: detached tensor}`` (:func:`ema`, :func:`previous`)."""

    params: dict[str, torch.Tensor]


class StatisticEmaState(NamedTuple):
    """The biased EMA m of the statistic and the number of updates n (:func:`ema_statistic`)."""

    mean: Any
    count: torch.Tensor


def module_params(module: nn.Module | dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A detached copy ``{name: tensor}`` of ``module.named_parameters()`` (a dict is copied as is)."""
    items = module.items() if isinstance(module, dict) else module.named_parameters()
    return {name: p.detach().clone() for name, p in items}


def _params_init(module: nn.Module, stat: Any) -> ParamsAnchorState:
    """theta~_0 = theta_0."""
    del stat
    return ParamsAnchorState(module_params(module))


def _params_statistic(state: ParamsAnchorState, stat_at: Callable[[Any], Any], current: Any) -> Any:
    """f(theta~), evaluated without a graph (no gradient reaches theta~)."""
    del current
    with torch.no_grad():
        return tree_map(torch.Tensor.detach, stat_at(state.params))


def ema(decay: float) -> Anchor:
    """theta~ <- decay * theta~ + (1 - decay) * theta, decay in [0, 1)."""
    if not 0.0 <= decay < 1.0:
        raise ValueError(f"anchors.ema: decay={decay!r} must be in [0, 1)")

    def update(state: ParamsAnchorState, module: nn.Module, stat: Any) -> ParamsAnchorState:
        del stat
        with torch.no_grad():
            new = dict(module.named_parameters()) if isinstance(module, nn.Module) else module
            return ParamsAnchorState({n: decay * a + (1.0 - decay) * new[n].detach() for n, a in state.params.items()})

    return Anchor(_params_init, update, _params_statistic, "ema")


def previous() -> Anchor:
    """theta~ = theta after each update (the previous iterate for the next penalty)."""

    def update(state: ParamsAnchorState, module: nn.Module, stat: Any) -> ParamsAnchorState:
        del state, stat
        return ParamsAnchorState(module_params(module))

    return Anchor(_params_init, update, _params_statistic, "previous")


def ema_statistic(decay: float) -> Anchor:
    """m <- decay * m + (1 - decay) * f(theta), m_0 = 0; f~ = m / (1 - decay^n), and f~ = f(theta) while n = 0."""
    if not 0.0 <= decay < 1.0:
        raise ValueError(f"anchors.ema_statistic: decay={decay!r} must be in [0, 1)")

    def init(module: nn.Module, stat: Any) -> StatisticEmaState:
        del module
        return StatisticEmaState(
            tree_map(lambda s: torch.zeros_like(s.detach()), stat), torch.zeros((), dtype=torch.int32)
        )

    def update(state: StatisticEmaState, module: nn.Module, stat: Any) -> StatisticEmaState:
        del module
        mean = tree_map(lambda m, s: decay * m + (1.0 - decay) * s.detach(), state.mean, stat)
        return StatisticEmaState(mean, state.count + 1)

    def statistic(state: StatisticEmaState, stat_at: Callable[[Any], Any], current: Any) -> Any:
        del stat_at
        n = int(state.count)
        if n == 0:
            return tree_map(torch.Tensor.detach, current)

        def debias(m: torch.Tensor) -> torch.Tensor:
            # the debiasing factor in the statistic's own dtype, as the JAX core computes it
            dtype = m.dtype if m.is_floating_point() else torch.float32
            scale = 1.0 - torch.tensor(decay, dtype=dtype) ** torch.tensor(float(n), dtype=dtype)
            return (m / scale.to(m.device)).detach()

        return tree_map(debias, state.mean)

    return Anchor(init, update, statistic, "ema_statistic", tracks_params=False)
