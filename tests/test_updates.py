"""The fast (Algorithm 2) and exact (Algorithm 1) updates against the paper's equations.

Notation: ``loss = -L`` is what proxrl minimises, so eq. (2) theta_t + rho grad L is
theta_t - lr * grad(loss), and eq. (4) is theta_t - lr * (grad(loss) + k grad_theta d(f(anchor), f(theta))).
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from jax.flatten_util import ravel_pytree

import proxrl.proximity as px
from proxrl.algos.ppo import ppo_loss
from proxrl.batch import Batch, Rollout
from proxrl.config import ConstraintConfig, ExactConfig, PolicyConfig, PPOConfig, TrainConfig
from proxrl.distributions import gaussian_kl, gaussian_log_prob
from proxrl.learner import build_learner
from proxrl.onpolicy import make_update
from proxrl.updates.common import advance_anchors
from proxrl.updates.exact import exact_step
from proxrl.updates.fast import fast_objective, fast_step

OBS_DIM, ACT_DIM, B = 3, 2, 16
LOG_2PI_E = np.log(2.0 * np.pi * np.e)


def make_config(
    constraint=None,
    *,
    update="fast",
    exact=None,
    optimizer="adam",
    lr=3e-4,
    max_grad_norm=0.5,
    num_steps=8,
    num_minibatches=1,
):
    ppo = PPOConfig(
        num_steps=num_steps,
        num_minibatches=num_minibatches,
        num_epochs=2,
        optimizer=optimizer,
        learning_rate=lr,
        anneal_lr=False,
        max_grad_norm=max_grad_norm,
    )
    return TrainConfig(
        algo="ppo" if constraint is None else "pc-ppo",
        num_envs=2,
        total_steps=4 * 2 * num_steps,
        ppo=ppo,
        policy=PolicyConfig(hidden_sizes=(8,)),
        proximity=constraint if constraint is not None else ConstraintConfig(),
        update=update,
        exact=exact if exact is not None else ExactConfig(),
        progress=False,
    )


def build(constraint=None, **kw):
    """(model, step context, learner) of a tiny PPO / PC-PPO learner, through proxrl.learner.build_learner."""
    return build_learner(make_config(constraint, **kw), OBS_DIM, ACT_DIM)


def perturb(params, scale=0.2, seed=1, log_std_shift=0.0):
    leaves, treedef = jax.tree.flatten(params)
    keys = jax.random.split(jax.random.PRNGKey(seed), len(leaves))
    out = jax.tree.unflatten(
        treedef, [p + scale * jax.random.normal(k, p.shape) for k, p in zip(keys, leaves, strict=True)]
    )
    out["actor"]["params"]["log_std"] = out["actor"]["params"]["log_std"] + log_std_shift
    return out


def make_batch(model, params, seed=0, n=B):
    """A minibatch whose behaviour policy (and old values) come from perturbed params, so ratios != 1."""
    rng = np.random.default_rng(seed)
    obs = jnp.asarray(rng.normal(size=(n, OBS_DIM)), jnp.float32)
    actions = jnp.asarray(rng.normal(size=(n, ACT_DIM)), jnp.float32)
    old = perturb(params, 0.1, seed=seed + 100)
    mu, ls = model.dist(old, obs)
    values = model.value(old, obs)
    adv = jnp.asarray(rng.normal(size=(n,)), jnp.float32)
    return Batch(obs, actions, gaussian_log_prob(mu, ls, actions), values, adv, values + adv)


def to64(tree):
    return jax.tree.map(lambda x: jnp.asarray(x, jnp.float64) if jnp.issubdtype(x.dtype, jnp.floating) else x, tree)


def assert_trees_equal(a, b):
    jax.tree.map(np.testing.assert_array_equal, jax.tree.map(np.asarray, a), jax.tree.map(np.asarray, b))


def assert_trees_close(a, b, **kw):
    jax.tree.map(lambda x, y: np.testing.assert_allclose(np.asarray(x), np.asarray(y), **kw), a, b)


def ema_anchor_states(ctx, learner, obs):
    """Constraint states whose EMA anchor is 0.5 theta_a + 0.5 theta_b, both different from theta."""
    p_a = perturb(learner.params, 0.3, seed=7, log_std_shift=0.4)
    p_b = perturb(learner.params, 0.3, seed=8, log_std_shift=0.2)
    states = ctx.constraints.init(p_a, ctx.policy_fn, obs)
    _, auxes = ctx.constraints.penalty(states, p_b, ctx.policy_fn, obs)
    return advance_anchors(ctx, states, p_b, auxes, "step"), p_a, p_b


# ---------------------------------------------------------------------------------------------
# Fast update: gradient of the penalised loss = eq. (4)


def _hand_distance(stat, model, anchor_params, obs):
    """d(f(anchor), f(theta)) written directly from the network outputs (no proxrl.proximity)."""

    def d(p):
        (mu_a, ls_a), (mu, ls) = model.dist(anchor_params, obs), model.dist(p, obs)
        if stat == "entropy":
            return (jnp.mean(jnp.sum(ls_a + 0.5 * LOG_2PI_E, -1)) - jnp.mean(jnp.sum(ls + 0.5 * LOG_2PI_E, -1))) ** 2
        assert stat == "mean_action"
        return jnp.mean((mu_a - mu) ** 2)

    return d


def _central_differences(fn, params, h=1e-6):
    flat, unravel = ravel_pytree(params)
    eye = jnp.eye(flat.size, dtype=flat.dtype)
    f = jax.vmap(lambda x: fn(unravel(x)))
    return unravel((f(flat + h * eye) - f(flat - h * eye)) / (2 * h))


@pytest.mark.parametrize("stat", ["entropy", "mean_action"])
def test_fast_objective_gradient_is_eq4_by_finite_differences(stat):
    k = 0.5
    model, ctx, learner = build(ConstraintConfig(statistic=stat, anchor="ema", decay=0.5, k=k))
    batch = make_batch(model, learner.params)
    states, p_a, p_b = ema_anchor_states(ctx, learner, batch.obs)
    anchor = states[0].anchor.params
    # the EMA anchor 0.5 p_a + 0.5 p_b is neither theta nor either of its inputs
    assert_trees_close(anchor, jax.tree.map(lambda a, b: 0.5 * a + 0.5 * b, p_a, p_b), rtol=1e-6)

    def grads(params, states, batch):
        g_total = jax.grad(lambda p: fast_objective(ctx, p, states, batch)[0])(params)
        g_loss = jax.grad(lambda p: ctx.loss_fn(p, batch)[0])(params)
        g_d = _central_differences(_hand_distance(stat, model, states[0].anchor.params, batch.obs), params)
        return g_total, g_loss, g_d

    with jax.enable_x64(True):  # float64, so that central differences are accurate to ~1e-10
        g_total, g_loss, g_d = jax.jit(grads)(*to64((learner.params, states, batch)))
        assert g_total["actor"]["params"]["log_std"].dtype == jnp.float64
        expected = jax.tree.map(lambda gl, gd: gl + k * gd, g_loss, g_d)
        assert_trees_close(g_total, expected, rtol=1e-6, atol=1e-9)
        # the proximity term is a sizeable part of the gradient (so a wrong sign or k would fail)
        assert max(float(jnp.max(jnp.abs(x))) for x in jax.tree.leaves(g_d)) * k > 1e-3


def test_fast_entropy_gradient_is_the_hand_derived_formula():
    # entropy with a state-independent log-std: H = sum_i log_std_i + const, so dH/dlog_std_i = 1 and
    # d/dlog_std_i [k (H(theta) - H(anchor))^2] = 2 k (H(theta) - H(anchor)); no other parameter moves H.
    k = 0.5
    model, ctx, learner = build(ConstraintConfig(statistic="entropy", anchor="ema", decay=0.5, k=k))
    params = learner.params
    batch = make_batch(model, params)
    states, _, _ = ema_anchor_states(ctx, learner, batch.obs)
    g_total = jax.grad(lambda p: fast_objective(ctx, p, states, batch)[0])(params)
    g_loss = jax.grad(lambda p: ctx.loss_fn(p, batch)[0])(params)
    ls = np.asarray(params["actor"]["params"]["log_std"], np.float64)
    ls_anchor = np.asarray(states[0].anchor.params["actor"]["params"]["log_std"], np.float64)
    dh = ls.sum() - ls_anchor.sum()
    assert abs(dh) > 0.1
    diff = jax.tree.map(jnp.subtract, g_total, g_loss)
    np.testing.assert_allclose(np.asarray(diff["actor"]["params"]["log_std"]), 2 * k * dh, rtol=1e-5)
    diff["actor"]["params"]["log_std"] = jnp.zeros(ACT_DIM)
    assert max(float(jnp.max(jnp.abs(x))) for x in jax.tree.leaves(diff)) < 1e-7


def test_fast_step_with_sgd_is_eq4():
    k, lr = 0.5, 0.1
    model, ctx, learner = build(
        ConstraintConfig(statistic="entropy", anchor="ema", decay=0.5, k=k), optimizer="sgd", lr=lr, max_grad_norm=1e6
    )
    params = learner.params
    batch = make_batch(model, params)
    states, _, _ = ema_anchor_states(ctx, learner, batch.obs)
    new, _, _, _, _ = fast_step(ctx, params, learner.opt_state, states, batch, jax.random.PRNGKey(0))
    g_loss = jax.grad(lambda p: ctx.loss_fn(p, batch)[0])(params)
    expected = jax.tree.map(lambda p, g: p - lr * g, params, g_loss)
    ls, ls_anchor = params["actor"]["params"]["log_std"], states[0].anchor.params["actor"]["params"]["log_std"]
    grad_d = 2.0 * (jnp.sum(ls) - jnp.sum(ls_anchor))  # d/dlog_std_i of (H - H~)^2
    expected["actor"]["params"]["log_std"] = ls - lr * (g_loss["actor"]["params"]["log_std"] + k * grad_d)
    assert_trees_close(new, expected, rtol=1e-5, atol=1e-7)


# ---------------------------------------------------------------------------------------------
# k = 0 is the plain algorithm, bit for bit


# build_constraints leaves out a constraint whose k stays 0; a linear schedule from k = 0 to
# k_final > 0 keeps the penalty in the computation (k is 0 during the first iteration).
_K0_KEEP = dict(k=0.0, magnitude="linear", k_final=1.0)
K0_CONSTRAINTS = {
    "entropy": ConstraintConfig(statistic="entropy", anchor="ema", decay=0.9, k=0.0),
    "mean_action": ConstraintConfig(statistic="mean_action", anchor="ema", decay=0.9, k=0.0),
    "distribution": ConstraintConfig(
        statistic="distribution", distance="kl", anchor="previous", anchor_every="iteration", k=0.0
    ),
    "entropy-kept": ConstraintConfig(statistic="entropy", anchor="ema", decay=0.9, **_K0_KEEP),
    "mean_action-kept": ConstraintConfig(statistic="mean_action", anchor="ema", decay=0.9, **_K0_KEEP),
}


@pytest.mark.parametrize("name", list(K0_CONSTRAINTS))
def test_k_zero_fast_step_is_plain_ppo_bit_for_bit(name):
    model, ctx0, l0 = build(K0_CONSTRAINTS[name])
    _, ctxp, lp = build(None)
    assert len(ctx0.constraints.constraints) == (1 if name.endswith("-kept") else 0)
    assert_trees_equal(l0.params, lp.params)
    p0, o0, c0 = l0.params, l0.opt_state, l0.constraints
    pp, op, cp = lp.params, lp.opt_state, lp.constraints
    key = jax.random.PRNGKey(0)
    for i in range(3):
        batch = make_batch(model, l0.params, seed=i)
        p0, o0, c0, m0, _ = fast_step(ctx0, p0, o0, c0, batch, key)
        pp, op, cp, mp, _ = fast_step(ctxp, pp, op, cp, batch, key)
        assert_trees_equal(p0, pp)
        assert_trees_equal(o0, op)
        assert m0["losses/total"] == mp["losses/total"]
    assert not np.array_equal(p0["actor"]["params"]["log_std"], l0.params["actor"]["params"]["log_std"])


def _rollout(seed=0, T=8, N=2):
    rng = np.random.default_rng(seed)
    dones = np.zeros((T, N), np.float32)
    truncated = np.zeros((T, N), np.float32)
    dones[3, 0] = 1.0
    dones[5, 1] = truncated[5, 1] = 1.0
    final_obs = np.zeros((T, N, OBS_DIM), np.float32)
    final_obs[5, 1] = rng.normal(size=OBS_DIM)
    arrays = (
        rng.normal(size=(T, N, OBS_DIM)),
        rng.normal(size=(T, N, ACT_DIM)),
        rng.normal(size=(T, N)),
        dones,
        truncated,
        final_obs,
        rng.normal(size=(N, OBS_DIM)),
    )
    return Rollout(*(jnp.asarray(a, jnp.float32) for a in arrays))


@functools.cache
def _train_two_iterations(name):
    """Params and Adam state after 2 jitted iterations (GAE, 2 epochs x 2 minibatches, anchors, k)."""
    _, ctx, learner = build(K0_CONSTRAINTS[name] if name else None, num_minibatches=2)
    update = make_update(ctx, 0.99, 0.95)
    for it in range(2):
        learner, metrics = update(learner, _rollout(it))
    return jax.device_get((learner.params, learner.opt_state, metrics["losses/policy_loss"]))


@pytest.mark.parametrize("name", ["entropy", "mean_action"])
def test_k_zero_training_iteration_is_plain_ppo_bit_for_bit(name):
    params0, opt0, pl0 = _train_two_iterations(name)
    params, opt, pl = _train_two_iterations(None)
    assert_trees_equal(params0, params)
    assert_trees_equal(opt0, opt)
    assert pl0 == pl


# ---------------------------------------------------------------------------------------------
# f = pi(.|s), d = KL(pi_anchor || pi_theta), anchor = previous: KL-penalty PPO


def test_distribution_kl_previous_is_the_kl_penalty_ppo_loss():
    k = 0.3
    cfg = ConstraintConfig(statistic="distribution", distance="kl", anchor="previous", anchor_every="iteration", k=k)
    model, ctx, learner = build(cfg)
    old = learner.params
    batch = make_batch(model, old)
    states = ctx.constraints.init(old, ctx.policy_fn, batch.obs)
    new = perturb(old, 0.2, seed=3, log_std_shift=0.3)

    mu_o, ls_o = model.dist(old, batch.obs)
    kl_fn = lambda p: jnp.mean(gaussian_kl(mu_o, ls_o, *model.dist(p, batch.obs)))  # KL(pi_old || pi_theta)
    kl = float(kl_fn(new))
    penalty = float(ctx.constraints.penalty(states, new, ctx.policy_fn, batch.obs)[0])
    assert penalty == pytest.approx(k * kl, rel=1e-5)
    # the direction matters: KL(pi_theta || pi_old) is measurably different
    kl_reverse = float(jnp.mean(gaussian_kl(*model.dist(new, batch.obs), mu_o, ls_o)))
    assert abs(kl - kl_reverse) > 0.05 * kl

    ppo_cfg = make_config(cfg).ppo
    kl_ppo = lambda p: ppo_loss(model, p, batch, ppo_cfg)[0] + k * kl_fn(p)
    assert float(fast_objective(ctx, new, states, batch)[0]) == pytest.approx(float(kl_ppo(new)), rel=1e-5)
    g = jax.grad(lambda p: fast_objective(ctx, p, states, batch)[0])(new)
    assert_trees_close(g, jax.grad(kl_ppo)(new), rtol=1e-4, atol=1e-6)


@pytest.mark.filterwarnings("ignore:.*makes the penalty's gradient zero")
def test_previous_anchor_per_step_follows_the_iterate():
    cfg = ConstraintConfig(statistic="distribution", distance="kl", anchor="previous", anchor_every="step", k=0.3)
    model, ctx, learner = build(cfg)
    batch = make_batch(model, learner.params)
    new, _, states, _, _ = fast_step(
        ctx, learner.params, learner.opt_state, learner.constraints, batch, jax.random.PRNGKey(0)
    )
    assert_trees_equal(states[0].anchor.params, new)


# ---------------------------------------------------------------------------------------------
# f = theta (every parameter), d = squared, anchor = previous per iteration: an L2 pull to the last iterate


def _l2_pull(ctx, k, update):
    """``ctx`` with the one constraint k * mean((theta~ - theta)^2) over all n parameters, theta~ the last iterate."""

    def policy_fn(params, obs):
        del obs
        return px.PolicyOutput(mean=ravel_pytree(params)[0])

    con = px.constraint("mean_action", "squared", px.anchors.previous(), k=k, name="l2")
    return dataclasses.replace(
        ctx,
        policy_fn=policy_fn,
        constraints=px.combine(con),
        anchor_every=("iteration",),
        update=update,
        exact={"max_steps": 100},  # the keyword settings of px.exact_update
    )


@pytest.mark.parametrize("update", ["fast", "exact"])
def test_l2_pull_to_the_last_iterate_with_sgd(update):
    # fast: eq. (4), theta_t - lr (grad loss + 2 k (theta_t - theta~) / n);
    # exact: argmin ||theta - z||^2 / (2 lr) + (k / n) ||theta - theta~||^2 = (z + c theta~) / (1 + c), c = 2 k lr / n
    k, lr = 50.0, 0.05
    model, ctx, learner = build(**_exact(1.0), optimizer="sgd", lr=lr, max_grad_norm=1e6)
    ctx = _l2_pull(ctx, k, update)
    params = learner.params
    flat, unravel = ravel_pytree(params)
    n = flat.size
    batch = make_batch(model, params)
    anchor = perturb(params, 0.05, seed=4)
    states = ctx.constraints.init(anchor, ctx.policy_fn, batch.obs)
    step = fast_step if update == "fast" else exact_step
    new, _, new_states, metrics, _ = step(ctx, params, learner.opt_state, states, batch, jax.random.PRNGKey(0))
    g = ravel_pytree(jax.grad(lambda p: ctx.loss_fn(p, batch)[0])(params))[0]
    a = ravel_pytree(anchor)[0]
    if update == "fast":
        expected = flat - lr * (g + 2 * k * (flat - a) / n)
    else:
        c = 2 * k * lr / n
        assert c < 1  # the fixed-point iteration contracts
        expected = (flat - lr * g + c * a) / (1 + c)
        assert float(metrics["proximity/inner_fallback"]) == 0.0  # a contraction: no L-BFGS
    assert_trees_close(new, unravel(expected), rtol=1e-5, atol=1e-6)
    # the pull is a sizeable part of the step, and per-iteration anchors do not move within the iteration
    assert float(jnp.max(jnp.abs(expected - (flat - lr * g)))) > 1e-3
    assert_trees_equal(new_states[0].anchor.params, anchor)
    assert float(metrics["proximity/l2/distance"]) == pytest.approx(float(jnp.mean((a - flat) ** 2)), rel=1e-5)


@pytest.mark.parametrize("update", ["fast", "exact"])
def test_l2_pull_anchor_is_the_last_iterate_after_an_iteration(update):
    _, ctx, learner = build(**_exact(1.0), optimizer="sgd", lr=0.05, max_grad_norm=1e6)
    ctx = _l2_pull(ctx, 50.0, update)
    obs = jnp.zeros((4, OBS_DIM))
    learner = learner._replace(constraints=ctx.constraints.init(perturb(learner.params, 0.05), ctx.policy_fn, obs))
    learner, metrics = make_update(ctx, 0.99, 0.95)(learner, _rollout(0))
    assert_trees_equal(learner.constraints[0].anchor.params, learner.params)
    assert np.isfinite(float(metrics["proximity/l2/distance"])) and float(metrics["proximity/l2/distance"]) > 0


# ---------------------------------------------------------------------------------------------
# Exact update (Algorithm 1)


def _exact(k=0.0, statistic="entropy", anchor="ema", **exact):
    """build() arguments of an exact-update run with one constraint; k = 0 gets a schedule that keeps the
    constraint (and so the exact step) in the update."""
    magnitude = dict(magnitude="linear", k_final=1.0) if k == 0 else {}
    constraint = ConstraintConfig(statistic=statistic, anchor=anchor, decay=0.5, k=k, **magnitude)
    return dict(constraint=constraint, update="exact", exact=ExactConfig(**exact))


@pytest.mark.parametrize("noise", [0.0, 0.5], ids=["no-noise", "noise"])
def test_exact_step_k_zero_sgd_is_plain_gradient_ascent_eq2(noise):
    # with k = 0, U's maximiser is z = theta_t + rho grad L; the inner loop (step 1.0) reaches it from any start
    lr = 0.05
    model, ctx, learner = build(**_exact(0.0, noise=noise), optimizer="sgd", lr=lr, max_grad_norm=1e6)
    assert ctx.update == "exact" and ctx.exact["noise"] == noise
    params = learner.params
    batch = make_batch(model, params)
    new, _, _, metrics, _ = exact_step(
        ctx, params, learner.opt_state, learner.constraints, batch, jax.random.PRNGKey(1)
    )
    g = jax.grad(lambda p: ctx.loss_fn(p, batch)[0])(params)
    assert_trees_close(new, jax.tree.map(lambda p, gg: p - lr * gg, params, g), rtol=1e-5, atol=1e-6)
    assert float(optax.tree.norm(jax.tree.map(jnp.subtract, new, params))) > 1e-3
    assert float(metrics["proximity/inner_steps"]) <= 3


def test_exact_step_k_zero_adam_is_the_adam_step():
    lr = 0.01
    model, ctx, learner = build(**_exact(0.0), optimizer="adam", lr=lr, max_grad_norm=1e6)
    assert len(ctx.constraints.constraints) == 1 and ctx.update == "exact"
    params = learner.params
    batch = make_batch(model, params)
    args = (params, learner.opt_state, learner.constraints, batch, jax.random.PRNGKey(1))
    new_exact, opt_exact, _, _, _ = exact_step(ctx, *args)
    new_fast, opt_fast, _, _, _ = fast_step(ctx, *args)
    assert_trees_close(new_exact, new_fast, rtol=1e-6, atol=1e-7)
    assert_trees_equal(opt_exact, opt_fast)
    # and by hand: the first Adam step is -lr * g / (|g| + eps) (m_hat = g, v_hat = g^2)
    g = jax.grad(lambda p: ctx.loss_fn(p, batch)[0])(params)
    eps = make_config().ppo.adam_eps
    assert_trees_close(
        new_exact, jax.tree.map(lambda p, gg: p - lr * gg / (jnp.abs(gg) + eps), params, g), rtol=1e-5, atol=1e-6
    )


@pytest.mark.parametrize("optimizer", ["sgd", "adam"])
def test_exact_step_with_a_linear_statistic_solves_eq3_in_closed_form(optimizer):
    """f = log_std (state-independent: linear in theta), d = squared over A dims, so on each log_std
    coordinate U is quadratic: minimise (theta - z)^2 / (2 P) + (k / A)(theta - a)^2, whose solution is
    theta = (z + c a) / (1 + c) with c = 2 k P / A; every other parameter ends at z (eq. (2) / the Adam step).
    P = lr for SGD and lr / (|g| + eps) on the first Adam step."""
    k, lr = 2.0, 0.05
    model, ctx, learner = build(
        **_exact(k, statistic="log_std", max_steps=100, tol=1e-7), optimizer=optimizer, lr=lr, max_grad_norm=1e6
    )
    params = learner.params
    batch = make_batch(model, params)
    anchor_params = perturb(params, 0.0, log_std_shift=np.array([0.5, -0.7]))
    states = ctx.constraints.init(anchor_params, ctx.policy_fn, batch.obs)
    new, _, _, metrics, _ = exact_step(ctx, params, learner.opt_state, states, batch, jax.random.PRNGKey(1))

    g = jax.grad(lambda p: ctx.loss_fn(p, batch)[0])(params)
    if optimizer == "sgd":
        z = jax.tree.map(lambda p, gg: p - lr * gg, params, g)
        P = jnp.full((ACT_DIM,), lr)
    else:
        eps = make_config().ppo.adam_eps
        z = jax.tree.map(lambda p, gg: p - lr * gg / (jnp.abs(gg) + eps), params, g)
        P = lr / (jnp.abs(g["actor"]["params"]["log_std"]) + eps)
    c = 2.0 * k * P / ACT_DIM
    assert float(jnp.max(c)) < 0.9  # the inner fixed-point iteration (step 1.0) contracts by c
    a = anchor_params["actor"]["params"]["log_std"]
    expected = jax.tree.map(lambda x: x, z)
    expected["actor"]["params"]["log_std"] = (z["actor"]["params"]["log_std"] + c * a) / (1.0 + c)
    assert_trees_close(new, expected, rtol=1e-5, atol=1e-6)
    # the proximity term did pull log_std towards the anchor, away from z
    pulled = np.abs(np.asarray(new["actor"]["params"]["log_std"] - z["actor"]["params"]["log_std"]))
    assert pulled.min() > 1e-3
    assert float(metrics["proximity/inner_steps"]) < 100


def _quadratic_problem():
    rng = np.random.default_rng(0)
    a = {"u": rng.normal(size=3), "v": rng.normal(size=(2, 1))}
    z = {"u": rng.normal(size=3), "v": rng.normal(size=(2, 1))}
    theta0 = {"u": np.zeros(3), "v": np.zeros((2, 1))}
    f32 = lambda t: jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), t)
    flat = lambda t: np.concatenate([np.ravel(t["u"]), np.ravel(t["v"])]).astype(np.float64)
    return f32(a), f32(z), f32(theta0), flat


def test_proximal_map_converges_to_the_closed_form_of_a_quadratic_u():
    # penalty(theta) = k (a^T theta - c)^2 with P = rho I: minimise ||theta - z||^2 / (2 rho) + penalty, i.e.
    # (I + 2 rho k a a^T) theta = z + 2 rho k c a
    k, c, rho = 1.5, 0.7, 0.4
    a, z, theta0, flat = _quadratic_problem()
    dot = lambda t: jnp.sum(a["u"] * t["u"]) + jnp.sum(a["v"] * t["v"])
    penalty = lambda t: k * (dot(t) - c) ** 2
    precond = jax.tree.map(lambda x: jnp.full_like(x, rho), z)
    av, zv = flat(a), flat(z)
    expected = np.linalg.solve(np.eye(5) + 2 * rho * k * np.outer(av, av), zv + 2 * rho * k * c * av)
    lam_max = 1 + 2 * rho * k * av @ av
    step = 1.0 / lam_max  # converges for step * lam_max < 2
    theta, info = px.proximal_map(penalty, z, precond, theta0, step_size=step, tol=1e-7, max_steps=2000)
    np.testing.assert_allclose(flat(jax.tree.map(np.asarray, theta)), expected, rtol=1e-4, atol=1e-5)
    assert int(info.inner_steps) < 2000 and float(info.change) <= 1e-7
    assert float(info.fallback) == 0.0  # with step 1 / lambda_max the residual never grows
    assert np.abs(expected - zv).max() > 0.1  # the penalty moved the solution away from z


def test_proximal_map_with_a_diagonal_preconditioner():
    # (P^-1 + 2 k a a^T) theta = P^-1 z + 2 k c a
    k, c = 1.0, -0.5
    a, z, theta0, flat = _quadratic_problem()
    P = {"u": jnp.array([0.1, 0.5, 0.3]), "v": jnp.array([[0.2], [0.05]])}
    dot = lambda t: jnp.sum(a["u"] * t["u"]) + jnp.sum(a["v"] * t["v"])
    penalty = lambda t: k * (dot(t) - c) ** 2
    av, zv, Pv = flat(a), flat(z), flat(P)
    expected = np.linalg.solve(np.diag(1 / Pv) + 2 * k * np.outer(av, av), zv / Pv + 2 * k * c * av)
    theta, info = px.proximal_map(penalty, z, P, theta0, step_size=0.5, tol=1e-7, max_steps=2000)
    np.testing.assert_allclose(flat(jax.tree.map(np.asarray, theta)), expected, rtol=1e-4, atol=1e-5)
    assert int(info.inner_steps) < 2000


def test_proximal_map_stops_at_max_steps():
    a, z, theta0, _ = _quadratic_problem()
    precond = jax.tree.map(jnp.ones_like, z)
    theta, info = px.proximal_map(
        lambda t: jnp.sum(t["u"] ** 2), z, precond, theta0, step_size=0.1, tol=1e-12, max_steps=3
    )
    assert int(info.inner_steps) == 3 and float(info.fallback) == 0.0
    # three steps of theta <- theta - 0.1 (theta - z) from 0 on v (no penalty there): (1 - 0.9^3) z
    np.testing.assert_allclose(np.asarray(theta["v"]), (1 - 0.9**3) * np.asarray(z["v"]), rtol=1e-5)


def test_exact_noise_changes_the_start_and_is_reproducible_for_a_key():
    s, sigma = 0.1, 0.1
    noisy = build(**_exact(0.5, noise=sigma, max_steps=1, step_size=s), optimizer="sgd", lr=0.05)
    clean = build(**_exact(0.5, noise=0.0, max_steps=1, step_size=s), optimizer="sgd", lr=0.05)
    model, ctx_n, learner = noisy
    _, ctx_c, learner_c = clean
    assert_trees_equal(learner.params, learner_c.params)
    batch = make_batch(model, learner.params)
    states, _, _ = ema_anchor_states(ctx_n, learner, batch.obs)
    args = (learner.params, learner.opt_state, states, batch)
    r1, _, _, m1, _ = exact_step(ctx_n, *args, jax.random.PRNGKey(5))
    r2, _, _, _, _ = exact_step(ctx_n, *args, jax.random.PRNGKey(5))
    r3, _, _, _, _ = exact_step(ctx_n, *args, jax.random.PRNGKey(6))
    r0, _, _, _, _ = exact_step(ctx_c, *args, jax.random.PRNGKey(5))
    assert float(m1["proximity/inner_steps"]) == 1.0
    assert_trees_equal(r1, r2)
    v1, v2, v3, v0 = (ravel_pytree(r)[0] for r in (r1, r2, r3, r0))
    assert not np.allclose(v1, v0) and not np.allclose(v1, v3)
    # one inner step theta0 - s [(theta0 - z) + P k grad d(theta0)] from theta0 = theta_t + noise: the
    # noise survives scaled by (1 - s) (plus the tiny change of the penalty gradient); its std is sigma
    est = np.asarray(v1 - v0, np.float64) / (1 - s)
    assert abs(est.std() / sigma - 1) < 0.3  # ~90 parameters: SE of the std ~ 7 %


def test_step_returns_each_constraints_distance_typed():
    """k's update reads the distances from the step's typed result, not from a metric by name: they are the
    constraints' own ``ConstraintAux.distance`` at the step's parameters."""
    cfg = dataclasses.replace(
        make_config(ConstraintConfig(k=0.5, decay=0.9)),
        extra_constraints=(ConstraintConfig(statistic="log_std", distance="absolute", k=0.1),),
    )
    model, ctx, learner = build_learner(cfg, OBS_DIM, ACT_DIM)
    params = perturb(learner.params)  # away from the anchors, so that the distances are not 0
    batch = make_batch(model, params)
    out = fast_step(ctx, params, learner.opt_state, learner.constraints, batch, jax.random.PRNGKey(0))
    _, auxes = ctx.constraints.penalty(learner.constraints, params, ctx.policy_fn, batch.obs)
    assert len(out.distances) == 2
    for got, aux in zip(out.distances, auxes, strict=True):
        assert float(got) == float(aux.distance) > 0
