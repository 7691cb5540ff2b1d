"""What the trainer's fast and exact steps share: the step context, the optimizer, its metric P,
the non-finite guard and the anchor moves, all through :mod:`proxrl.proximity`'s public API.

The settings come as plain keyword values (the caller reads them from its config once); nothing here
knows the config's classes."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

import proxrl.proximity as px

__all__ = [
    "StepContext",
    "StepResult",
    "advance_anchors",
    "guard_nonfinite",
    "learning_rate_schedule",
    "make_optimizer",
    "make_preconditioner",
]


class StepResult(NamedTuple):
    """What one gradient step (:func:`~proxrl.updates.fast.fast_step`, :func:`~proxrl.updates.exact.exact_step`)
    returns: the new parameters, optimizer state and constraint states, the step's metrics, and ``distances``,
    each constraint's distance d_i(f_i(theta~_i), f_i(theta)) at the step (from its typed
    :class:`~proxrl.proximity.ConstraintAux`): what k's update needs, so it never reads a metric by name."""

    params: Any
    opt_state: Any
    cstates: Any
    metrics: dict[str, jax.Array]
    distances: tuple[jax.Array, ...]


ADAM_B2 = 0.999
RMS_DECAY = 0.99


@dataclass(frozen=True)
class StepContext:
    """What a gradient step needs besides the arrays (static under jit).

    ``model`` is the network (the on-policy loop uses its value, log-prob and sampling),
    ``loss_fn(params, batch) -> (loss, metrics)`` the algorithm's loss, ``policy_fn(params, obs)``
    the network's :class:`proxrl.proximity.PolicyOutput`, ``constraints`` the proximity constraints
    (empty for the plain algorithm), ``anchor_every[i]`` when constraint i's anchor moves ('step' or
    'iteration'), ``update`` 'fast' (Algorithm 2) or 'exact' (Algorithm 1, with ``preconditioner`` and
    ``exact``, the keyword settings of :func:`proxrl.proximity.exact_update`'s inner loop: ``noise``,
    ``max_steps``, ``tol``, ``step_size``, ``fallback_steps``; its defaults where left out).
    """

    model: Any
    loss_fn: Callable[[Any, Any], tuple[jax.Array, dict[str, jax.Array]]]
    policy_fn: Callable[[Any, jax.Array], px.PolicyOutput]
    tx: optax.GradientTransformation
    schedule: Callable[[jax.Array], jax.Array]
    constraints: px.ConstraintSet = field(default_factory=lambda: px.ConstraintSet(()))
    anchor_every: tuple[str, ...] = ()
    update: str = "fast"
    exact: Mapping[str, Any] = field(default_factory=dict)
    preconditioner: px.exact.Preconditioner | None = None
    nonfinite: str = "stop"
    num_epochs: int = 1
    num_minibatches: int = 1
    program_key: str | None = None
    """What the update is built from, for :func:`proxrl.aot.jit` (``None``: not saved between processes)."""


def guard_nonfinite(
    ctx: StepContext, loss: jax.Array, grads: Any, new: tuple[Any, Any], old: tuple[Any, Any]
) -> tuple[tuple[Any, Any], jax.Array]:
    """With ``nonfinite='skip'``, keep ``old`` (params, opt_state) when the loss or a gradient is not
    finite; returns the chosen pair and 1.0 if the update was skipped (else 0.0)."""
    finite = jnp.isfinite(loss) & jnp.all(jnp.stack([jnp.all(jnp.isfinite(g)) for g in jax.tree.leaves(grads)]))
    if ctx.nonfinite != "skip":
        return new, 1.0 - finite.astype(jnp.float32)
    chosen = jax.tree.map(lambda n, o: jnp.where(finite, n, o), new, old)
    return chosen, 1.0 - finite.astype(jnp.float32)


def advance_anchors(
    ctx: StepContext, cstates: tuple, params: Any, auxes: tuple[px.ConstraintAux, ...], when: str
) -> tuple:
    """Move the anchors whose ``anchor_every`` is ``when`` ('step' or 'iteration') to ``params``."""
    return tuple(
        c.update_anchor(s, params, a) if every == when else s
        for c, s, a, every in zip(ctx.constraints.constraints, cstates, auxes, ctx.anchor_every, strict=True)
    )


def learning_rate_schedule(
    learning_rate: float, anneal: bool, steps_per_iteration: int, num_iterations: int
) -> optax.Schedule:
    """lr_i = lr_0 * (1 - i / num_iterations) for every step of iteration i (baselines' annealing), or
    the constant ``learning_rate`` without ``anneal``."""
    if not anneal:
        return optax.constant_schedule(learning_rate)

    def schedule(count: jax.Array) -> jax.Array:
        it = count // steps_per_iteration
        return learning_rate * (1.0 - it.astype(jnp.float32) / num_iterations)

    return schedule


def make_optimizer(
    schedule: optax.Schedule, *, optimizer: str, max_grad_norm: float, eps: float
) -> optax.GradientTransformation:
    """clip_by_global_norm -> Adam (or RMSprop, or identity for SGD; ``eps`` their epsilon) -> step size
    from ``schedule``."""
    if optimizer == "adam":
        scale = optax.scale_by_adam(b2=ADAM_B2, eps=eps)
    elif optimizer == "rmsprop":
        scale = optax.scale_by_rms(decay=RMS_DECAY, eps=eps, eps_in_sqrt=False)
    else:
        scale = optax.identity()
    return optax.chain(optax.clip_by_global_norm(max_grad_norm), scale, optax.scale_by_learning_rate(schedule))


def make_preconditioner(schedule: optax.Schedule, *, optimizer: str, eps: float) -> px.exact.Preconditioner:
    """The optimizer's own diagonal P for the exact update (Delta = -P * g for SGD):
    lr, lr / (sqrt(v) + eps) for RMSprop, lr / (sqrt(v_hat) + eps) for Adam."""
    if optimizer == "adam":
        return px.adam_preconditioner(schedule, b2=ADAM_B2, eps=eps)
    if optimizer == "rmsprop":
        return px.rms_preconditioner(schedule, eps=eps)
    return px.sgd_preconditioner(schedule)
