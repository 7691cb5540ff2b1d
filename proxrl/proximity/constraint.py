"""A proximity constraint k * d(f(theta~), f(theta)) and the sum of several.

This is where the proximity term enters the loss: :func:`proximity_penalty` returns
``sum_i k_i * d_i(stop_gradient(f_i(theta~_i)), f_i(theta))``, which the fast update adds to the
algorithm's loss (Algorithm 2) and the exact update minimises in its inner loop (Algorithm 1).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from proxrl.config import ConfigError, ConstraintConfig, validate_constraint
from proxrl.proximity import distances, statistics
from proxrl.proximity.anchors import AnchorState, anchor_init, anchor_update, debiased_statistic
from proxrl.proximity.magnitudes import magnitude_update

__all__ = [
    "Constraint",
    "ConstraintState",
    "build_constraints",
    "init_constraint_states",
    "proximity_penalty",
    "advance_anchors",
    "advance_magnitudes",
]


@dataclass(frozen=True)
class Constraint:
    """Static description of one constraint (hashable, closed over by jit)."""

    name: str
    statistic: statistics.Statistic
    distance: Callable[[Any, Any], jax.Array]
    cfg: ConstraintConfig

    def __hash__(self) -> int:
        return hash(self.name)


class ConstraintState(NamedTuple):
    """Dynamic state of one constraint: its anchor and its current magnitude k."""

    anchor: AnchorState
    k: jax.Array


def build_constraints(configs: Sequence[ConstraintConfig], model: Any) -> tuple[Constraint, ...]:
    """Validate ``configs`` against ``model`` and build the constraints; names are the statistics'.

    A constraint whose k is 0 for ever (k = 0 and any schedule but a linear one to k_final > 0)
    is inactive and left out (so that k = 0 is
    the plain algorithm bit for bit: even an unused penalty changes how XLA compiles the update).
    """
    out = []
    seen: dict[str, int] = {}
    for i, c in enumerate(configs):
        prefix = "proximity" if i == 0 else f"extra_constraints[{i - 1}]"
        validate_constraint(c, prefix)
        stat = statistics.REGISTRY[c.statistic]
        if stat.needs_gaussian and getattr(model, "kind", "gaussian") != "gaussian":
            raise ConfigError(
                f"{prefix}.statistic",
                c.statistic,
                f"is defined only for Gaussian policies; this policy is {model.kind} "
                "(use entropy, distribution or value)",
            )
        if c.k == 0 and (c.magnitude != "linear" or c.k_final == 0):
            continue  # k stays 0 for ever: the constraint is inactive
        n = seen.get(c.statistic, 0)
        seen[c.statistic] = n + 1
        name = c.statistic if n == 0 else f"{c.statistic}_{n}"
        out.append(Constraint(name, stat, distances.make_distance(c.distance, delta=c.huber_delta), c))
    return tuple(out)


def init_constraint_states(
    constraints: Sequence[Constraint], model: Any, params: Any, obs: jax.Array
) -> tuple[ConstraintState, ...]:
    """Anchors start at theta_0 (or an empty statistic EMA); k starts at its configured value."""
    states = []
    for c in constraints:
        stat = c.statistic(model, params, obs)
        states.append(ConstraintState(anchor_init(c.cfg.anchor, params, stat), jnp.asarray(c.cfg.k, jnp.float32)))
    return tuple(states)


def _anchor_statistic(c: Constraint, state: ConstraintState, model: Any, obs: jax.Array, current: Any) -> Any:
    """f(theta~), with no gradient to the anchor."""
    if c.cfg.anchor == "ema_statistic":
        return debiased_statistic(c.cfg.decay, state.anchor, current)
    return jax.lax.stop_gradient(c.statistic(model, jax.lax.stop_gradient(state.anchor.params), obs))


def _mean(x: Any) -> jax.Array:
    leaves = jax.tree.leaves(x)
    return jnp.mean(jnp.stack([jnp.mean(v) for v in leaves]))


def proximity_penalty(
    constraints: Sequence[Constraint],
    states: Sequence[ConstraintState],
    model: Any,
    params: Any,
    obs: jax.Array,
) -> tuple[jax.Array, dict[str, jax.Array], tuple[Any, ...]]:
    """sum_i k_i * d_i(f_i(theta~_i), f_i(theta)) at the minibatch ``obs``.

    Returns the penalty, per-constraint metrics (statistic, anchor, distance, penalty, k) and the
    current statistics (for the statistic-EMA anchor).
    """
    total = jnp.zeros((), jnp.float32)
    metrics: dict[str, jax.Array] = {}
    stats = []
    for c, s in zip(constraints, states, strict=True):
        f = c.statistic(model, params, obs)
        f_anchor = _anchor_statistic(c, s, model, obs, f)
        d = c.distance(f_anchor, f)
        pen = jax.lax.stop_gradient(s.k) * d
        total = total + pen
        stats.append(f)
        p = f"proximity/{c.name}"
        metrics |= {
            f"{p}/statistic": _mean(f),
            f"{p}/anchor": _mean(f_anchor),
            f"{p}/distance": d,
            f"{p}/penalty": pen,
            f"{p}/k": s.k,
        }
    return total, metrics, tuple(stats)


def advance_anchors(
    constraints: Sequence[Constraint],
    states: Sequence[ConstraintState],
    params: Any,
    stats: Sequence[Any],
    when: str,
) -> tuple[ConstraintState, ...]:
    """Update the anchors whose ``anchor_every`` equals ``when`` ('step' or 'iteration')."""
    out = []
    for c, s, f in zip(constraints, states, stats, strict=True):
        if c.cfg.anchor_every == when:
            s = s._replace(anchor=anchor_update(c.cfg.anchor, c.cfg.decay, s.anchor, params, f))
        out.append(s)
    return tuple(out)


def advance_magnitudes(
    constraints: Sequence[Constraint],
    states: Sequence[ConstraintState],
    iteration: jax.Array,
    num_iterations: int,
    mean_distances: Sequence[jax.Array],
) -> tuple[ConstraintState, ...]:
    """Per-iteration update of each k (see :mod:`proxrl.proximity.magnitudes`)."""
    out = []
    for c, s, d in zip(constraints, states, mean_distances, strict=True):
        k = magnitude_update(
            c.cfg.magnitude,
            s.k,
            k0=c.cfg.k,
            iteration=iteration,
            num_iterations=num_iterations,
            k_decay=c.cfg.k_decay,
            k_final=c.cfg.k_final,
            target=c.cfg.target,
            distance=d,
        )
        out.append(s._replace(k=k))
    return tuple(out)
