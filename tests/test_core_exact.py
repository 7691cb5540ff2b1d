"""Algorithm 1 in :mod:`proxrl.proximity.exact`: the proximal map against closed forms (float64), the
divergence fallback, the inner optimizer's step at k = 0, the Optax wrapper, the metrics P, and the
trainer-level regression of the exact update at large k.

float64 is switched on only inside ``jax.enable_x64(True)`` blocks, so other tests are not affected.
"""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import proxrl.proximity as px
from proxrl.config import ConstraintConfig
from tests.conftest import small_config

A = 4
HALF_LOG_2PI_E = 0.5 * np.log(2.0 * np.pi * np.e)
KS = [0.01, 1.0, 10.0, 100.0]
# two diagonal metrics: 2 k sum(P) = 0.02 k (small) or 0.2 k (large), so the fixed-point iteration
# diverges (2 k sum(P) > 1) at k = 100 for the small one and at k = 10 and 100 for the large one
METRICS = {"small": [1e-3, 2e-3, 3e-3, 4e-3], "large": [1e-2, 2e-2, 3e-2, 4e-2]}


def _log_std_policy(theta):
    """A state-independent Gaussian whose parameters are its log-std: H = sum(theta) + A log(2 pi e) / 2."""
    return px.PolicyOutput(log_std=theta)


def _identity_policy(theta):
    """f = mean_action = theta itself (the 'L2 pull' statistic)."""
    return px.PolicyOutput(mean=theta)


def _entropy_problem(k, seed=0, dtype=jnp.float64):
    """(penalty, k as stored, theta_t, anchor, z) of k (H(theta~) - H(theta))^2 with a fixed anchor theta~."""
    rng = np.random.default_rng(seed)
    theta_t = jnp.asarray(rng.normal(size=A) * 0.3 - 0.5, dtype)
    anchor = jnp.asarray(rng.normal(size=A) * 0.3, dtype)
    z = theta_t + jnp.asarray(rng.normal(size=A) * 0.05, dtype)
    con = px.constraint(px.statistics.entropy, px.distances.squared, px.anchors.previous(), k=k)
    state = con.init(anchor, _log_std_policy)
    k_stored = float(state.k)  # k is kept in float32: the closed form uses the same number
    assert k_stored == pytest.approx(k, rel=1e-7)
    return (lambda th: con.penalty(state, th, _log_std_policy)[0]), k_stored, theta_t, anchor, z


def _finite(*trees):
    return all(bool(jnp.all(jnp.isfinite(x))) for t in trees for x in jax.tree.leaves(t))


@pytest.mark.parametrize("metric", list(METRICS))
@pytest.mark.parametrize("k", KS)
def test_proximal_map_of_the_entropy_matches_the_closed_form(k, metric):
    # V(theta) = 1/2 sum (theta - z)^2 / P + k (H~ - sum(theta) - A c)^2, c = log(2 pi e) / 2;
    # dV = 0: theta = z + 2 k P (H~ - A c - s) with s = sum(theta), so s (1 + 2 k sum P) = sum z + 2 k sum P (H~ - A c)
    with jax.enable_x64(True):
        penalty, k, theta_t, anchor, z = _entropy_problem(k)
        P = jnp.asarray(METRICS[metric], jnp.float64)
        theta, info = jax.jit(lambda z, P, t0: px.proximal_map(penalty, z, P, t0, tol=1e-12, max_steps=200))(
            z, P, theta_t
        )
        assert theta.dtype == jnp.float64
        h_anchor = float(jnp.sum(anchor)) + A * HALF_LOG_2PI_E
        zn, Pn, sP = np.asarray(z), np.asarray(P), float(np.sum(METRICS[metric]))
        s = (zn.sum() + 2 * k * sP * (h_anchor - A * HALF_LOG_2PI_E)) / (1 + 2 * k * sP)
        expected = zn + 2 * k * Pn * (h_anchor - A * HALF_LOG_2PI_E - s)
        np.testing.assert_allclose(np.asarray(theta), expected, rtol=0, atol=1e-8)
        assert np.abs(expected - zn).max() > 1e-4  # the penalty did move the solution away from z
        assert float(info.residual) < 1e-9
        assert _finite(theta, info)
        diverges = 2 * k * sP > 1.0
        assert float(info.fallback) == (1.0 if diverges else 0.0)
        assert 0 < int(info.inner_steps) <= 200 + 100


@pytest.mark.parametrize("k", KS)
def test_proximal_map_of_the_l2_pull_matches_the_closed_form(k):
    # f = theta, d = mean (a - theta)^2 over n coordinates: theta_i = (z_i + 2 k P_i a_i / n) / (1 + 2 k P_i / n)
    n = 5
    with jax.enable_x64(True):
        rng = np.random.default_rng(1)
        a = jnp.asarray(rng.normal(size=n), jnp.float64)
        z = jnp.asarray(rng.normal(size=n), jnp.float64)
        P = jnp.asarray([0.01, 0.02, 0.03, 0.04, 0.05], jnp.float64)
        con = px.constraint("mean_action", "squared", px.anchors.previous(), k=k)
        state = con.init(a, _identity_policy)
        kk = float(state.k)
        theta, info = px.proximal_map(
            lambda th: con.penalty(state, th, _identity_policy)[0], z, P, z, tol=1e-12, max_steps=200
        )
        c = 2 * kk * np.asarray(P) / n
        expected = (np.asarray(z) + c * np.asarray(a)) / (1 + c)
        np.testing.assert_allclose(np.asarray(theta), expected, rtol=0, atol=1e-8)
        assert float(info.residual) < 1e-9 and _finite(theta, info)
        # each coordinate's fixed-point map contracts by c_i: the fallback runs when some c_i > 1
        assert float(info.fallback) == (1.0 if c.max() > 1 else 0.0)


def test_float32_contracting_l2_pull_reports_no_fallback():
    n, lr, k = 93, 0.05, 50.0  # the size of test_updates' tiny actor-critic; c = 2 k lr / n = 0.054
    rng = np.random.default_rng(0)
    a = jnp.asarray(rng.normal(size=n), jnp.float32)
    theta_t = jnp.asarray(rng.normal(size=n), jnp.float32)
    z = theta_t + jnp.asarray(rng.normal(size=n) * 0.01, jnp.float32)
    con = px.constraint("mean_action", "squared", px.anchors.previous(), k=k)
    state = con.init(a, _identity_policy)
    P = jnp.full((n,), lr, jnp.float32)
    theta, info = px.proximal_map(lambda th: con.penalty(state, th, _identity_policy)[0], z, P, theta_t, max_steps=100)
    c = 2 * k * lr / n
    expected = (np.asarray(z, np.float64) + c * np.asarray(a, np.float64)) / (1 + c)
    np.testing.assert_allclose(np.asarray(theta), expected, atol=1e-6)  # the answer itself is right
    assert float(info.fallback) == 0.0


def test_fallback_steps_zero_takes_no_lbfgs_step():
    penalty, _, theta_t, _, z = _entropy_problem(100.0, dtype=jnp.float32)
    P = jnp.full((A,), 0.5, jnp.float32)
    theta, info = px.proximal_map(penalty, z, P, theta_t, fallback_steps=0)
    assert float(info.fallback) == 1.0  # the first fixed-point step's residual grew and was rejected ...
    assert int(info.inner_steps) == 1  # ... and no L-BFGS step may follow
    np.testing.assert_array_equal(np.asarray(theta), np.asarray(theta_t))


# ---------------------------------------------------------------------------------------------
# exact_update and the Optax wrapper


def _policy(params, obs):
    mean = obs @ params["w"] + params["b"]
    return px.PolicyOutput(mean=mean, log_std=jnp.broadcast_to(params["log_std"], mean.shape))


def _problem(k=1.0):
    """params, the gradient of a plain loss, and an entropy + mean-action penalty whose anchors are away from params."""
    rng = np.random.default_rng(0)
    params = {
        "w": jnp.asarray(rng.normal(size=(3, 2)), jnp.float32),
        "b": jnp.zeros(2, jnp.float32),
        "log_std": jnp.full((2,), -0.5, jnp.float32),
    }
    obs = jnp.asarray(rng.normal(size=(16, 3)), jnp.float32)
    target = jnp.asarray(rng.normal(size=(16, 2)), jnp.float32)
    loss = lambda p: jnp.mean((_policy(p, obs).mean - target) ** 2) - 0.1 * jnp.sum(p["log_std"])  # noqa: E731
    grads = jax.grad(loss)(params)
    cons = px.combine(
        px.constraint("entropy", "squared", px.anchors.ema(0.5), k=k),
        px.constraint("mean_action", "squared", px.anchors.previous(), k=k),
    )
    anchor = jax.tree.map(lambda x: x + 0.3, params)
    cstate = cons.init(anchor, _policy, obs)
    penalty = lambda p: cons.penalty(cstate, p, _policy, obs)[0]  # noqa: E731
    assert float(penalty(params)) > 1e-3
    return params, grads, penalty


INNER = optax.chain(optax.clip_by_global_norm(0.5), optax.adam(1e-3))


def test_exact_update_with_zero_penalty_is_exactly_the_inner_step():
    params, grads, _ = _problem()
    con = px.constraint("entropy", "squared", px.anchors.ema(0.5), k=0.0)
    obs = jnp.zeros((4, 3))
    cstate = con.init(jax.tree.map(lambda x: x + 0.3, params), _policy, obs)
    penalty = lambda p: con.penalty(cstate, p, _policy, obs)[0]  # noqa: E731
    for key in (None, jax.random.PRNGKey(3)):
        new, state, info = px.exact_update(INNER, INNER.init(params), grads, params, penalty, key)
        updates, want_state = INNER.update(grads, INNER.init(params), params)
        want = optax.apply_updates(params, updates)
        jax.tree.map(np.testing.assert_array_equal, new, want)
        jax.tree.map(np.testing.assert_array_equal, state, want_state)
        assert float(info.fallback) == 0.0 and float(info.residual) == 0.0


def test_the_optax_wrapper_equals_exact_update_to_one_ulp():
    params, grads, penalty = _problem()
    tx = px.exact(INNER)
    state = tx.init(params)
    assert isinstance(state, px.ExactState)
    updates, new_state = tx.update(grads, state, params, penalty=penalty)
    got = optax.apply_updates(params, updates)
    want, want_inner, want_info = px.exact_update(INNER, INNER.init(params), grads, params, penalty)
    jax.tree.map(lambda x, y: np.testing.assert_array_max_ulp(np.asarray(x), np.asarray(y), maxulp=1), got, want)
    jax.tree.map(np.testing.assert_array_equal, new_state.inner, want_inner)
    np.testing.assert_allclose(np.asarray(new_state.info.residual), np.asarray(want_info.residual), rtol=1e-5)
    # the penalty did change the step: the plain Adam step is different
    plain = optax.apply_updates(params, INNER.update(grads, INNER.init(params), params)[0])
    assert float(optax.tree.norm(jax.tree.map(jnp.subtract, got, plain))) > 1e-5
    # and a second step with the carried state works
    updates, _ = tx.update(grads, new_state, got, penalty=penalty)
    assert _finite(updates)


def test_noise_needs_a_key_in_exact_update_but_the_wrapper_carries_one():
    params, grads, penalty = _problem()
    with pytest.raises(ValueError, match="PRNG key"):
        px.exact_update(INNER, INNER.init(params), grads, params, penalty, None, noise=0.1)
    tx = px.exact(INNER, noise=0.1, max_steps=1)
    state = tx.init(params)
    u1, s1 = tx.update(grads, state, params, penalty=penalty)
    u2, _ = tx.update(grads, state, params, penalty=penalty)
    jax.tree.map(np.testing.assert_array_equal, u1, u2)  # the same carried key: the same noise
    u3, _ = tx.update(grads, s1, params, penalty=penalty)
    assert not np.allclose(np.asarray(u1["w"]), np.asarray(u3["w"]))  # the key moves on
    with pytest.raises(ValueError, match="penalty"):
        tx.update(grads, state, params)
    with pytest.raises(ValueError, match="step_size"):
        px.exact(INNER, step_size=0.0)


def test_effective_step_size_is_the_learning_rate_for_sgd():
    lr = 0.1
    rng = np.random.default_rng(0)
    g = {"a": jnp.asarray(rng.uniform(0.5, 2.0, size=5) * rng.choice([-1, 1], size=5), jnp.float32)}
    g["b"] = jnp.asarray([0.7, 0.0], jnp.float32)  # a zero gradient: no step along it, P = 0
    params = jax.tree.map(jnp.zeros_like, g)
    sgd = optax.sgd(lr)
    updates, state = sgd.update(g, sgd.init(params), params)
    P = px.effective_step_size(state, params, g, updates)
    np.testing.assert_allclose(np.asarray(P["a"]), lr, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(P["b"]), [lr, 0.0], rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(px.sgd_preconditioner(lr)(state, params, g, updates)["a"]), np.float32(lr))


def _adam_by_hand(grads_seq, lr, b2, eps, max_norm=None):
    """lr_{t-1} / (sqrt(v_t / (1 - b2^t)) + eps) after t steps, v_t = b2 v_{t-1} + (1 - b2) g_t^2 (g_t clipped)."""
    v = 0.0
    for g in grads_seq:
        g = np.asarray(g, np.float64)
        if max_norm is not None:
            g = g * min(1.0, max_norm / np.linalg.norm(g))
        v = b2 * v + (1 - b2) * g**2
    t = len(grads_seq)
    step_lr = float(lr(t - 1)) if callable(lr) else lr
    return step_lr / (np.sqrt(v / (1 - b2**t)) + eps)


@pytest.mark.parametrize(
    "name", ["clip-adam", "nested-chain", "schedule"], ids=["clip-adam", "nested-chain", "scale_by_adam-schedule"]
)
def test_adam_preconditioner_is_lr_over_sqrt_v_hat_plus_eps(name):
    rng = np.random.default_rng(0)
    grads_seq = [{"w": jnp.asarray(rng.normal(size=6), jnp.float32)} for _ in range(3)]
    params = {"w": jnp.zeros(6, jnp.float32)}
    if name == "clip-adam":
        lr, b2, eps, clip = 1e-3, 0.999, 1e-8, 0.5
        inner = optax.chain(optax.clip_by_global_norm(clip), optax.adam(lr))
        precond = px.adam_preconditioner(lr)
    elif name == "nested-chain":
        lr, b2, eps, clip = 3e-4, 0.99, 1e-5, None
        inner = optax.chain(
            optax.identity(), optax.chain(optax.add_decayed_weights(0.0), optax.adam(lr, b2=b2, eps=eps))
        )
        precond = px.adam_preconditioner(lr, b2=b2, eps=eps)
    else:
        lr, b2, eps, clip = optax.linear_schedule(1e-2, 1e-3, 4), 0.999, 1e-8, None
        inner = optax.chain(optax.scale_by_adam(b2=b2, eps=eps), optax.scale_by_learning_rate(lr))
        precond = px.adam_preconditioner(lr, b2=b2, eps=eps)
    state = inner.init(params)
    for g in grads_seq:
        updates, state = inner.update(g, state, params)
    P = precond(state, params, grads_seq[-1], updates)
    want = _adam_by_hand([g["w"] for g in grads_seq], lr, b2, eps, clip)
    np.testing.assert_allclose(np.asarray(P["w"]), want, rtol=1e-5)


def test_adam_preconditioner_needs_exactly_one_adam_state():
    params = {"w": jnp.zeros(3)}
    for inner in (optax.sgd(0.1), optax.chain(optax.adam(1e-3), optax.adam(1e-3))):
        with pytest.raises(ValueError, match="ScaleByAdamState"):
            px.adam_preconditioner(1e-3)(inner.init(params), params, params, params)


def test_rms_preconditioner_is_lr_over_sqrt_v_plus_eps():
    lr, decay, eps = 1e-2, 0.9, 1e-6
    rng = np.random.default_rng(0)
    grads_seq = [{"w": jnp.asarray(rng.normal(size=4), jnp.float32)} for _ in range(2)]
    params = {"w": jnp.zeros(4, jnp.float32)}
    inner = optax.chain(optax.scale_by_rms(decay=decay, eps=eps, eps_in_sqrt=False), optax.scale(-lr))
    state = inner.init(params)
    v = 0.0
    for g in grads_seq:
        updates, state = inner.update(g, state, params)
        v = decay * v + (1 - decay) * np.asarray(g["w"], np.float64) ** 2
    P = px.rms_preconditioner(lr, eps=eps)(state, params, grads_seq[-1], updates)
    np.testing.assert_allclose(np.asarray(P["w"]), lr / (np.sqrt(v) + eps), rtol=1e-5)


# ---------------------------------------------------------------------------------------------
# the trainer: the exact update at large k (the regression)


def _check_finite(metrics):
    for m in metrics:
        bad = {k: v for k, v in m.items() if isinstance(v, float) and not np.isfinite(v)}
        assert not bad, bad


@pytest.mark.slow
def test_trainer_exact_mean_action_k10_hopper_trains_with_finite_metrics():
    import proxrl

    cfg = small_config(
        env="Hopper-v5",
        algo="pc-ppo",
        update="exact",
        proximity=ConstraintConfig(statistic="mean_action", anchor="ema", k=10.0),
    )
    result = proxrl.train(cfg)  # a ModelError (non-finite action) would raise here
    assert len(result.metrics) == 2
    _check_finite(result.metrics)
    for m in result.metrics:
        assert "proximity/inner_fallback" in m and 0.0 <= m["proximity/inner_fallback"] <= 1.0
        assert np.isfinite(m["losses/total"]) and np.isfinite(m["proximity/mean_action/distance"])


@pytest.mark.slow
def test_trainer_exact_entropy_k100_has_finite_total_loss():
    import proxrl

    cfg = small_config(
        algo="pc-ppo", update="exact", proximity=ConstraintConfig(statistic="entropy", anchor="ema", k=100.0)
    )
    result = proxrl.train(cfg)
    assert len(result.metrics) == 2
    _check_finite(result.metrics)
    for m in result.metrics:
        assert np.isfinite(m["losses/total"])
        assert "proximity/inner_fallback" in m
