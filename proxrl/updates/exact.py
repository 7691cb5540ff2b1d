"""Algorithm 1 (exact) in the trainer: :func:`proxrl.proximity.exact_update` on the algorithm's loss.

The optimizer's step gives z = theta_t + Delta; the proximal map of the constraints' penalty at z, in
the optimizer's own diagonal metric P (:func:`proxrl.updates.common.make_preconditioner`), is solved
from theta_t + noise (see :mod:`proxrl.proximity.exact` for the solver and its divergence fallback).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax

import proxrl.proximity as px
from proxrl.updates.common import StepContext, StepResult, advance_anchors, guard_nonfinite

__all__ = ["exact_step"]


def exact_step(ctx: StepContext, params: Any, opt_state: Any, cstates: Any, batch: Any, key: jax.Array) -> StepResult:
    """theta_{t+1} = the proximal step of Algorithm 1 from theta_t + noise; then move the per-step anchors."""
    (loss, metrics), grads = jax.value_and_grad(ctx.loss_fn, has_aux=True)(params, batch)

    def penalty_fn(theta: Any) -> jax.Array:
        return ctx.constraints.penalty(cstates, theta, ctx.policy_fn, batch.obs)[0]

    new_params, new_opt_state, info = px.exact_update(
        ctx.tx,
        opt_state,
        grads,
        params,
        penalty_fn,
        key,
        preconditioner=ctx.preconditioner,
        **ctx.exact,
    )
    penalty, auxes = ctx.constraints.penalty(cstates, params, ctx.policy_fn, batch.obs)
    total = loss + penalty
    finite_in = jnp.where(jnp.isfinite(optax.tree.norm(new_params)), total, jnp.nan)
    (new_params, opt_state), bad = guard_nonfinite(
        ctx, finite_in, grads, (new_params, new_opt_state), (params, opt_state)
    )
    cstates = advance_anchors(ctx, cstates, new_params, auxes, "step")
    metrics = metrics | ctx.constraints.metrics(auxes)
    metrics |= {
        "losses/total": total,
        "losses/nonfinite": bad,
        "losses/grad_norm": optax.tree.norm(grads),
        "proximity/inner_steps": info.inner_steps.astype(jnp.float32),
        "proximity/inner_change": info.change,
        "proximity/inner_residual": info.residual,
        "proximity/inner_fallback": info.fallback,
    }
    return StepResult(new_params, opt_state, cstates, metrics, tuple(a.distance for a in auxes))
