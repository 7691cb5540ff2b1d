"""The anchor ``initial``: theta~ = theta_0, the parameters the constraint was initialised at, never moved.

With f = a statistic that is the parameters themselves (or close to them, e.g. ``mean_action``) and
d = ``squared`` this is L2-Init's regenerative regularisation (Kumar et al. 2023): a pull back
towards the initialisation that keeps the network plastic. Its whole definition is this file: the
registry entry makes it a choice of ``proxrl train --proximity.anchor initial``, of
:mod:`proxrl.proximity`, :mod:`proxrl.torch` and of ``PCPPO(proximity=dict(anchor="initial"))``.
"""

from __future__ import annotations

from typing import Any

from proxrl.formulas.anchors import Anchor, ParamsAnchorState, params_init, params_statistic, register

__all__ = ["initial"]


@register("initial")
def initial() -> Anchor:
    """theta~ = theta_0 for ever (L2-Init with f = the parameters and d = squared)."""

    def update(state: ParamsAnchorState, params: Any, stat: Any) -> ParamsAnchorState:
        del params, stat
        return state

    return Anchor(params_init, update, params_statistic, "initial")
