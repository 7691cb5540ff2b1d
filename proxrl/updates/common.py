"""Pieces shared by the fast and exact updates: the optimizer and its preconditioner."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import optax

from proxrl.config import PPOConfig
from proxrl.proximity import Constraint

__all__ = ["StepContext", "guard_nonfinite", "make_optimizer", "learning_rate_schedule", "preconditioner"]

ADAM_B2 = 0.999
RMS_DECAY = 0.99


@dataclass(frozen=True)
class StepContext:
    """What a gradient step needs besides the arrays (static under jit)."""

    model: Any
    loss_fn: Callable[[Any, Any], tuple[jax.Array, dict[str, jax.Array]]]
    tx: optax.GradientTransformation
    ppo: PPOConfig
    schedule: Callable[[jax.Array], jax.Array]
    constraints: Sequence[Constraint]
    nonfinite: str = "stop"
    num_epochs: int = 1
    num_minibatches: int = 1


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


def learning_rate_schedule(cfg: PPOConfig, steps_per_iteration: int, num_iterations: int) -> optax.Schedule:
    """lr_i = lr_0 * (1 - i / num_iterations) for every step of iteration i (baselines' annealing)."""
    if not cfg.anneal_lr:
        return optax.constant_schedule(cfg.learning_rate)

    def schedule(count: jax.Array) -> jax.Array:
        it = count // steps_per_iteration
        return cfg.learning_rate * (1.0 - it.astype(jnp.float32) / num_iterations)

    return schedule


def make_optimizer(cfg: PPOConfig, schedule: optax.Schedule) -> optax.GradientTransformation:
    """clip_by_global_norm -> Adam (or identity for SGD) -> step size from ``schedule``."""
    if cfg.optimizer == "adam":
        scale = optax.scale_by_adam(b2=ADAM_B2, eps=cfg.adam_eps)
    elif cfg.optimizer == "rmsprop":
        scale = optax.scale_by_rms(decay=RMS_DECAY, eps=cfg.adam_eps, eps_in_sqrt=False)
    else:
        scale = optax.identity()
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), scale, optax.scale_by_learning_rate(schedule))


def preconditioner(opt_state: Any, cfg: PPOConfig, schedule: optax.Schedule, params: Any) -> Any:
    """The diagonal P of the step just taken, Delta = -P * g: lr for SGD, lr / (sqrt(v_hat) + eps) for Adam,
    lr / (sqrt(v) + eps) for RMSprop.

    Call it on the optimizer state *after* ``tx.update``.
    """
    sched_state = opt_state[2]
    lr = schedule(sched_state.count - 1)
    if cfg.optimizer == "sgd":
        return jax.tree.map(lambda p: jnp.full_like(p, lr), params)
    if cfg.optimizer == "rmsprop":
        return jax.tree.map(lambda v: lr / (jnp.sqrt(v) + cfg.adam_eps), opt_state[1].nu)
    adam = opt_state[1]
    bias = 1.0 - ADAM_B2 ** adam.count.astype(jnp.float32)
    return jax.tree.map(lambda v: lr / (jnp.sqrt(v / bias) + cfg.adam_eps), adam.nu)
