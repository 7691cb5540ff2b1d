"""Algorithm 1 (exact): a noise step, then an inner loop that maximises U(theta) of eq. (3).

U(theta) = L(theta_t) + grad L(theta_t)^T (theta - theta_t) - ||theta - theta_t||^2 / (2 rho)
           - k * d(f(theta~), f(theta)).

Up to a constant its first three terms are -||theta - z||^2 / (2 rho) with z = theta_t + rho grad L,
so the exact update is the proximal map of k * d(f(theta~), f(.)) at the plain gradient step z.
proxrl uses the optimizer's own step for z (z = theta_t + Delta, Delta from Adam or SGD) and the
optimizer's diagonal preconditioner P (Delta = -P g) as the metric:

    minimise  V(theta) = 1/2 ||theta - z||^2_{P^-1} + k * d(f(theta~), f(theta)),

by preconditioned gradient descent theta <- theta - a [(theta - z) + P k grad_theta d(f(theta~), f(theta))]
from theta_0 = theta_t + noise, inside ``lax.while_loop`` until the change is below ``tol`` or
``max_steps`` is hit. With SGD, P = rho and this is eq. (3) exactly; with k = 0 the fixed point is z,
i.e. eq. (2) (or the Adam step).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax

from proxrl.config import ExactConfig
from proxrl.proximity import advance_anchors, proximity_penalty
from proxrl.updates.common import StepContext, guard_nonfinite, preconditioner

__all__ = ["exact_step", "proximal_solve"]


def proximal_solve(
    penalty_fn: Any, z: Any, precond: Any, theta0: Any, step_size: float, tol: float, max_steps: int
) -> tuple[Any, jax.Array, jax.Array]:
    """argmin_theta 1/2 ||theta - z||^2_{P^-1} + penalty(theta), by preconditioned gradient descent.

    Returns (theta, number of inner steps, last change norm).
    """
    grad_pen = jax.grad(penalty_fn)

    def body(carry: tuple) -> tuple:
        theta, i, _ = carry
        g = grad_pen(theta)
        new = jax.tree.map(lambda t, zz, p, gg: t - step_size * ((t - zz) + p * gg), theta, z, precond, g)
        change = optax.tree.norm(jax.tree.map(jnp.subtract, new, theta))
        return new, i + 1, change

    def cond(carry: tuple) -> jax.Array:
        _, i, change = carry
        return (i < max_steps) & (change > tol)

    init = (theta0, jnp.zeros((), jnp.int32), jnp.asarray(jnp.inf, jax.tree.leaves(theta0)[0].dtype))
    return jax.lax.while_loop(cond, body, init)


def exact_step(
    ctx: StepContext, params: Any, opt_state: Any, cstates: Any, batch: Any, key: jax.Array
) -> tuple[Any, Any, Any, dict[str, jax.Array]]:
    """theta_{t+1} = prox step of Algorithm 1 from theta_t + noise; then advance the anchors."""
    ecfg = ctx.constraints[0].cfg.exact if ctx.constraints else ExactConfig()
    (loss, metrics), grads = jax.value_and_grad(ctx.loss_fn, has_aux=True)(params, batch)
    updates, new_opt_state = ctx.tx.update(grads, opt_state, params)
    z = optax.apply_updates(params, updates)
    precond = preconditioner(new_opt_state, ctx.ppo, ctx.schedule, params)
    leaves, treedef = jax.tree.flatten(params)
    keys = jax.random.split(key, len(leaves))
    noise = [ecfg.noise * jax.random.normal(k, p.shape, p.dtype) for k, p in zip(keys, leaves, strict=True)]
    theta0 = jax.tree.map(jnp.add, params, jax.tree.unflatten(treedef, noise))

    def penalty_fn(theta: Any) -> jax.Array:
        return proximity_penalty(ctx.constraints, cstates, ctx.model, theta, batch.obs)[0]

    new_params, steps, change = proximal_solve(penalty_fn, z, precond, theta0, ecfg.step_size, ecfg.tol, ecfg.max_steps)
    penalty, pmetrics, stats = proximity_penalty(ctx.constraints, cstates, ctx.model, params, batch.obs)
    total = loss + penalty
    finite_in = jnp.where(jnp.isfinite(optax.tree.norm(new_params)), total, jnp.nan)
    (new_params, opt_state), bad = guard_nonfinite(
        ctx, finite_in, grads, (new_params, new_opt_state), (params, opt_state)
    )
    cstates = advance_anchors(ctx.constraints, cstates, new_params, stats, "step")
    metrics = metrics | pmetrics
    metrics |= {
        "losses/total": total,
        "losses/nonfinite": bad,
        "losses/grad_norm": optax.tree.norm(grads),
        "proximity/inner_steps": steps.astype(jnp.float32),
        "proximity/inner_change": change,
    }
    return new_params, opt_state, cstates, metrics
