"""Anchors theta~: the registered ones of :mod:`proxrl.formulas.anchors` (written once for JAX and
PyTorch; the same functions as :mod:`proxrl.torch.anchors`).

* :func:`ema`: theta~ <- decay * theta~ + (1 - decay) * theta (decay 0 equals :func:`previous`).
* :func:`previous`: theta~ = the latest iterate.
* :func:`ema_statistic`: a zero-debiased EMA of the statistic itself.
* :func:`initial`: theta~ = theta_0, never moved (L2-Init with f = the parameters and d = squared).

An :class:`Anchor` is ``init(params, stat)``, ``update(state, params, stat)`` and
``statistic(state, stat_at, current)``; :func:`register` adds one to ``proxrl.registry.registry("anchor")``.
"""

from proxrl.formulas.anchors import (
    Anchor,
    ParamsAnchorState,
    StatisticEmaState,
    ema,
    ema_statistic,
    previous,
    register,
)
from proxrl.registry import registry

__all__ = [
    "Anchor",
    "ParamsAnchorState",
    "StatisticEmaState",
    "ema",
    "ema_statistic",
    "previous",
    "register",
]


def __getattr__(name: str):  # an anchor registered later (a built-in file, a plugin): px.anchors.<name>(...)
    if name in registry("anchor"):
        return registry("anchor")[name].build
    raise AttributeError(name)
