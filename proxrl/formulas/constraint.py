"""A proximity constraint k * d(sg f(theta~), f(theta)), and the sum of several, written once for JAX and PyTorch.

This is where the proximity term is made: :meth:`Constraint.penalty` returns
``k * d(stop_gradient(f(theta~)), f(policy_fn(theta, *inputs)))``. The fast update (Algorithm 2)
adds it to the algorithm's loss; the exact update (Algorithm 1) minimises it in its inner loop. A
constraint is built from its four parts by a framework's ``constraint`` (:func:`proxrl.proximity.constraint`,
:func:`proxrl.torch.constraint`)::

    con = constraint(statistics.entropy, distances.squared, anchors.ema(0.99), k=0.01)
    state = con.init(params, policy_fn, obs)
    pen, aux = con.penalty(state, params, policy_fn, obs)     # inside the loss
    state = con.update(state, new_params, aux)                # after the optimizer step

``update`` moves the anchor and then k with ``aux.distance``; :meth:`Constraint.update_anchor` and
:meth:`Constraint.update_magnitude` do one each, for loops that move them at different times.
:func:`combine` sums several constraints behind the same interface. What differs by nature between the
frameworks is one function of a :class:`Framework`: how the policy is called at other parameters (the
anchor's theta~: a pytree in JAX, ``torch.func.functional_call`` on a module in PyTorch).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from proxrl.formulas import distances as _distances
from proxrl.formulas import statistics as _statistics
from proxrl.formulas.anchors import Anchor, ParamsAnchorState, StatisticEmaState
from proxrl.formulas.magnitudes import Magnitude, MagnitudeState, as_magnitude
from proxrl.formulas.outputs import PolicyOutput
from proxrl.formulas.xp import Namespace, namespace

__all__ = [
    "Constraint",
    "ConstraintAux",
    "ConstraintSet",
    "ConstraintState",
    "Framework",
    "combine",
    "from_plain",
    "make_constraint",
    "to_plain",
    "tree_mean",
]

PolicyFn = Callable[..., PolicyOutput]


class ConstraintState(NamedTuple):
    """A constraint's state: its anchor's and its magnitude's."""

    anchor: Any
    magnitude: Any

    @property
    def k(self) -> Any:
        """The current magnitude k."""
        return self.magnitude.k


class ConstraintAux(NamedTuple):
    """What :meth:`Constraint.penalty` saw: f(theta), f(theta~), d, k * d and k. ``distance`` is what k's
    update takes (:meth:`Constraint.update`)."""

    statistic: Any
    anchor_statistic: Any
    distance: Any
    penalty: Any
    k: Any


@dataclass(frozen=True)
class Framework:
    """What differs between the frameworks: the array namespace, and ``call_at(params, policy_fn, p, inputs)``,
    the policy's outputs at the parameters ``p`` (the anchor's) instead of ``params``' own."""

    name: str
    namespace: Callable[[], Namespace]
    call_at: Callable[[Any, PolicyFn, Any, tuple], PolicyOutput]


def tree_mean(x: Any) -> Any:
    """The mean over leaves of each leaf's mean (a scalar summary of a statistic for logging), without a gradient."""
    xp = namespace(x)
    leaves = xp.tree_leaves(x)
    return xp.mean(xp.stack([xp.mean(xp.stop_gradient(v)) for v in leaves]))


def to_plain(tree: Any) -> Any:
    """``tree`` with every PolicyOutput as a dict of its set fields (what ``torch.load(weights_only=True)`` reads)."""
    if isinstance(tree, PolicyOutput):
        return {"__policy_output__": {k: to_plain(v) for k, v in tree._asdict().items() if v is not None}}
    if isinstance(tree, dict):
        return {k: to_plain(v) for k, v in tree.items()}
    if isinstance(tree, (tuple, list)):
        return [to_plain(v) for v in tree]
    return tree


def from_plain(tree: Any) -> Any:
    """The inverse of :func:`to_plain` (lists come back as lists)."""
    if isinstance(tree, dict):
        if set(tree) == {"__policy_output__"}:
            return PolicyOutput(**{k: from_plain(v) for k, v in tree["__policy_output__"].items()})
        return {k: from_plain(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [from_plain(v) for v in tree]
    return tree


@dataclass(frozen=True, eq=False)
class Constraint:
    """One proximity constraint: statistic f, distance d, anchor theta~ and magnitude k (static, hashable).

    Build it with a framework's ``constraint``. Its methods are pure functions of their arguments (they
    return new states and never modify their arguments).
    """

    statistic: Callable[[PolicyOutput], Any]
    distance: Callable[[Any, Any], Any]
    anchor: Anchor
    magnitude: Magnitude
    name: str
    framework: Framework

    def init(self, params: Any, policy_fn: PolicyFn, *inputs: Any) -> ConstraintState:
        """The anchor starts at theta_0 (a copy) or an empty statistic EMA; k at its first value."""
        stat = self.framework.namespace().no_grad(lambda: self.statistic(policy_fn(params, *inputs)))
        return ConstraintState(self.anchor.init(params, stat), self.magnitude.init())

    def penalty(
        self, state: ConstraintState, params: Any, policy_fn: PolicyFn, *inputs: Any
    ) -> tuple[Any, ConstraintAux]:
        """k * d(stop_gradient(f(theta~)), f(theta)), f evaluated on ``policy_fn(params, *inputs)``.

        No gradient reaches the anchor or k. Returns the penalty and a :class:`ConstraintAux`.
        """
        xp, call_at = self.framework.namespace(), self.framework.call_at
        f = self.statistic(policy_fn(params, *inputs))
        f_anchor = self.anchor.statistic(
            state.anchor, lambda p: self.statistic(call_at(params, policy_fn, p, inputs)), f
        )
        d = self.distance(f_anchor, f)
        k = xp.like(xp.stop_gradient(state.magnitude.k), d)
        pen = k * d
        return pen, ConstraintAux(f, f_anchor, d, pen, state.magnitude.k)

    def update_anchor(self, state: ConstraintState, params: Any, aux: ConstraintAux) -> ConstraintState:
        """Move the anchor to the new ``params`` (or fold ``aux.statistic`` into the statistic EMA)."""
        return state._replace(anchor=self.anchor.update(state.anchor, params, aux.statistic))

    def update_magnitude(self, state: ConstraintState, distance: Any) -> ConstraintState:
        """Advance k given the mean distance since its last update (the mean of the penalties' ``aux.distance``)."""
        return state._replace(magnitude=self.magnitude.update(state.magnitude, distance))

    def update(self, state: ConstraintState, params: Any, aux: ConstraintAux) -> ConstraintState:
        """:meth:`update_anchor` with ``params``, then :meth:`update_magnitude` with ``aux.distance``."""
        distance = self.framework.namespace().stop_gradient(aux.distance)
        return self.update_magnitude(self.update_anchor(state, params, aux), distance)

    def metrics(self, aux: ConstraintAux, prefix: str = "proximity") -> dict[str, Any]:
        """``{prefix}/{name}/statistic|anchor|distance|penalty|k`` (statistics averaged to scalars; no gradient)."""
        sg = self.framework.namespace().stop_gradient
        p = f"{prefix}/{self.name}"
        return {
            f"{p}/statistic": tree_mean(aux.statistic),
            f"{p}/anchor": tree_mean(aux.anchor_statistic),
            f"{p}/distance": sg(aux.distance),
            f"{p}/penalty": sg(aux.penalty),
            f"{p}/k": sg(aux.k),
        }

    def state_dict(self, state: ConstraintState) -> dict[str, Any]:
        """``state`` as nested dicts of arrays (and strings), e.g. for ``torch.save``."""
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


def make_constraint(
    framework: Framework,
    statistic: Callable[[PolicyOutput], Any] | str,
    distance: Callable[[Any, Any], Any] | str,
    anchor: Anchor,
    k: Any = 0.01,
    name: str | None = None,
) -> Constraint:
    """The constraint k * d(f(theta~), f(theta)) in ``framework`` (see :func:`proxrl.proximity.constraint`)."""
    stat = _statistics.get(statistic) if isinstance(statistic, str) else statistic
    dist = _distances.get(distance) if isinstance(distance, str) else distance
    if not isinstance(anchor, Anchor):
        raise TypeError(
            f"anchor={anchor!r}: pass an Anchor, e.g. anchors.ema(decay), previous(), ema_statistic(decay) or initial()"
        )
    magnitude = as_magnitude(k, framework.namespace())
    default = getattr(stat, "name", None) or getattr(stat, "__name__", "constraint")
    return Constraint(stat, dist, anchor, magnitude, name or default, framework)


@dataclass(frozen=True, eq=False)
class ConstraintSet:
    """Several constraints summed, behind :class:`Constraint`'s interface (state and aux are tuples)."""

    constraints: tuple[Constraint, ...]

    def init(self, params: Any, policy_fn: PolicyFn, *inputs: Any) -> tuple[ConstraintState, ...]:
        """Each constraint's :meth:`Constraint.init`."""
        return tuple(c.init(params, policy_fn, *inputs) for c in self.constraints)

    def penalty(
        self, state: Sequence[ConstraintState], params: Any, policy_fn: PolicyFn, *inputs: Any
    ) -> tuple[Any, tuple[ConstraintAux, ...]]:
        """sum_i k_i * d_i(sg f_i(theta~_i), f_i(theta)) and each constraint's aux."""
        if not self.constraints:
            return namespace(params).zeros((), namespace(params).float32), ()
        xp = self.constraints[0].framework.namespace()
        total = xp.zeros((), xp.float32)
        auxes = []
        for c, s in zip(self.constraints, state, strict=True):
            pen, aux = c.penalty(s, params, policy_fn, *inputs)
            total = xp.like(total, pen) + pen
            auxes.append(aux)
        return total, tuple(auxes)

    def update_anchor(
        self, state: Sequence[ConstraintState], params: Any, aux: Sequence[ConstraintAux]
    ) -> tuple[ConstraintState, ...]:
        """Each constraint's :meth:`Constraint.update_anchor`."""
        return tuple(c.update_anchor(s, params, a) for c, s, a in zip(self.constraints, state, aux, strict=True))

    def update_magnitude(
        self, state: Sequence[ConstraintState], distances: Sequence[Any]
    ) -> tuple[ConstraintState, ...]:
        """Each constraint's :meth:`Constraint.update_magnitude` with its own mean distance."""
        return tuple(c.update_magnitude(s, d) for c, s, d in zip(self.constraints, state, distances, strict=True))

    def update(
        self, state: Sequence[ConstraintState], params: Any, aux: Sequence[ConstraintAux]
    ) -> tuple[ConstraintState, ...]:
        """Each constraint's :meth:`Constraint.update`."""
        return tuple(c.update(s, params, a) for c, s, a in zip(self.constraints, state, aux, strict=True))

    def metrics(self, aux: Sequence[ConstraintAux], prefix: str = "proximity") -> dict[str, Any]:
        """Every constraint's :meth:`Constraint.metrics`."""
        out: dict[str, Any] = {}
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
        named.append(
            c if name == c.name else Constraint(c.statistic, c.distance, c.anchor, c.magnitude, name, c.framework)
        )
    return ConstraintSet(tuple(named))
