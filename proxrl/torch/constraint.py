"""A proximity constraint k * d(sg f(theta~), f(theta)) in PyTorch, and the sum of several.

The same interface as :mod:`proxrl.proximity.constraint`, with an ``nn.Module`` for the parameters::

    con = constraint(statistics.entropy, distances.squared, anchors.ema(0.99), k=0.01)
    state = con.init(module, policy_fn, obs)
    pen, aux = con.penalty(state, module, policy_fn, obs)     # add pen to the loss, then backward
    optimizer.step()
    state = con.update(state, module, aux)                    # after the optimizer step

``policy_fn(module, *inputs) -> PolicyOutput``. The anchor's statistic f(theta~) is computed with
``torch.func.functional_call`` on the anchor's parameters ``{name: tensor}``, under ``no_grad``: no
gradient reaches theta~ or k. A state is NamedTuples of tensors; :meth:`Constraint.state_dict` and
:meth:`Constraint.load_state_dict` turn it into nested dicts of tensors and back (what
``torch.save``/``torch.load(weights_only=True)`` carry, e.g. in a Stable-Baselines3 model file).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import torch
from torch import nn

from proxrl.torch import distances as _distances
from proxrl.torch import statistics as _statistics
from proxrl.torch._tree import from_plain, to_plain, tree_leaves
from proxrl.torch.anchors import Anchor, ParamsAnchorState, StatisticEmaState
from proxrl.torch.magnitudes import Magnitude, MagnitudeState, as_magnitude
from proxrl.torch.outputs import PolicyOutput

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


class ConstraintState(NamedTuple):
    """A constraint's state: its anchor's and its magnitude's."""

    anchor: Any
    magnitude: MagnitudeState

    @property
    def k(self) -> torch.Tensor:
        """The current magnitude k."""
        return self.magnitude.k


class ConstraintAux(NamedTuple):
    """What :meth:`Constraint.penalty` saw: f(theta), f(theta~), d, k * d and k."""

    statistic: Any
    anchor_statistic: Any
    distance: torch.Tensor
    penalty: torch.Tensor
    k: torch.Tensor


def tree_mean(x: Any) -> torch.Tensor:
    """The mean over leaves of each leaf's mean (a scalar summary of a statistic for logging), detached."""
    leaves = tree_leaves(x)
    return torch.stack([torch.mean(v.detach()) for v in leaves]).mean()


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


def _statistic_fn(statistic: Callable | str) -> Callable[[PolicyOutput], Any]:
    return _statistics.get(statistic) if isinstance(statistic, str) else statistic


def _distance_fn(distance: Callable | str) -> Callable[[Any, Any], torch.Tensor]:
    return _distances.get(distance) if isinstance(distance, str) else distance


def _default_name(statistic: Callable) -> str:
    return getattr(statistic, "name", None) or getattr(statistic, "__name__", "constraint")


@dataclass(frozen=True, eq=False)
class Constraint:
    """One proximity constraint: statistic f, distance d, anchor theta~ and magnitude k. Build it with
    :func:`constraint`; its methods never modify their arguments (they return new states)."""

    statistic: Callable[[PolicyOutput], Any]
    distance: Callable[[Any, Any], torch.Tensor]
    anchor: Anchor
    magnitude: Magnitude
    name: str

    def init(self, module: nn.Module, policy_fn: PolicyFn, *inputs: Any) -> ConstraintState:
        """The anchor starts at theta_0 (a copy of the module's parameters) or an empty statistic EMA; k at k_0."""
        with torch.no_grad():
            stat = self.statistic(policy_fn(module, *inputs))
        return ConstraintState(self.anchor.init(module, stat), self.magnitude.init())

    def penalty(
        self, state: ConstraintState, module: nn.Module, policy_fn: PolicyFn, *inputs: Any
    ) -> tuple[torch.Tensor, ConstraintAux]:
        """k * d(sg f(theta~), f(theta)) with f on ``policy_fn(module, *inputs)``; gradient only through f(theta)."""
        f = self.statistic(policy_fn(module, *inputs))
        f_anchor = self.anchor.statistic(
            state.anchor, lambda p: self.statistic(functional_policy(module, policy_fn, p, *inputs)), f
        )
        d = self.distance(f_anchor, f)
        k = state.magnitude.k.detach().to(d.device)
        pen = k * d
        return pen, ConstraintAux(f, f_anchor, d, pen, state.magnitude.k)

    def update_anchor(self, state: ConstraintState, module: nn.Module, aux: ConstraintAux) -> ConstraintState:
        """Move the anchor to the module's new parameters (or fold ``aux.statistic`` into the statistic EMA)."""
        return state._replace(anchor=self.anchor.update(state.anchor, module, aux.statistic))

    def update_magnitude(self, state: ConstraintState, distance: Any) -> ConstraintState:
        """Advance k given the mean distance since its last update."""
        return state._replace(magnitude=self.magnitude.update(state.magnitude, distance))

    def update(self, state: ConstraintState, module: nn.Module, aux: ConstraintAux) -> ConstraintState:
        """:meth:`update_anchor` with ``module``, then :meth:`update_magnitude` with ``aux.distance``."""
        return self.update_magnitude(self.update_anchor(state, module, aux), aux.distance.detach())

    def metrics(self, aux: ConstraintAux, prefix: str = "proximity") -> dict[str, torch.Tensor]:
        """``{prefix}/{name}/statistic|anchor|distance|penalty|k`` (statistics averaged to scalars, detached)."""
        p = f"{prefix}/{self.name}"
        return {
            f"{p}/statistic": tree_mean(aux.statistic),
            f"{p}/anchor": tree_mean(aux.anchor_statistic),
            f"{p}/distance": aux.distance.detach(),
            f"{p}/penalty": aux.penalty.detach(),
            f"{p}/k": aux.k.detach(),
        }

    def state_dict(self, state: ConstraintState) -> dict[str, Any]:
        """``state`` as nested dicts of tensors (and strings), for ``torch.save``."""
        a = state.anchor
        if isinstance(a, ParamsAnchorState):
            anchor = {"type": "params", "params": dict(a.params)}
        elif isinstance(a, StatisticEmaState):
            anchor = {"type": "statistic_ema", "mean": to_plain(a.mean), "count": a.count}
        else:
            anchor = {"type": "other", "value": to_plain(a)}
        return {"anchor": anchor, "magnitude": {"k": state.magnitude.k, "count": state.magnitude.count}}

    def load_state_dict(self, d: dict[str, Any]) -> ConstraintState:
        """The :class:`ConstraintState` that :meth:`state_dict` wrote."""
        a = d["anchor"]
        if a["type"] == "params":
            anchor: Any = ParamsAnchorState(dict(a["params"]))
        elif a["type"] == "statistic_ema":
            anchor = StatisticEmaState(from_plain(a["mean"]), a["count"])
        else:
            anchor = from_plain(a["value"])
        return ConstraintState(anchor, MagnitudeState(d["magnitude"]["k"], d["magnitude"]["count"]))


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
        anchor: ``anchors.ema(0.99)``, ``anchors.previous()`` or ``anchors.ema_statistic(decay)``.
        k: a float, a ``count -> k`` function or a :class:`~proxrl.torch.magnitudes.Magnitude`.
        name: the name in metric keys (default: the statistic's).
    """
    stat = _statistic_fn(statistic)
    if not isinstance(anchor, Anchor):
        raise TypeError(f"anchor={anchor!r}: pass proxrl.torch.anchors.ema(decay), previous() or ema_statistic(decay)")
    return Constraint(stat, _distance_fn(distance), anchor, as_magnitude(k), name or _default_name(stat))


@dataclass(frozen=True, eq=False)
class ConstraintSet:
    """Several constraints summed, behind :class:`Constraint`'s interface (state and aux are tuples)."""

    constraints: tuple[Constraint, ...]

    def init(self, module: nn.Module, policy_fn: PolicyFn, *inputs: Any) -> tuple[ConstraintState, ...]:
        """Each constraint's :meth:`Constraint.init`."""
        return tuple(c.init(module, policy_fn, *inputs) for c in self.constraints)

    def penalty(
        self, state: Sequence[ConstraintState], module: nn.Module, policy_fn: PolicyFn, *inputs: Any
    ) -> tuple[torch.Tensor, tuple[ConstraintAux, ...]]:
        """sum_i k_i * d_i(sg f_i(theta~_i), f_i(theta)) and each constraint's aux."""
        total: torch.Tensor | None = None
        auxes = []
        for c, s in zip(self.constraints, state, strict=True):
            pen, aux = c.penalty(s, module, policy_fn, *inputs)
            total = pen if total is None else total + pen
            auxes.append(aux)
        return (total if total is not None else torch.zeros(())), tuple(auxes)

    def update_anchor(
        self, state: Sequence[ConstraintState], module: nn.Module, aux: Sequence[ConstraintAux]
    ) -> tuple[ConstraintState, ...]:
        """Each constraint's :meth:`Constraint.update_anchor`."""
        return tuple(c.update_anchor(s, module, a) for c, s, a in zip(self.constraints, state, aux, strict=True))

    def update_magnitude(
        self, state: Sequence[ConstraintState], distances: Sequence[Any]
    ) -> tuple[ConstraintState, ...]:
        """Each constraint's :meth:`Constraint.update_magnitude` with its own mean distance."""
        return tuple(c.update_magnitude(s, d) for c, s, d in zip(self.constraints, state, distances, strict=True))

    def update(
        self, state: Sequence[ConstraintState], module: nn.Module, aux: Sequence[ConstraintAux]
    ) -> tuple[ConstraintState, ...]:
        """Each constraint's :meth:`Constraint.update`."""
        return tuple(c.update(s, module, a) for c, s, a in zip(self.constraints, state, aux, strict=True))

    def metrics(self, aux: Sequence[ConstraintAux], prefix: str = "proximity") -> dict[str, torch.Tensor]:
        """Every constraint's :meth:`Constraint.metrics`."""
        out: dict[str, torch.Tensor] = {}
        for c, a in zip(self.constraints, aux, strict=True):
            out |= c.metrics(a, prefix)
        return out

    def state_dict(self, state: Sequence[ConstraintState]) -> dict[str, Any]:
        """``{constraint name: Constraint.state_dict}``."""
        return {c.name: c.state_dict(s) for c, s in zip(self.constraints, state, strict=True)}

    def load_state_dict(self, d: dict[str, Any]) -> tuple[ConstraintState, ...]:
        """The states :meth:`state_dict` wrote."""
        return tuple(c.load_state_dict(d[c.name]) for c in self.constraints)


def combine(*constraints: Constraint) -> ConstraintSet:
    """The sum of ``constraints``; a name already taken gets the first free ``_1``, ``_2``, ... suffix, so all
    names (and metric keys) are unique, also when a given name looks like a suffixed one."""
    taken: set[str] = set()
    named = []
    for c in constraints:
        if isinstance(c, ConstraintSet):
            raise TypeError("combine takes Constraint objects; pass a ConstraintSet's .constraints unpacked")
        name, n = c.name, 0
        while name in taken:
            n += 1
            name = f"{c.name}_{n}"
        taken.add(name)
        named.append(c if name == c.name else Constraint(c.statistic, c.distance, c.anchor, c.magnitude, name))
    return ConstraintSet(tuple(named))
