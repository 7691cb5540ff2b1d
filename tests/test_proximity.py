"""The proximity framework: statistics f, distances d, anchors theta~, magnitudes k, and validation."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import proxrl.proximity as px
from proxrl.config import ConfigError, ConstraintConfig, TrainConfig, validate
from proxrl.learner import build_constraints
from proxrl.nets import ActorCritic
from proxrl.proximity import PolicyOutput, distances, statistics
from proxrl.proximity.anchors import ParamsAnchorState
from proxrl.updates.common import StepContext, advance_anchors

OBS_DIM, ACT_DIM = 3, 2
MODELS = {
    "fixed_std": ActorCritic(OBS_DIM, ACT_DIM, hidden=(8,)),
    "state_std": ActorCritic(OBS_DIM, ACT_DIM, hidden=(8,), state_dependent_std=True),
}
# the built-in entries: other test modules register their own (the placebo's) in the same registries
STATISTICS = sorted(n for n, s in statistics.REGISTRY.items() if s.fn.__module__ == "proxrl.formulas.statistics")
DISTANCES = sorted(n for n, d in distances.REGISTRY.items() if d.fn.__module__ == "proxrl.formulas.distances")
ELEMENTWISE = ["squared", "absolute", "huber", "inverse_huber"]


def _obs(n=6, seed=0):
    return jnp.asarray(np.random.default_rng(seed).normal(size=(n, OBS_DIM)), jnp.float32)


def _perturb(params, scale=0.1, seed=1):
    leaves, treedef = jax.tree.flatten(params)
    keys = jax.random.split(jax.random.PRNGKey(seed), len(leaves))
    return jax.tree.unflatten(
        treedef, [p + scale * jax.random.normal(k, p.shape) for k, p in zip(keys, leaves, strict=True)]
    )


def _compatible(stat_name, dist_name):
    return (statistics.REGISTRY[stat_name].kind == "distribution") == distances.REGISTRY[dist_name].needs_distribution


def _cases():
    """(model, statistic, distance, anchor): every compatible statistic x distance on the fixed-std
    model, with a parameter anchor ('previous' and 'ema' share one code path while anchor = theta) and,
    for the statistics that are not per state, the statistic EMA; squared and kl also on the
    state-dependent-std model."""
    for s, d in itertools.product(STATISTICS, DISTANCES):
        if not _compatible(s, d):
            continue
        anchors = ["ema"] + ([] if statistics.REGISTRY[s].per_state else ["ema_statistic"])
        models = ["fixed_std"] + (["state_std"] if d in ("squared", "kl") else [])
        for m, a in itertools.product(models, anchors):
            yield m, s, d, a


CASES = list(_cases())


def _constraints(cfgs, model=MODELS["fixed_std"], num_iterations=1):
    """The ConstraintSet of ``cfgs`` (and each one's anchor_every), as the trainer builds it."""
    return build_constraints(cfgs, model, num_iterations)


def _ctx(cs, every):
    """A step context holding only what advance_anchors reads."""
    return StepContext(
        model=None, loss_fn=None, policy_fn=None, tx=None, schedule=None, constraints=cs, anchor_every=every
    )


def test_the_combination_table_is_what_validation_accepts():
    # every scalar/vector statistic x the 4 elementwise distances + distribution x kl
    builtin = {"entropy", "mean_action", "log_std", "std", "value", "value_variance", "marginal_action_entropy"}
    assert builtin | {"distribution"} <= set(STATISTICS) and set(DISTANCES) >= {*ELEMENTWISE, "kl"}
    n_stat = sum(statistics.REGISTRY[s].kind != "distribution" for s in STATISTICS)
    n_dist = sum(not distances.REGISTRY[d].needs_distribution for d in DISTANCES)
    n_pairs = n_stat * n_dist + (len(STATISTICS) - n_stat) * (len(DISTANCES) - n_dist)
    assert len({(s, d) for _, s, d, _ in CASES}) == n_pairs  # 7 x 4 + 1 x 1 = 29 with the built-in ones
    model = MODELS["fixed_std"]
    for s, d in itertools.product(STATISTICS, DISTANCES):
        cfg = ConstraintConfig(statistic=s, distance=d)
        if _compatible(s, d):
            cs, _ = _constraints([cfg], model)
            assert len(cs.constraints) == 1
        else:
            with pytest.raises(ConfigError, match=r"proximity\.distance"):
                _constraints([cfg], model)


def _max_abs(tree):
    return max(float(jnp.max(jnp.abs(g))) for g in jax.tree.leaves(tree))


def _penalty_at_anchor(model, stat, dist, anchor):
    """The penalty function of one constraint whose anchor is theta itself, and theta."""
    params = model.init(jax.random.PRNGKey(0))
    obs = _obs()
    cfg = ConstraintConfig(statistic=stat, distance=dist, anchor=anchor, decay=0.5, k=0.7)
    cs, _ = _constraints([cfg], model)
    (c,) = cs.constraints
    state = c.init(params, model.outputs, obs)
    if anchor == "ema_statistic":
        # one statistic update: the debiased EMA is then f(theta) itself (decay 0.5: exactly)
        _, aux = c.penalty(state, params, model.outputs, obs)
        state = c.update_anchor(state, params, aux)
        assert int(state.anchor.count) == 1
    f = c.statistic(model.outputs(params, obs))
    assert float(c.distance(f, f)) == 0.0
    return (lambda p: c.penalty(state, p, model.outputs, obs)[0]), params


@pytest.mark.parametrize("model_name, stat, dist, anchor", CASES)
def test_distance_is_zero_with_zero_gradient_at_the_anchor(model_name, stat, dist, anchor):
    penalty_fn, params = _penalty_at_anchor(MODELS[model_name], stat, dist, anchor)
    assert abs(float(penalty_fn(params))) < 1e-7
    assert _max_abs(jax.grad(penalty_fn)(params)) < 1e-7
    # not vacuous: away from the anchor the penalty and its gradient are non-zero
    moved = _perturb(params)
    assert float(penalty_fn(moved)) > 1e-7
    assert _max_abs(jax.grad(penalty_fn)(moved)) > 1e-6


@pytest.mark.parametrize("dist", ELEMENTWISE)
def test_elementwise_distances_have_zero_gradient_in_b_at_b_equals_a(dist):
    # |x| has no derivative at 0 and jnp.abs picks 1 there: the distances must pick 0 (a subgradient)
    a = jnp.array([0.3, -1.0, 2.0])
    np.testing.assert_array_equal(np.asarray(jax.grad(distances.get(dist), argnums=1)(a, a)), 0.0)
    # and away from b = a the gradient has the sign of b - a
    g = jax.grad(distances.get(dist), argnums=1)(a, a + jnp.array([0.5, -0.5, 0.5]))
    np.testing.assert_array_equal(np.sign(np.asarray(g)), [1.0, -1.0, 1.0])


# ---------------------------------------------------------------------------------------------
# distances against hand values

A = jnp.zeros(4)
B = jnp.array([0.5, -2.0, 1.0, 3.0])  # |a - b| = [0.5, 2, 1, 3]


@pytest.mark.parametrize(
    "name, kwargs, expected",
    [
        # mean([0.25, 4, 1, 9]) = 14.25 / 4
        ("squared", {}, 3.5625),
        # mean([0.5, 2, 1, 3]) = 6.5 / 4
        ("absolute", {}, 1.625),
        # delta 1: [0.5^2/2, 1*(2-0.5), 1^2/2, 1*(3-0.5)] = [0.125, 1.5, 0.5, 2.5] -> 4.625 / 4
        ("huber", {"delta": 1.0}, 1.15625),
        # delta 0.5: [0.125, 0.5*(2-0.25), 0.5*(1-0.25), 0.5*(3-0.25)] = [0.125, 0.875, 0.375, 1.375] -> 2.75 / 4
        ("huber", {"delta": 0.5}, 0.6875),
        # |x| <= 1: |x|; beyond: x^2/2 + 1/2: [0.5, 2.5, 1, 5] -> 9 / 4
        ("inverse_huber", {}, 2.25),
    ],
)
def test_elementwise_distances_literal_values(name, kwargs, expected):
    d = distances.get(name, **kwargs)
    assert float(d(A, B)) == pytest.approx(expected, rel=1e-6)
    assert float(d(B, A)) == pytest.approx(expected, rel=1e-6)  # all are symmetric


def _ref(name, x, delta=1.0):
    x = np.abs(x)
    return {
        "squared": x**2,
        "absolute": x,
        "huber": np.where(x <= delta, 0.5 * x**2, delta * (x - 0.5 * delta)),
        "inverse_huber": np.where(x <= 1.0, x, 0.5 * x**2 + 0.5),
    }[name].mean()


@pytest.mark.parametrize("name", ELEMENTWISE)
def test_elementwise_distances_match_numpy_on_a_matrix(name):
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 5, 3)) * 2.0
    d = distances.get(name, delta=0.7) if name == "huber" else distances.get(name)
    got = d(jnp.asarray(a), jnp.asarray(b))
    np.testing.assert_allclose(float(got), _ref(name, a - b, delta=0.7), rtol=1e-5)


def test_huber_delta_of_the_config_reaches_the_distance():
    cs, _ = _constraints([ConstraintConfig(distance="huber", huber_delta=0.5)])
    assert float(cs.constraints[0].distance(A, B)) == pytest.approx(0.6875, rel=1e-6)


def test_inverse_huber_is_continuous_at_one():
    d = distances.get("inverse_huber")
    lo, hi = float(d(jnp.zeros(1), jnp.array([1.0]))), float(d(jnp.zeros(1), jnp.array([1.0 + 1e-6])))
    assert lo == pytest.approx(1.0) and hi == pytest.approx(1.0, abs=1e-5)


def test_kl_distance_literal_value_and_direction():
    # anchor p = N(0, 1), current q = N(1, e^2) in 1D, two identical states:
    # KL(p || q) = log e + (1 + 1) / (2 e^2) - 1/2 = 1/2 + e^-2;  KL(q || p) = -1 + (e^2 + 1)/2 - 1/2 = e^2 / 2 - 1
    p = PolicyOutput(mean=jnp.zeros((2, 1)), log_std=jnp.zeros((2, 1)))
    q = PolicyOutput(mean=jnp.ones((2, 1)), log_std=jnp.ones((2, 1)))
    assert float(distances.kl(p, q)) == pytest.approx(0.5 + np.exp(-2.0), rel=1e-6)
    assert float(distances.kl(q, p)) == pytest.approx(np.exp(2.0) / 2 - 1.0, rel=1e-6)


def test_kl_distance_averages_over_states_and_sums_over_action_dims():
    # state 1: two dims, each KL(N(0,1) || N(1,1)) = 1/2 -> 1.0; state 2: identical -> 0; mean 0.5
    p = PolicyOutput(mean=jnp.zeros((2, 2)), log_std=jnp.zeros((2, 2)))
    q = PolicyOutput(mean=jnp.array([[1.0, 1.0], [0.0, 0.0]]), log_std=jnp.zeros((2, 2)))
    assert float(distances.kl(p, q)) == pytest.approx(0.5, rel=1e-6)


# ---------------------------------------------------------------------------------------------
# anchors


def _params_pair():
    model = MODELS["fixed_std"]
    return model, model.init(jax.random.PRNGKey(0)), model.init(jax.random.PRNGKey(1))


def test_ema_with_decay_zero_equals_previous():
    _, p0, p1 = _params_pair()
    ema, prev = px.anchors.ema(0.0), px.anchors.previous()
    s_ema = ema.update(ema.init(p0, None), p1, None)
    s_prev = prev.update(prev.init(p0, None), p1, None)
    jax.tree.map(np.testing.assert_array_equal, s_ema.params, s_prev.params)
    jax.tree.map(np.testing.assert_array_equal, s_ema.params, p1)


@pytest.mark.filterwarnings("ignore:.*makes the penalty's gradient zero")
def test_ema_with_decay_zero_equals_previous_through_the_constraints():
    model, p0, p1 = _params_pair()
    obs = _obs()
    cs, every = _constraints([ConstraintConfig(anchor="ema", decay=0.0), ConstraintConfig(anchor="previous")], model)
    states = cs.init(p0, model.outputs, obs)
    _, auxes = cs.penalty(states, p1, model.outputs, obs)
    states = advance_anchors(_ctx(cs, every), states, p1, auxes, "step")
    jax.tree.map(np.testing.assert_array_equal, states[0].anchor.params, states[1].anchor.params)
    _, auxes = cs.penalty(states, p0, model.outputs, obs)
    metrics = cs.metrics(auxes)
    assert metrics["proximity/entropy/distance"] == metrics["proximity/entropy_1/distance"]


def test_ema_update_is_the_hand_formula():
    # decay 0.9: anchor 1.0 and param 3.0 -> 0.9 * 1 + 0.1 * 3 = 1.2; then with param -1 -> 0.9 * 1.2 - 0.1 = 0.98
    a = px.anchors.ema(0.9)
    s = a.init({"w": jnp.array([1.0, 2.0])}, None)
    s = a.update(s, {"w": jnp.array([3.0, 2.0])}, None)
    np.testing.assert_allclose(np.asarray(s.params["w"]), [1.2, 2.0], rtol=1e-6)
    s = a.update(s, {"w": jnp.array([-1.0, 0.0])}, None)
    np.testing.assert_allclose(np.asarray(s.params["w"]), [0.98, 1.8], rtol=1e-6)


def test_ema_anchor_init_is_a_copy_of_theta0():
    _, p0, _ = _params_pair()
    s = px.anchors.ema(0.9).init(p0, None)
    assert isinstance(s, ParamsAnchorState) and s._fields == ("params",)
    jax.tree.map(np.testing.assert_array_equal, s.params, p0)
    assert all(x is not y for x, y in zip(jax.tree.leaves(s.params), jax.tree.leaves(p0), strict=True))


def test_statistic_ema_zero_debiasing_over_three_updates():
    # decay 0.5, statistics 1, 2, 4:
    #   m1 = 0.5 * 1 = 0.5;  m2 = 0.5 * 0.5 + 0.5 * 2 = 1.25;  m3 = 0.5 * 1.25 + 0.5 * 4 = 2.625
    #   debiased: m1 / 0.5 = 1;  m2 / 0.75 = 5/3;  m3 / 0.875 = 3
    a = px.anchors.ema_statistic(0.5)
    s = a.init(None, jnp.asarray(0.0))
    current = jnp.asarray(123.0)
    assert float(a.statistic(s, None, current)) == 123.0  # before any update: the current statistic
    expected_m, expected_f = [0.5, 1.25, 2.625], [1.0, 5.0 / 3.0, 3.0]
    for x, m, f in zip([1.0, 2.0, 4.0], expected_m, expected_f, strict=True):
        s = a.update(s, None, jnp.asarray(x))
        assert float(s.mean) == pytest.approx(m, rel=1e-6)
        assert float(a.statistic(s, None, current)) == pytest.approx(f, rel=1e-6)
    assert int(s.count) == 3


def test_statistic_ema_through_the_constraint_with_the_entropy_statistic():
    # with state-independent log-std = c in both dims, entropy = 2 c + log(2 pi e)
    model = MODELS["fixed_std"]
    obs = _obs()
    params = model.init(jax.random.PRNGKey(0))
    cs, _ = _constraints([ConstraintConfig(statistic="entropy", anchor="ema_statistic", decay=0.8)], model)
    (c,) = cs.constraints
    state = c.init(params, model.outputs, obs)

    def with_log_std(v):
        p = jax.tree.map(lambda x: x, params)
        p["actor"]["params"]["log_std"] = jnp.full((ACT_DIM,), v, jnp.float32)
        return p

    h = lambda v: 2.0 * v + np.log(2.0 * np.pi * np.e)
    m = 0.0
    for n, v in enumerate([0.0, -0.5, 0.3], start=1):
        _, aux = c.penalty(state, with_log_std(v), model.outputs, obs)
        assert float(aux.statistic) == pytest.approx(h(v), rel=1e-6)
        state = c.update_anchor(state, with_log_std(v), aux)
        m = 0.8 * m + 0.2 * h(v)
        metrics = c.metrics(c.penalty(state, with_log_std(1.0), model.outputs, obs)[1])
        anchor = m / (1 - 0.8**n)
        assert float(metrics["proximity/entropy/anchor"]) == pytest.approx(anchor, rel=1e-5)
        assert float(metrics["proximity/entropy/distance"]) == pytest.approx((h(1.0) - anchor) ** 2, rel=1e-5)


@pytest.mark.filterwarnings("ignore:.*makes the penalty's gradient zero")
@pytest.mark.parametrize("anchor", ["ema", "previous"])
def test_parameter_anchors_receive_no_gradient(anchor):
    model, p0, p1 = _params_pair()
    obs = _obs()
    cs, _ = _constraints([ConstraintConfig(statistic="distribution", distance="kl", anchor=anchor)], model)
    (c,) = cs.constraints
    state = c.init(p0, model.outputs, obs)

    def penalty_of_anchor(anchor_params, k):
        s = state._replace(anchor=ParamsAnchorState(anchor_params), magnitude=state.magnitude._replace(k=k))
        return c.penalty(s, p1, model.outputs, obs)[0]

    value = float(penalty_of_anchor(p0, state.k))
    assert value > 1e-6  # the penalty does depend on the anchor ...
    assert float(penalty_of_anchor(p1, state.k)) == 0.0
    g_anchor, g_k = jax.grad(penalty_of_anchor, argnums=(0, 1))(p0, state.k)
    assert _max_abs(g_anchor) == 0.0  # ... but no gradient flows into it
    assert float(g_k) == 0.0  # nor into k, which is set by its schedule, not trained


def test_statistic_anchor_receives_no_gradient():
    model = MODELS["fixed_std"]
    obs = _obs()
    params = model.init(jax.random.PRNGKey(0))
    cs, _ = _constraints([ConstraintConfig(statistic="log_std", anchor="ema_statistic", decay=0.5)], model)
    (c,) = cs.constraints
    state = c.init(params, model.outputs, obs)
    state = state._replace(anchor=c.anchor.update(state.anchor, None, jnp.array([0.3, -0.2])))

    def penalty_of_stat(stat):
        s = state._replace(anchor=state.anchor._replace(mean=stat))
        return c.penalty(s, params, model.outputs, obs)[0]

    assert float(penalty_of_stat(state.anchor.mean)) > 1e-4
    np.testing.assert_array_equal(np.asarray(jax.grad(penalty_of_stat)(state.anchor.mean)), 0.0)


@pytest.mark.filterwarnings("ignore:.*makes the penalty's gradient zero")
def test_anchor_updates_only_at_their_configured_time():
    model, p0, p1 = _params_pair()
    obs = _obs()
    cs, every = _constraints(
        [
            ConstraintConfig(anchor="previous", anchor_every="step"),
            ConstraintConfig(anchor="previous", anchor_every="iteration"),
        ],
        model,
    )
    assert every == ("step", "iteration")
    ctx = _ctx(cs, every)
    states = cs.init(p0, model.outputs, obs)
    _, auxes = cs.penalty(states, p1, model.outputs, obs)
    after_step = advance_anchors(ctx, states, p1, auxes, "step")
    jax.tree.map(np.testing.assert_array_equal, after_step[0].anchor.params, p1)
    jax.tree.map(np.testing.assert_array_equal, after_step[1].anchor.params, p0)
    after_iter = advance_anchors(ctx, after_step, p1, auxes, "iteration")
    jax.tree.map(np.testing.assert_array_equal, after_iter[1].anchor.params, p1)


# ---------------------------------------------------------------------------------------------
# magnitudes


def _ks(magnitude, n, distance=0.0):
    """k after 0, 1, ..., n updates of ``magnitude`` with the mean distance ``distance``."""
    s = magnitude.init()
    out = [float(s.k)]
    for _ in range(n):
        s = magnitude.update(s, jnp.float32(distance))
        out.append(float(s.k))
    return out


def test_constant_magnitude():
    assert _ks(px.magnitudes.constant(0.01), 7, distance=100.0) == pytest.approx([0.01] * 8)


def test_exponential_magnitude():
    assert _ks(px.magnitudes.exponential(0.5, 0.9), 3)[-1] == pytest.approx(0.5 * 0.9**3, rel=1e-6)


def test_linear_magnitude():
    # k0 = 0.1 -> k_final = 0.0 over N = 4 updates: after update n, k = 0.1 * (1 - n / 4)
    got = _ks(px.magnitudes.linear(0.1, 0.0, 4), 5)
    np.testing.assert_allclose(got, [0.1, 0.075, 0.05, 0.025, 0.0, 0.0], atol=1e-7)
    # and upwards: 0 -> 1 over 2 updates
    assert _ks(px.magnitudes.linear(0.0, 1.0, 2), 1)[-1] == pytest.approx(0.5)


@pytest.mark.parametrize(
    "distance, expected",
    [
        (0.016, 0.2),  # > 1.5 * 0.01: double
        (0.015, 0.1),  # = 1.5 * target: unchanged
        (0.01, 0.1),  # on target
        (0.0067, 0.1),  # just above target / 1.5 = 0.00667
        (0.006, 0.05),  # < target / 1.5: halve
    ],
)
def test_adaptive_magnitude_doubles_and_halves(distance, expected):
    assert _ks(px.magnitudes.adaptive(0.1, 0.01), 1, distance)[-1] == pytest.approx(expected, rel=1e-6)


def test_advance_magnitudes_updates_each_constraint_with_its_schedule():
    model = MODELS["fixed_std"]
    params = model.init(jax.random.PRNGKey(0))
    cs, _ = _constraints(
        [
            ConstraintConfig(magnitude="adaptive", k=0.1, target=0.01),
            ConstraintConfig(statistic="log_std", magnitude="exponential", k=0.2, k_decay=0.5),
            ConstraintConfig(statistic="std", magnitude="linear", k=1.0, k_final=0.0),
        ],
        model,
        num_iterations=4,
    )
    states = cs.init(params, model.outputs, _obs())
    dists = [jnp.float32(1.0), jnp.float32(0.0), jnp.float32(0.0)]
    for _ in range(2):
        states = cs.update_magnitude(states, dists)
    assert [float(s.k) for s in states] == pytest.approx([0.4, 0.05, 0.5])


# ---------------------------------------------------------------------------------------------
# validation of nonsense combinations


@pytest.mark.parametrize(
    "cfg, field, fragment",
    [
        (ConstraintConfig(statistic="entropy", distance="kl"), "proximity.distance", "needs a distribution statistic"),
        (ConstraintConfig(statistic="distribution", distance="squared"), "proximity.distance", "use distance 'kl'"),
        (ConstraintConfig(statistic="mean_action", anchor="ema_statistic"), "proximity.anchor", "per state"),
        (ConstraintConfig(statistic="value", anchor="ema_statistic"), "proximity.anchor", "per state"),
        (ConstraintConfig(decay=1.0), "proximity.decay", r"\[0.0, 1.0\)"),
        (ConstraintConfig(decay=-0.01), "proximity.decay", r"\[0.0, 1.0\)"),
        (ConstraintConfig(decay=float("nan")), "proximity.decay", r"\[0.0, 1.0\)"),
        (ConstraintConfig(distance="hubr"), "proximity.distance", "did you mean 'huber'"),
        (ConstraintConfig(anchor="average"), "proximity.anchor", "must be a registered anchor"),
        (ConstraintConfig(magnitude="cosine"), "proximity.magnitude", "must be a registered magnitude"),
        (ConstraintConfig(anchor_params={"rate": 1}), "proximity.anchor_params.rate", "its parameters: decay"),
        (ConstraintConfig(distance="huber", distance_params={"delta": -1.0}), "proximity.distance", "must be > 0"),
    ],
)
def test_nonsense_combinations_are_refused_naming_the_field(cfg, field, fragment):
    model = MODELS["fixed_std"]
    with pytest.raises(ConfigError, match=fragment) as info:
        _constraints([cfg], model)
    assert info.value.field == field
    assert str(info.value).startswith(f"{field}=")
    # the same error through the whole-config validation
    with pytest.raises(ConfigError, match=fragment) as info:
        validate(TrainConfig(algo="pc-ppo", proximity=cfg, progress=False))
    assert info.value.field == field


def test_an_extra_constraint_error_names_its_index():
    with pytest.raises(ConfigError, match=r"extra_constraints\[0\]\.decay") as info:
        _constraints([ConstraintConfig(), ConstraintConfig(decay=1.5)])
    assert info.value.field == "extra_constraints[0].decay"


def test_statistics_against_hand_values():
    model = MODELS["state_std"]
    params = model.init(jax.random.PRNGKey(0))
    obs = _obs()
    mu, ls = (np.asarray(x, np.float64) for x in model.dist(params, obs))
    assert np.ptp(ls) > 0  # the log-std does vary with the state
    out = model.outputs(params, obs)
    f = lambda name: statistics.REGISTRY[name](out)
    # entropy: mean over states of sum_i (log sigma_i + log(2 pi e) / 2)
    assert float(f("entropy")) == pytest.approx(np.mean(ls.sum(-1) + np.log(2 * np.pi * np.e)), rel=1e-6)
    np.testing.assert_allclose(np.asarray(f("log_std")), ls.mean(0), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(f("std")), np.exp(ls).mean(0), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(f("mean_action")), mu, rtol=1e-6, atol=1e-7)
    assert f("value").shape == (obs.shape[0],)
    np.testing.assert_array_equal(np.asarray(f("value")), np.asarray(model.value(params, obs)))
