"""Algorithm 1 (exact): the inner optimizer's step, then the proximal map of k * d(f(theta~), f(.)).

Eq. (3) of the paper maximises, at each step,

    U(theta) = L(theta_t) + grad L(theta_t)^T (theta - theta_t) - ||theta - theta_t||^2 / (2 rho)
               - k * d(f(theta~), f(theta)).

Up to a constant its first three terms are -||theta - z||^2 / (2 rho) with z = theta_t + rho grad L:
the plain gradient step. So the exact update is the proximal map of the penalty at z. proxrl takes
z = theta_t + Delta from *any* inner optimizer (``optax.chain(clip, adam)``, SGD, ...), and a
diagonal metric P (``Delta ~ -P * g``) in place of rho:

    theta_{t+1} = argmin_theta V(theta),  V(theta) = 1/2 ||theta - z||^2_{P^-1} + penalty(theta).

With SGD, P = rho and this is eq. (3) exactly; with penalty = 0 it is the inner step itself (eq. (2)).

**Solver.** From theta_0 = theta_t + noise (Algorithm 1's "Noise"), preconditioned gradient steps
theta <- theta - a G(theta) with the residual G(theta) = (theta - z) + P grad penalty(theta), until the
change a ||G|| is below ``tol`` or ``max_steps`` is hit. With a = 1 this is a fixed-point
iteration; it contracts only when P times the penalty's curvature is below 1 (for the entropy with
the squared distance, when 2 k sum(P) < 1). A step whose residual more than doubles (or is not
finite) is never taken, and a phase that ends with a larger residual than it began with counts as
diverged too (residuals below 16 eps (||theta_0|| + ||z||) are rounding noise, not growth): the solver
then switches, from the better of theta_0 and the last iterate, to L-BFGS (``optax.lbfgs``, zoom line
search) on V in the scaled coordinates u = (theta - z) / sqrt(P), whose curvature is the identity plus the penalty's,
for at most ``fallback_steps`` steps. :class:`ExactInfo` reports the steps, the final residual and
whether the fallback ran, so the inner loop never diverges silently.

**The metric P** comes from a ``preconditioner(inner_state, params, grads, updates) -> P``:

* :func:`effective_step_size` (the default, for any chain): P_i = max(0, -Delta_i g_i) / (g_i^2 + delta^2),
  the per-parameter step the inner optimizer took along its gradient (exactly rho for SGD; delta = 1e-3 x
  the gradient's RMS damps coordinates whose gradient is almost 0);
* :func:`adam_preconditioner`, :func:`rms_preconditioner`, :func:`sgd_preconditioner`: the optimizer's own
  diagonal, lr / (sqrt(v_hat) + eps), lr / (sqrt(v) + eps) or lr, read from its state wherever it sits
  in the chain.

Use :func:`exact` as an Optax transformation, or :func:`exact_update` as a pure function that
returns the new parameters themselves.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

__all__ = [
    "ExactInfo",
    "ExactState",
    "Preconditioner",
    "exact",
    "exact_update",
    "proximal_map",
    "effective_step_size",
    "adam_preconditioner",
    "rms_preconditioner",
    "sgd_preconditioner",
]

Preconditioner = Callable[[Any, Any, Any, Any], Any]
"""``(inner_state_after_update, params, grads, updates) -> P``, a pytree like ``params``."""


class ExactInfo(NamedTuple):
    """What the inner loop did: steps taken (both phases), the last change norm, the final residual
    ||(theta - z) + P grad penalty(theta)||, and 1.0 when the residual grew and L-BFGS took over."""

    inner_steps: jax.Array
    change: jax.Array
    residual: jax.Array
    fallback: jax.Array

    @staticmethod
    def empty() -> ExactInfo:
        z = jnp.zeros((), jnp.float32)
        return ExactInfo(jnp.zeros((), jnp.int32), z, z, z)


def _norm(tree: Any) -> jax.Array:
    return optax.tree.norm(tree)


def proximal_map(
    penalty: Callable[[Any], jax.Array],
    z: Any,
    precond: Any,
    theta0: Any,
    *,
    step_size: float = 1.0,
    tol: float = 1e-7,
    max_steps: int = 20,
    fallback_steps: int = 100,
) -> tuple[Any, ExactInfo]:
    """argmin_theta 1/2 ||theta - z||^2_{P^-1} + penalty(theta), from ``theta0`` (see the module docstring).

    Returns the minimiser and an :class:`ExactInfo`.
    """
    grad_pen = jax.grad(penalty)

    def residual(theta: Any) -> Any:
        g = grad_pen(theta)
        return jax.tree.map(lambda t, zz, p, gg: (t - zz) + p * gg, theta, z, precond, g)

    dtype = jax.tree.leaves(theta0)[0].dtype
    # residuals below this are rounding noise of the dtype, not growth
    floor = 16 * jnp.finfo(dtype).eps * (_norm(theta0) + _norm(z))

    # phase 1: theta <- theta - a G(theta); a step whose residual more than doubles (above the rounding
    # floor) or is not finite is not taken and ends the phase
    def body(carry: tuple) -> tuple:
        theta, G, r, i, _, grew = carry
        new = jax.tree.map(lambda t, gg: t - step_size * gg, theta, G)
        change = _norm(jax.tree.map(jnp.subtract, new, theta))
        G_new = residual(new)
        r_new = _norm(G_new)
        ok = jnp.isfinite(r_new) & ((r_new <= 2 * r) | (r_new <= floor))
        keep = lambda a, b: jax.tree.map(lambda x, y: jnp.where(ok, x, y), a, b)  # noqa: E731
        return keep(new, theta), keep(G_new, G), jnp.where(ok, r_new, r), i + 1, change, ~ok

    def cond(carry: tuple) -> jax.Array:
        _, _, _, i, change, grew = carry
        return (i < max_steps) & (change > tol) & ~grew

    G0 = residual(theta0)
    r0 = _norm(G0)
    init = (theta0, G0, r0, jnp.zeros((), jnp.int32), jnp.asarray(jnp.inf, dtype), jnp.zeros((), bool))
    theta, G, r, steps, change, grew = jax.lax.while_loop(cond, body, init)
    # a slow divergence (contraction factor between 1 and 2) ends with more residual than it started with
    grew = grew | ((r > r0) & (r > floor))
    worse = r > r0  # restart from the better of the start and the last iterate
    theta = jax.tree.map(lambda t, t0: jnp.where(worse, t0, t), theta, theta0)
    r = jnp.where(worse, r0, r)

    # phase 2 (only when a step's residual grew): L-BFGS on V(u) = 1/2 ||u||^2 + penalty(z + sqrt(P) u)
    def fallback(args: tuple) -> tuple:
        theta, _, _, steps, change = args
        root = jax.tree.map(jnp.sqrt, precond)
        to_theta = lambda u: jax.tree.map(lambda zz, s, uu: zz + s * uu, z, root, u)  # noqa: E731

        def V(u: Any) -> jax.Array:
            return 0.5 * jnp.sum(jnp.stack([jnp.sum(x**2) for x in jax.tree.leaves(u)])) + penalty(to_theta(u))

        u0 = jax.tree.map(lambda t, zz, s: jnp.where(s > 0, (t - zz) / jnp.where(s > 0, s, 1.0), 0.0), theta, z, root)
        opt = optax.lbfgs()
        value_and_grad = optax.value_and_grad_from_state(V)

        def lbody(c: tuple) -> tuple:
            u, s, i, _ = c
            v, g = value_and_grad(u, state=s)
            upd, s = opt.update(g, s, u, value=v, grad=g, value_fn=V)
            return optax.apply_updates(u, upd), s, i + 1, _norm(upd)

        def lcond(c: tuple) -> jax.Array:
            u, s, i, _ = c
            g = optax.tree_utils.tree_get(s, "grad")
            err = _norm(jax.tree.map(jnp.multiply, root, g))
            return (i < fallback_steps) & ((i == 0) | (err > tol))

        lstate = (u0, opt.init(u0), jnp.zeros((), jnp.int32), change)
        u, _, n, last = jax.lax.while_loop(lcond, lbody, lstate)
        theta = to_theta(u)
        return theta, _norm(residual(theta)), steps + n, last.astype(change.dtype)

    def done(args: tuple) -> tuple:
        theta, _, r, steps, change = args
        return theta, r, steps, change

    theta, r, steps, change = jax.lax.cond(grew, fallback, done, (theta, G, r, steps, change))
    info = ExactInfo(steps, change.astype(jnp.float32), r.astype(jnp.float32), grew.astype(jnp.float32))
    return theta, info


def _add_noise(params: Any, key: jax.Array, noise: float) -> Any:
    """theta_t + noise * eps, eps ~ N(0, I), one key per leaf."""
    leaves, treedef = jax.tree.flatten(params)
    keys = jax.random.split(key, len(leaves))
    eps = [noise * jax.random.normal(k, p.shape, p.dtype) for k, p in zip(keys, leaves, strict=True)]
    return jax.tree.map(jnp.add, params, jax.tree.unflatten(treedef, eps))


def effective_step_size(inner_state: Any, params: Any, grads: Any, updates: Any) -> Any:
    """P_i = max(0, -Delta_i g_i) / (g_i^2 + delta^2), delta = 1e-3 * RMS(g) + 1e-12 (works for any chain)."""
    del inner_state, params
    leaves = jax.tree.leaves(grads)
    size = sum(x.size for x in leaves)
    rms = _norm(grads) / jnp.sqrt(jnp.asarray(size, jnp.float32))
    delta2 = (1e-3 * rms + 1e-12) ** 2
    return jax.tree.map(lambda u, g: jnp.maximum(-u * g, 0.0) / (g * g + delta2), updates, grads)


def _find(state: Any, cls: type, who: str) -> Any:
    found = [x for x in jax.tree.leaves(state, is_leaf=lambda x: isinstance(x, cls)) if isinstance(x, cls)]
    if len(found) != 1:
        raise ValueError(f"{who}: the inner optimizer's state holds {len(found)} {cls.__name__}, expected exactly one")
    return found[0]


def _lr_at(learning_rate: float | Callable, count: jax.Array) -> jax.Array:
    """The learning rate of the step just taken (``count`` is the state's count after it)."""
    return learning_rate(count - 1) if callable(learning_rate) else jnp.asarray(learning_rate, jnp.float32)


def adam_preconditioner(learning_rate: float | Callable, b2: float = 0.999, eps: float = 1e-8) -> Preconditioner:
    """P = lr / (sqrt(v / (1 - b2^n)) + eps) from the chain's ``scale_by_adam`` state (Adam's own diagonal)."""

    def precond(inner_state: Any, params: Any, grads: Any, updates: Any) -> Any:
        del params, grads, updates
        adam = _find(inner_state, optax.ScaleByAdamState, "adam_preconditioner")
        lr = _lr_at(learning_rate, adam.count)
        bias = 1.0 - b2 ** adam.count.astype(jnp.float32)
        return jax.tree.map(lambda v: lr / (jnp.sqrt(v / bias) + eps), adam.nu)

    return precond


def rms_preconditioner(learning_rate: float | Callable, eps: float = 1e-8) -> Preconditioner:
    """P = lr / (sqrt(v) + eps) from the chain's ``scale_by_rms`` state (a schedule needs a
    ``scale_by_learning_rate``/``scale_by_schedule`` in the chain for its count)."""

    def precond(inner_state: Any, params: Any, grads: Any, updates: Any) -> Any:
        del params, grads, updates
        rms = _find(inner_state, optax.ScaleByRmsState, "rms_preconditioner")
        count = (
            _find(inner_state, optax.ScaleByScheduleState, "rms_preconditioner").count
            if callable(learning_rate)
            else jnp.ones((), jnp.int32)
        )
        lr = _lr_at(learning_rate, count)
        return jax.tree.map(lambda v: lr / (jnp.sqrt(v) + eps), rms.nu)

    return precond


def sgd_preconditioner(learning_rate: float | Callable) -> Preconditioner:
    """P = lr everywhere (a schedule needs a ``scale_by_learning_rate``/``scale_by_schedule`` in the chain)."""

    def precond(inner_state: Any, params: Any, grads: Any, updates: Any) -> Any:
        del grads, updates
        count = (
            _find(inner_state, optax.ScaleByScheduleState, "sgd_preconditioner").count
            if callable(learning_rate)
            else jnp.ones((), jnp.int32)
        )
        lr = _lr_at(learning_rate, count)
        return jax.tree.map(lambda p: jnp.full_like(p, lr), params)

    return precond


def exact_update(
    inner: optax.GradientTransformation,
    inner_state: Any,
    grads: Any,
    params: Any,
    penalty: Callable[[Any], jax.Array],
    key: jax.Array | None = None,
    *,
    noise: float = 0.0,
    step_size: float = 1.0,
    tol: float = 1e-7,
    max_steps: int = 20,
    fallback_steps: int = 100,
    preconditioner: Preconditioner | None = None,
    **extra_args: Any,
) -> tuple[Any, Any, ExactInfo]:
    """One step of Algorithm 1: ``(new_params, new_inner_state, info)``.

    ``grads`` is the gradient of the plain loss (-L, without the penalty); ``penalty(theta)`` is the
    proximity term k * d(sg f(theta~), f(theta)) as a function of the parameters. The inner optimizer's
    step gives z = params + Delta, then :func:`proximal_map` runs from params + noise * N(0, I)
    (``key`` is needed when ``noise > 0``).
    """
    updates, new_state = optax.with_extra_args_support(inner).update(grads, inner_state, params, **extra_args)
    z = optax.apply_updates(params, updates)
    P = (preconditioner or effective_step_size)(new_state, params, grads, updates)
    if noise > 0:
        if key is None:
            raise ValueError("exact_update: noise > 0 needs a PRNG key")
        theta0 = _add_noise(params, key, noise)
    elif key is not None:
        theta0 = _add_noise(params, key, noise)  # noise 0: theta_t + 0 (kept so that a key never changes the graph)
    else:
        theta0 = params
    new_params, info = proximal_map(
        penalty, z, P, theta0, step_size=step_size, tol=tol, max_steps=max_steps, fallback_steps=fallback_steps
    )
    return new_params, new_state, info


class ExactState(NamedTuple):
    """State of :func:`exact`: the inner optimizer's, a PRNG key for the noise, the last :class:`ExactInfo`."""

    inner: Any
    key: jax.Array
    info: ExactInfo


def exact(
    inner: optax.GradientTransformation,
    *,
    noise: float = 0.0,
    step_size: float = 1.0,
    tol: float = 1e-7,
    max_steps: int = 20,
    fallback_steps: int = 100,
    preconditioner: Preconditioner | None = None,
    seed: int = 0,
) -> optax.GradientTransformationExtraArgs:
    """Algorithm 1 as an Optax transformation wrapping any ``inner`` optimizer or chain.

    ``update(grads, state, params, *, penalty, key=None, **extra)``: ``grads`` of the plain loss,
    ``penalty(theta) -> scalar`` the proximity term; returns ``new_params - params`` as the update
    (apply it with ``optax.apply_updates``) and the new :class:`ExactState` (``state.info`` says what
    the inner loop did). Without ``key``, the noise uses the key carried in the state.
    """
    if not 0.0 < step_size <= 1.0:
        raise ValueError(f"exact: step_size={step_size!r} must be in (0, 1]")
    if noise < 0 or max_steps < 1 or fallback_steps < 0 or tol <= 0:
        raise ValueError("exact: noise >= 0, max_steps >= 1, fallback_steps >= 0 and tol > 0 are required")
    inner = optax.with_extra_args_support(inner)

    def init(params: Any) -> ExactState:
        return ExactState(inner.init(params), jax.random.PRNGKey(seed), ExactInfo.empty())

    def update(
        updates: Any,
        state: ExactState,
        params: Any = None,
        *,
        penalty: Callable[[Any], jax.Array] | None = None,
        key: jax.Array | None = None,
        **extra_args: Any,
    ) -> tuple[Any, ExactState]:
        if params is None or penalty is None:
            raise ValueError("proximity.exact: update(grads, state, params, penalty=fn) needs params and penalty")
        carried, sub = jax.random.split(state.key)
        new_params, inner_state, info = exact_update(
            inner,
            state.inner,
            updates,
            params,
            penalty,
            sub if key is None else key,
            noise=noise,
            step_size=step_size,
            tol=tol,
            max_steps=max_steps,
            fallback_steps=fallback_steps,
            preconditioner=preconditioner,
            **extra_args,
        )
        step = jax.tree.map(lambda n, p: (n - p).astype(p.dtype), new_params, params)
        return step, ExactState(inner_state, carried, info)

    return optax.GradientTransformationExtraArgs(init, update)
