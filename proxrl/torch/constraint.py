"""A proximity constraint k * d(sg f(theta~), f(theta)) in PyTorch, and the sum of several.

The constraint is written once, for JAX and PyTorch (:mod:`proxrl.formulas.constraint`); here it is
bound to PyTorch, with an ``nn.Module`` for the parameters::

    con = constraint(statistics.entropy, distances.squared, anchors.ema(0.99), k=0.01)
    state = con.init(module, policy_fn, obs)
    pen, aux = con.penalty(state, module, policy_fn, obs)     # add pen to the loss, then backward
    optimizer.step()
    state = con.update(state, module, aux)                    # after the optimizer step

``policy_fn(module, *inputs) -> PolicyOutput``. The anchor's statistic f(theta~) is computed with
``torch.func.functional_call`` on the anchor's parameters ``{name: tensor}`` (:func:`functional_policy`,
what differs by nature from JAX), under ``no_grad``: no gradient reaches theta~ or k. A state is
NamedTuples of tensors; :meth:`Constraint.state_dict` and :meth:`Constraint.load_state_dict` turn it into
nested dicts of tensors and back (what ``torch.save``/``torch.load(weights_only=True)`` carry, e.g. in a
Stable-Baselines3 model file).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import nn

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
from proxrl.formulas.xp import torch_namespace

__all__ = [
    "Constraint",
    "ConstraintSet",
    "ConstraintState",
    "ConstraintAux",
    "constraint",
    "combine",
    "tree_mean",
    "functional_policy",
]

PolicyFn = Callable[..., PolicyOutput]


class _Bound(nn.Module):
    """``policy_fn(inner, *inputs)`` as a module's forward, so ``functional_call`` can swap the parameters."""

    def __init__(self, inner: nn.Module, policy_fn: PolicyFn) -> None:
        super().__init__()
        self.inner = inner
        self.policy_fn = policy_fn

    def forward(self, *inputs: Any) -> PolicyOutput:
        return self.policy_fn(self.inner, *inputs)


def functional_policy(module: nn.Module, policy_fn: PolicyFn, params: dict[str, torch.Tensor], *inputs: Any) -> Any:
    """``policy_fn(module, *inputs)`` with the module's parameters replaced by ``params`` (``{name: tensor}``).

    ``torch.func.functional_call`` on a wrapper whose forward is ``policy_fn``: any method of the module
    may be called inside ``policy_fn``; the module itself is left unchanged.
    """
    bound = _Bound(module, policy_fn)
    return torch.func.functional_call(bound, {f"inner.{n}": t for n, t in params.items()}, inputs)


TORCH = Framework(
    "torch", torch_namespace, lambda module, policy_fn, p, inputs: functional_policy(module, policy_fn, p, *inputs)
)
"""PyTorch: the policy at the anchor's parameters is :func:`functional_policy`."""


def constraint(
    statistic: Callable[[PolicyOutput], Any] | str,
    distance: Callable[[Any, Any], torch.Tensor] | str,
    anchor: Anchor,
    k: float | Callable[[torch.Tensor], Any] | Magnitude = 0.01,
    name: str | None = None,
) -> Constraint:
    """The constraint k * d(f(theta~), f(theta)).

    Args:
        statistic: f, a function of a :class:`PolicyOutput` (or a registered name, e.g. ``"entropy"``).
        distance: d(a, b) (or a registered name, e.g. ``"squared"``).
        anchor: ``anchors.ema(0.99)``, ``anchors.previous()``, ``anchors.ema_statistic(decay)``, ``anchors.initial()``.
        k: a float, a ``count -> k`` function or a :class:`~proxrl.torch.magnitudes.Magnitude`.
        name: the name in metric keys (default: the statistic's).
    """
    return make_constraint(TORCH, statistic, distance, anchor, k, name)
