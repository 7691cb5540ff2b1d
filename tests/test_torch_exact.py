"""proxrl.torch.exact (Algorithm 1) against the JAX core's proxrl.proximity.exact in float64: the metric P and
one whole step with SGD (the proximal map's fixed-point phase); the L-BFGS fallback reaches the minimiser."""

from __future__ import annotations

import functools
import importlib

import numpy as np
import pytest

torch = pytest.importorskip("torch")
jax = pytest.importorskip("jax")
optax = pytest.importorskip("optax")

import jax.numpy as jnp  # noqa: E402

import proxrl.proximity as px  # noqa: E402
import proxrl.torch as pxt  # noqa: E402
from tests.test_torch_cross import OBS, SHAPES, TorchNet, _params, _perturb, jax_policy, torch_policy  # noqa: E402

torch.set_num_threads(1)
NAMES = list(SHAPES)


def _setup(k: float, seed: int = 0):
    """The same entropy/squared/EMA constraint on both sides, its anchor one update behind the parameters."""
    p0, p1 = _params(seed), None
    p1 = _perturb(p0, seed + 1, 0.3)
    obs = np.random.default_rng(seed + 3).standard_normal((6, OBS))
    jf = functools.partial(jax_policy, kind="gaussian")
    tf = functools.partial(torch_policy, kind="gaussian")
    with jax.enable_x64(True):
        jcon = px.constraint("entropy", "squared", px.anchors.ema(0.5), k=k)
        jobs = jnp.asarray(obs)
        js = jcon.init(jax.tree.map(jnp.asarray, p0), jf, jobs)
        jpen = lambda theta: jcon.penalty(js, theta, jf, jobs)[0]  # noqa: E731
    tcon = pxt.constraint("entropy", "squared", pxt.anchors.ema(0.5), k=k)
    net = TorchNet(p0)
    tobs = torch.tensor(obs)
    ts = tcon.init(net, tf, tobs)
    net.set(p1)
    tpen = lambda: tcon.penalty(ts, net, tf, tobs)[0]  # noqa: E731
    return p1, jpen, net, tpen


def _to_torch(d):
    return [torch.tensor(np.asarray(d[n]), dtype=torch.float64) for n in NAMES]


def test_effective_step_size_matches_jax():
    g, u = _params(5), _perturb(_params(6), 7, 0.1)
    g["b1"][0] = 0.0  # a zero gradient coordinate
    with jax.enable_x64(True):
        jp = px.effective_step_size(None, None, jax.tree.map(jnp.asarray, g), jax.tree.map(jnp.asarray, u))
        jp = {n: np.asarray(v) for n, v in jp.items()}
    tp = pxt.exact.effective_step_size(_to_torch(g), _to_torch(u))
    assert max(float(np.max(np.abs(jp[n] - t.numpy()))) for n, t in zip(NAMES, tp, strict=True)) < 1e-13


def test_lbfgs_fallback_finds_the_minimiser():
    """A metric P so large that the fixed-point iteration diverges: L-BFGS takes over and ends at a stationary
    point of V (residual ~ 0) below V's value at the plain step z. (The JAX solver's fallback is not run here:
    eagerly it takes minutes, compiled tens of seconds; its fixed-point phase is compared in the next test.)"""
    p1, _, net, tpen = _setup(k=0.5)
    z = _to_torch(_perturb(p1, 11, 0.05))
    P = [
        200.0 * (0.5 + torch.rand(t.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(12))) for t in z
    ]
    params = list(net.parameters())

    def V(theta):
        importlib.import_module("proxrl.torch.exact")._set(params, theta)
        with torch.no_grad():
            return 0.5 * sum(torch.sum((t - zz) ** 2 / p) for t, zz, p in zip(theta, z, P, strict=True)) + tpen()

    theta, info = pxt.exact.proximal_map(tpen, params, z, P, _to_torch(p1), tol=1e-9)
    assert all(torch.equal(p.detach(), t) for p, t in zip(params, theta, strict=True))
    assert info.fallback == 1.0 and info.residual < 1e-6
    assert float(V(theta)) < float(V(z))


def test_exact_step_with_sgd_matches_jax_exact_update():
    p1, jpen, net, tpen = _setup(k=0.5)
    grads = _perturb({n: np.zeros(s) for n, s in SHAPES.items()}, 21, 1.0)
    with jax.enable_x64(True), jax.disable_jit():  # eager: faster than compiling the solver for one call
        inner = optax.sgd(0.05)
        jp1 = jax.tree.map(jnp.asarray, p1)
        new, _, jinfo = px.exact_update(inner, inner.init(jp1), jax.tree.map(jnp.asarray, grads), jp1, jpen, tol=1e-10)
        new = {n: np.asarray(v) for n, v in new.items()}
    params = list(net.parameters())
    for p, g in zip(params, _to_torch(grads), strict=True):
        p.grad = g
    info = pxt.exact.exact_step(torch.optim.SGD(params, lr=0.05), params, tpen, tol=1e-10)
    assert not info.fallback and not bool(jinfo.fallback)
    assert info.inner_steps == int(jinfo.inner_steps) > 1
    err = max(float(np.max(np.abs(new[n] - p.detach().numpy()))) for n, p in zip(NAMES, params, strict=True))
    assert err < 1e-12, err


def test_fallback_steps_zero_takes_no_lbfgs_step():
    p1, _, net, tpen = _setup(k=0.5)
    z = _to_torch(_perturb(p1, 11, 0.05))
    P = [torch.full(t.shape, 200.0, dtype=torch.float64) for t in z]
    theta, info = pxt.exact.proximal_map(tpen, list(net.parameters()), z, P, _to_torch(p1), fallback_steps=0)
    assert info.fallback == 1.0 and info.inner_steps == 1  # the first step's residual grew, nothing followed
    assert all(torch.equal(t, s) for t, s in zip(theta, _to_torch(p1), strict=True))
