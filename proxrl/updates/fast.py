"""Algorithm 2 (fast): one gradient step on L_prox(theta) = L(theta) - k * d(f(theta~), f(theta)).

As a loss to minimise: loss(theta) + k * d(f(theta~), f(theta)), theta~ held fixed. Its gradient is
eq. (4) of the paper, -grad L + k * grad d * grad f; with Adam it is the paper's
adaptive-learning-rate version.
"""

from __future__ import annotations

from typing import Any

import jax
import optax

from proxrl.updates.common import StepContext, StepResult, advance_anchors, guard_nonfinite

__all__ = ["fast_step", "fast_objective"]


def fast_objective(ctx: StepContext, params: Any, cstates: Any, batch: Any) -> tuple[jax.Array, tuple]:
    """loss(theta) + sum_i k_i d_i(f_i(theta~_i), f_i(theta)), with (metrics, constraint auxes) as aux.

    This is where the proximity term enters the loss."""
    loss, metrics = ctx.loss_fn(params, batch)
    penalty, auxes = ctx.constraints.penalty(cstates, params, ctx.policy_fn, batch.obs)
    return loss + penalty, (metrics | ctx.constraints.metrics(auxes), auxes)


def fast_step(ctx: StepContext, params: Any, opt_state: Any, cstates: Any, batch: Any, key: jax.Array) -> StepResult:
    """theta <- optimizer step along the gradient of the penalised loss; then move the per-step anchors."""
    del key
    (total, (metrics, auxes)), grads = jax.value_and_grad(fast_objective, argnums=1, has_aux=True)(
        ctx, params, cstates, batch
    )
    updates, new_opt_state = ctx.tx.update(grads, opt_state, params)
    new_params = optax.apply_updates(params, updates)
    (new_params, opt_state), bad = guard_nonfinite(ctx, total, grads, (new_params, new_opt_state), (params, opt_state))
    cstates = advance_anchors(ctx, cstates, new_params, auxes, "step")
    metrics = metrics | {"losses/total": total, "losses/grad_norm": optax.tree.norm(grads), "losses/nonfinite": bad}
    return StepResult(new_params, opt_state, cstates, metrics, tuple(a.distance for a in auxes))
