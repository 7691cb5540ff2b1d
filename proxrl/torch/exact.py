"""Algorithm 1 (exact) in PyTorch: any ``torch.optim`` optimizer's step, then the proximal map of the penalty.

The same update as :mod:`proxrl.proximity.exact`. Eq. (3) of the paper is, up to a constant,

    theta_{t+1} = argmin_theta V(theta),  V(theta) = 1/2 ||theta - z||^2_{P^-1} + penalty(theta),

with z = theta_t + Delta the optimizer's own step on the plain loss and P a diagonal metric. P is
:func:`effective_step_size`, the per-parameter step the optimizer took along its gradient,

    P_i = max(0, -Delta_i g_i) / (g_i^2 + delta^2),  delta = 1e-3 RMS(g) + 1e-12,

which needs only the gradient g the optimizer saw and the step Delta it took: it works for any
optimizer (exactly rho for SGD), so nothing about the optimizer's internals is read. The optimizer's
state (Adam's moments) is what its step on the plain gradient made it, as in the JAX core.

**Solver** (:func:`proximal_map`): from theta_0 = theta_t (+ noise), theta <- theta - a G(theta) with
the residual G(theta) = (theta - z) + P grad penalty(theta), never taking a step whose residual more
than doubles above the dtype's rounding floor (or is not finite), until the change is below ``tol`` or
``max_steps`` is reached. If a step was refused, or the phase ended with more residual than it began
with, L-BFGS (``torch.optim.LBFGS``, strong-Wolfe line search) minimises V in the scaled
coordinates u = (theta - z) / sqrt(P) for at most ``fallback_steps`` iterations.
:class:`ExactInfo` reports what happened.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch

__all__ = ["Exact", "ExactInfo", "effective_step_size", "exact", "exact_step", "proximal_map"]


class ExactInfo(NamedTuple):
    """Steps taken (both phases), the last change norm, the final residual norm, and 1.0 when L-BFGS took over."""

    inner_steps: int
    change: float
    residual: float
    fallback: float


def _norm(xs: Sequence[torch.Tensor]) -> torch.Tensor:
    return torch.sqrt(sum(torch.sum(x * x) for x in xs))


def effective_step_size(grads: Sequence[torch.Tensor], updates: Sequence[torch.Tensor]) -> list[torch.Tensor]:
    """P_i = max(0, -Delta_i g_i) / (g_i^2 + delta^2), delta = 1e-3 * RMS(g) + 1e-12 (any optimizer)."""
    size = sum(g.numel() for g in grads)
    rms = _norm(grads) / torch.sqrt(torch.tensor(float(size), dtype=torch.float32))
    delta2 = (1e-3 * rms + 1e-12) ** 2
    return [torch.clamp(-u * g, min=0.0) / (g * g + delta2) for u, g in zip(updates, grads, strict=True)]


def _set(params: Sequence[torch.Tensor], values: Sequence[torch.Tensor]) -> None:
    with torch.no_grad():
        for p, v in zip(params, values, strict=True):
            p.copy_(v)


def _value_and_grad(
    penalty: Callable[[], torch.Tensor], params: Sequence[torch.Tensor]
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """penalty and its gradient at the parameters' current values (zeros where it does not depend on one)."""
    with torch.enable_grad():
        pen = penalty()
        if not pen.requires_grad:
            return pen.detach(), [torch.zeros_like(p) for p in params]
        gs = torch.autograd.grad(pen, list(params), allow_unused=True)
    return pen.detach(), [torch.zeros_like(p) if g is None else g.detach() for p, g in zip(params, gs, strict=True)]


def proximal_map(
    penalty: Callable[[], torch.Tensor],
    params: Sequence[torch.Tensor],
    z: Sequence[torch.Tensor],
    precond: Sequence[torch.Tensor],
    theta0: Sequence[torch.Tensor],
    *,
    step_size: float = 1.0,
    tol: float = 1e-7,
    max_steps: int = 20,
    fallback_steps: int = 100,
) -> tuple[list[torch.Tensor], ExactInfo]:
    """argmin_theta 1/2 ||theta - z||^2_{P^-1} + penalty(theta), from ``theta0``.

    ``params`` are the leaf tensors (``nn.Parameter``) the penalty reads: ``penalty()`` is evaluated after
    writing a candidate theta into them, and on return they hold the minimiser, which is also returned.
    """

    def residual(theta: list[torch.Tensor]) -> list[torch.Tensor]:
        _set(params, theta)
        _, g = _value_and_grad(penalty, params)
        return [(t - zz) + p * gg for t, zz, p, gg in zip(theta, z, precond, g, strict=True)]

    theta = [t.detach().clone() for t in theta0]
    G = residual(theta)
    r = r0 = float(_norm(G))
    # residuals below this are rounding noise of the dtype, not growth (the JAX core's rule)
    floor = 16 * torch.finfo(theta[0].dtype).eps * (float(_norm(theta)) + float(_norm(z)))
    steps, change, grew = 0, math.inf, False
    while steps < max_steps and change > tol and not grew:
        new = [t - step_size * g for t, g in zip(theta, G, strict=True)]
        change = float(_norm([n - t for n, t in zip(new, theta, strict=True)]))
        G_new = residual(new)
        r_new = float(_norm(G_new))
        ok = math.isfinite(r_new) and (r_new <= 2 * r or r_new <= floor)
        if ok:
            theta, G, r = new, G_new, r_new
        steps += 1
        grew = not ok
    grew = grew or (r > r0 and r > floor)  # a slow divergence ends above where it started
    if r > r0:  # restart from the better of the start and the last iterate
        theta, r = [t.detach().clone() for t in theta0], r0
    if grew and fallback_steps > 0:  # L-BFGS on V(u) = 1/2 ||u||^2 + penalty(z + sqrt(P) u); 0 steps: none
        root = [torch.sqrt(p) for p in precond]
        u = [
            torch.where(s > 0, (t - zz) / torch.where(s > 0, s, torch.ones_like(s)), torch.zeros_like(s))
            .detach()
            .requires_grad_(True)
            for t, zz, s in zip(theta, z, root, strict=True)
        ]
        # stop when ||G|| = ||sqrt(P) dV/du|| <= tol, as the JAX solver does (LBFGS tests max |dV/du|)
        n_el = sum(s.numel() for s in root)
        top = max(float(s.max()) for s in root)
        lbfgs = torch.optim.LBFGS(
            u,
            lr=1.0,
            max_iter=fallback_steps,
            tolerance_grad=tol / (max(top, 1e-30) * math.sqrt(n_el)),
            tolerance_change=0.0,
            line_search_fn="strong_wolfe",
        )

        def closure() -> torch.Tensor:
            lbfgs.zero_grad()
            to_theta = [zz + s * uu.detach() for zz, s, uu in zip(z, root, u, strict=True)]
            _set(params, to_theta)
            pen, gp = _value_and_grad(penalty, params)
            with torch.no_grad():
                value = 0.5 * sum(torch.sum(uu * uu) for uu in u) + pen
            for uu, s, g in zip(u, root, gp, strict=True):
                uu.grad = uu.detach() + s * g  # dV/du = u + sqrt(P) grad penalty(z + sqrt(P) u)
            return value

        lbfgs.step(closure)
        n = int(lbfgs.state[u[0]].get("n_iter", 0))
        theta = [(zz + s * uu).detach() for zz, s, uu in zip(z, root, u, strict=True)]
        r = float(_norm(residual(theta)))
        steps += n
    _set(params, theta)
    return theta, ExactInfo(steps, float(change), r, float(grew))


def exact_step(
    optimizer: torch.optim.Optimizer,
    params: Sequence[torch.Tensor],
    penalty: Callable[[], torch.Tensor],
    *,
    noise: float = 0.0,
    step_size: float = 1.0,
    tol: float = 1e-7,
    max_steps: int = 20,
    fallback_steps: int = 100,
    generator: torch.Generator | None = None,
) -> ExactInfo:
    """One step of Algorithm 1 on ``params``, whose ``.grad`` holds the gradient of the plain loss (no penalty).

    ``optimizer.step()`` gives z = theta_t + Delta; P = :func:`effective_step_size` (g, Delta); then
    :func:`proximal_map` from theta_t + noise * N(0, I) writes theta_{t+1} into ``params``. ``penalty()``
    is the proximity term k * d(sg f(theta~), f(theta)) at the parameters' current values.
    """
    if not 0.0 < step_size <= 1.0:
        raise ValueError(f"exact_step: step_size={step_size!r} must be in (0, 1]")
    params = list(params)
    grads = [torch.zeros_like(p) if p.grad is None else p.grad.detach().clone() for p in params]
    theta_t = [p.detach().clone() for p in params]
    optimizer.step()
    z = [p.detach().clone() for p in params]
    P = effective_step_size(grads, [zz - t for zz, t in zip(z, theta_t, strict=True)])
    theta0 = theta_t
    if noise > 0:
        theta0 = [
            t + noise * torch.randn(t.shape, dtype=t.dtype, device=t.device, generator=generator) for t in theta_t
        ]
    _, info = proximal_map(
        penalty, params, z, P, theta0, step_size=step_size, tol=tol, max_steps=max_steps, fallback_steps=fallback_steps
    )
    return info


class Exact:
    """Algorithm 1 wrapping a ``torch.optim`` optimizer, as :func:`proxrl.proximity.exact` wraps an Optax one:
    ``step(penalty)`` after ``loss.backward()`` on the plain loss is one :func:`exact_step`."""

    def __init__(self, optimizer: torch.optim.Optimizer, params: Sequence[torch.Tensor] | None = None, **settings):
        self.optimizer = optimizer
        self.params = list(params) if params is not None else [p for g in optimizer.param_groups for p in g["params"]]
        self.settings = settings
        self.info: ExactInfo | None = None

    def zero_grad(self) -> None:
        """The optimizer's ``zero_grad``."""
        self.optimizer.zero_grad()

    def step(self, penalty: Callable[[], torch.Tensor]) -> ExactInfo:
        """The optimizer's step on the gradients in ``.grad``, then the proximal map of ``penalty()``."""
        self.info = exact_step(self.optimizer, self.params, penalty, **self.settings)
        return self.info


def exact(
    optimizer: torch.optim.Optimizer,
    params: Sequence[torch.Tensor] | None = None,
    *,
    noise: float = 0.0,
    step_size: float = 1.0,
    tol: float = 1e-7,
    max_steps: int = 20,
    fallback_steps: int = 100,
    generator: torch.Generator | None = None,
) -> Exact:
    """Algorithm 1 around ``optimizer`` (its parameters, or ``params``): ``pxt.exact(opt).step(penalty)``,
    the PyTorch form of ``px.exact(tx)`` (the same settings and defaults)."""
    if not 0.0 < step_size <= 1.0:
        raise ValueError(f"exact: step_size={step_size!r} must be in (0, 1]")
    if noise < 0 or max_steps < 1 or fallback_steps < 0 or tol <= 0:
        raise ValueError("exact: noise >= 0, max_steps >= 1, fallback_steps >= 0 and tol > 0 are required")
    settings = dict(noise=noise, step_size=step_size, tol=tol, max_steps=max_steps, fallback_steps=fallback_steps)
    return Exact(optimizer, params, generator=generator, **settings)


# ``pxt.exact`` is this function, as ``px.exact`` is JAX's; the module's functions stay reachable through it
# (``pxt.exact.exact_step``, as before the two APIs were made alike).
for _name in ("ExactInfo", "effective_step_size", "proximal_map", "exact_step"):
    setattr(exact, _name, globals()[_name])
