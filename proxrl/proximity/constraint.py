"""A proximity constraint k * d(sg f(theta~), f(theta)), and the sum of several, in JAX.

The constraint is written once, for JAX and PyTorch (:mod:`proxrl.formulas.constraint`); here it is
bound to JAX: the parameters are a pytree and the anchor's statistic is ``f(policy_fn(theta~, *inputs))``::

    con = constraint(statistics.entropy, distances.squared, anchors.ema(0.99), k=0.01)
    state = con.init(params, policy_fn, obs)
    pen, aux = con.penalty(state, params, policy_fn, obs)     # inside the loss
    state = con.update(state, new_params, aux)                # after the optimizer step

``update`` moves the anchor and then k; :meth:`Constraint.update_anchor` and
:meth:`Constraint.update_magnitude` do one each, for loops that move them at different times.
:func:`combine` sums several constraints behind the same interface.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from proxrl.formulas.anchors import Anchor
from proxrl.formulas.constraint import (
    Constraint,
    ConstraintAux,
    ConstraintSet,
    ConstraintState,
    Framework,
    combine,
    make_constraint,
    tree_mean,
)
from proxrl.formulas.magnitudes import Magnitude
from proxrl.formulas.outputs import PolicyOutput
from proxrl.formulas.xp import jax_namespace

__all__ = ["Constraint", "ConstraintSet", "ConstraintState", "ConstraintAux", "constraint", "combine", "tree_mean"]

JAX = Framework("jax", jax_namespace, lambda params, policy_fn, p, inputs: policy_fn(p, *inputs))
"""JAX: the policy at the anchor's parameters is ``policy_fn(theta~, *inputs)``."""


def constraint(
    statistic: Callable[[PolicyOutput], Any] | str,
    distance: Callable[[Any, Any], Any] | str,
    anchor: Anchor,
    k: float | Callable[[Any], Any] | Magnitude = 0.01,
    name: str | None = None,
) -> Constraint:
    """The constraint k * d(f(theta~), f(theta)).

    Args:
        statistic: f, a function of a :class:`PolicyOutput` (or a registered name, e.g. ``"entropy"``).
        distance: d(a, b), a pure function (or a registered name, e.g. ``"squared"``).
        anchor: an :class:`~proxrl.proximity.anchors.Anchor` (``anchors.ema(0.99)``, ``anchors.previous()``, ...).
        k: a float, an ``optax.Schedule`` or a :class:`~proxrl.proximity.magnitudes.Magnitude`.
        name: the name in metric keys (default: the statistic's).
    """
    return make_constraint(JAX, statistic, distance, anchor, k, name)
