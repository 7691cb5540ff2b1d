"""A proximity constraint k * d(sg f(theta~), f(theta)), and the sum of several.

This is where the proximity term is made: :meth:`Constraint.penalty` returns
``k * d(stop_gradient(f(theta~)), f(policy_fn(theta, *inputs)))``. The fast update (Algorithm 2)
adds it to the algorithm's loss; the exact update (Algorithm 1, :func:`proxrl.proximity.exact`)
minimises it in its inner loop. A constraint is built from its four parts::

    con = constraint(statistics.entropy, distances.squared, anchors.ema(0.99), k=0.01)
    state = con.init(params, policy_fn, obs)
    pen, aux = con.penalty(state, params, policy_fn, obs)     # inside the loss
    state = con.update(state, new_params, aux)                # after the optimizer step

``update`` moves the anchor and then k; :meth:`Constraint.update_anchor` and
:meth:`Constraint.update_magnitude` do one each, for loops that move them at different times.
:func:`combine` sums several constraints behind the same interface.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from proxrl.proximity import distances as _distances
from proxrl.proximity import statistics as _statistics
from proxrl.proximity.anchors import Anchor
from proxrl.proximity.magnitudes import Magnitude, as_magnitude
from proxrl.proximity.outputs import PolicyOutput

__all__ = ["Constraint", "ConstraintSet", "ConstraintState", "ConstraintAux", "constraint", "combine", "tree_mean"]

PolicyFn = Callable[..., PolicyOutput]


class ConstraintState(NamedTuple):
    """A constraint's state: its anchor's and its magnitude's."""

    anchor: Any
    magnitude: Any

    @property
    def k(self) -> jax.Array:
        """The current magnitude k."""
        return self.magnitude.k


class ConstraintAux(NamedTuple):
    """What :meth:`Constraint.penalty` saw: f(theta), f(theta~), d, k * d and k."""

    statistic: Any
    anchor_statistic: Any
    distance: jax.Array
    penalty: jax.Array
    k: jax.Array


def tree_mean(x: Any) -> jax.Array:
    """The mean over leaves of each leaf's mean (a scalar summary of a statistic for logging)."""
    leaves = jax.tree.leaves(x)
    return jnp.mean(jnp.stack([jnp.mean(v) for v in leaves]))


def _statistic_fn(statistic: Callable | str) -> Callable[[PolicyOutput], Any]:
    return _statistics.get(statistic) if isinstance(statistic, str) else statistic


def _distance_fn(distance: Callable | str) -> Callable[[Any, Any], jax.Array]:
    return _distances.get(distance) if isinstance(distance, str) else distance


def _default_name(statistic: Callable) -> str:
    return getattr(statistic, "name", None) or getattr(statistic, "__name__", "constraint")


@dataclass(frozen=True, eq=False)
class Constraint:
    """One proximity constraint: statistic f, distance d, anchor theta~ and magnitude k (static, hashable).

    Build it with :func:`constraint`. Its methods are pure functions of their arguments.
    """

    statistic: Callable[[PolicyOutput], Any]
    distance: Callable[[Any, Any], jax.Array]
    anchor: Anchor
    magnitude: Magnitude
    name: str

    def init(self, params: Any, policy_fn: PolicyFn, *inputs: Any) -> ConstraintState:
        """The anchor starts at theta_0 (or an empty statistic EMA); k at its first value."""
        stat = self.statistic(policy_fn(params, *inputs))
        return ConstraintState(self.anchor.init(params, stat), self.magnitude.init())

    def penalty(
        self, state: ConstraintState, params: Any, policy_fn: PolicyFn, *inputs: Any
    ) -> tuple[jax.Array, ConstraintAux]:
        """k * d(stop_gradient(f(theta~)), f(theta)), f evaluated on ``policy_fn(params, *inputs)``.

        No gradient reaches the anchor or k. Returns the penalty and a :class:`ConstraintAux`.
        """
        f = self.statistic(policy_fn(params, *inputs))
        f_anchor = self.anchor.statistic(state.anchor, lambda p: self.statistic(policy_fn(p, *inputs)), f)
        d = self.distance(f_anchor, f)
        k = jax.lax.stop_gradient(state.magnitude.k)
        pen = k * d
        return pen, ConstraintAux(f, f_anchor, d, pen, state.magnitude.k)

    def update_anchor(self, state: ConstraintState, params: Any, aux: ConstraintAux) -> ConstraintState:
        """Move the anchor to the new ``params`` (or fold ``aux.statistic`` into the statistic EMA)."""
        return state._replace(anchor=self.anchor.update(state.anchor, params, aux.statistic))

    def update_magnitude(self, state: ConstraintState, distance: jax.Array) -> ConstraintState:
        """Advance k given the mean distance since its last update."""
        return state._replace(magnitude=self.magnitude.update(state.magnitude, distance))

    def update(self, state: ConstraintState, params: Any, aux: ConstraintAux) -> ConstraintState:
        """:meth:`update_anchor` with ``params``, then :meth:`update_magnitude` with ``aux.distance``."""
        return self.update_magnitude(self.update_anchor(state, params, aux), aux.distance)

    def metrics(self, aux: ConstraintAux, prefix: str = "proximity") -> dict[str, jax.Array]:
        """``{prefix}/{name}/statistic|anchor|distance|penalty|k`` (statistics averaged to scalars)."""
        p = f"{prefix}/{self.name}"
        return {
            f"{p}/statistic": tree_mean(aux.statistic),
            f"{p}/anchor": tree_mean(aux.anchor_statistic),
            f"{p}/distance": aux.distance,
            f"{p}/penalty": aux.penalty,
            f"{p}/k": aux.k,
        }


def constraint(
    statistic: Callable[[PolicyOutput], Any] | str,
    distance: Callable[[Any, Any], jax.Array] | str,
    anchor: Anchor,
    k: float | Callable[[jax.Array], Any] | Magnitude = 0.01,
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
    stat = _statistic_fn(statistic)
    if not isinstance(anchor, Anchor):
        raise TypeError(
            f"anchor={anchor!r}: pass proxrl.proximity.anchors.ema(decay), previous() or ema_statistic(decay)"
        )
    return Constraint(stat, _distance_fn(distance), anchor, as_magnitude(k), name or _default_name(stat))


@dataclass(frozen=True, eq=False)
class ConstraintSet:
    """Several constraints summed, behind :class:`Constraint`'s interface (state and aux are tuples)."""

    constraints: tuple[Constraint, ...]

    def init(self, params: Any, policy_fn: PolicyFn, *inputs: Any) -> tuple[ConstraintState, ...]:
        """Each constraint's :meth:`Constraint.init`."""
        return tuple(c.init(params, policy_fn, *inputs) for c in self.constraints)

    def penalty(
        self, state: Sequence[ConstraintState], params: Any, policy_fn: PolicyFn, *inputs: Any
    ) -> tuple[jax.Array, tuple[ConstraintAux, ...]]:
        """sum_i k_i * d_i(sg f_i(theta~_i), f_i(theta)) and each constraint's aux."""
        total = jnp.zeros((), jnp.float32)
        auxes = []
        for c, s in zip(self.constraints, state, strict=True):
            pen, aux = c.penalty(s, params, policy_fn, *inputs)
            total = total + pen
            auxes.append(aux)
        return total, tuple(auxes)

    def update_anchor(
        self, state: Sequence[ConstraintState], params: Any, aux: Sequence[ConstraintAux]
    ) -> tuple[ConstraintState, ...]:
        """Each constraint's :meth:`Constraint.update_anchor`."""
        return tuple(c.update_anchor(s, params, a) for c, s, a in zip(self.constraints, state, aux, strict=True))

    def update_magnitude(
        self, state: Sequence[ConstraintState], distances: Sequence[jax.Array]
    ) -> tuple[ConstraintState, ...]:
        """Each constraint's :meth:`Constraint.update_magnitude` with its own mean distance."""
        return tuple(c.update_magnitude(s, d) for c, s, d in zip(self.constraints, state, distances, strict=True))

    def update(
        self, state: Sequence[ConstraintState], params: Any, aux: Sequence[ConstraintAux]
    ) -> tuple[ConstraintState, ...]:
        """Each constraint's :meth:`Constraint.update`."""
        return tuple(c.update(s, params, a) for c, s, a in zip(self.constraints, state, aux, strict=True))

    def metrics(self, aux: Sequence[ConstraintAux], prefix: str = "proximity") -> dict[str, jax.Array]:
        """Every constraint's :meth:`Constraint.metrics`."""
        out: dict[str, jax.Array] = {}
        for c, a in zip(self.constraints, aux, strict=True):
            out |= c.metrics(a, prefix)
        return out


def combine(*constraints: Constraint) -> ConstraintSet:
    """The sum of ``constraints``; names repeated among them get ``_1``, ``_2``, ... suffixes."""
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
