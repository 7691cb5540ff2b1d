"""The public API of :mod:`proxrl.proximity` for any training loop: distances, anchors, magnitudes,
``constraint``/``combine``, and that importing it (or ``proxrl``) has no side effects."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import proxrl.proximity as px
from proxrl.proximity import PolicyOutput, distances

ELEMENTWISE = ["squared", "absolute", "huber", "inverse_huber"]
B, OBS, ACT, NCAT = 16, 3, 2, 4


def _max_abs(tree):
    """The largest |x| over the floating leaves (integer leaves, e.g. counts, have float0 cotangents)."""
    leaves = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.inexact)]
    assert leaves
    return max(float(jnp.max(jnp.abs(x))) for x in leaves)


# ---------------------------------------------------------------------------------------------
# distances


@pytest.mark.parametrize("name", ELEMENTWISE)
def test_distances_refuse_mismatched_shapes(name):
    a, b = jnp.zeros(B), jnp.zeros((B, 1))  # (B,) - (B, 1) would broadcast to (B, B) silently
    d = distances.get(name)
    with pytest.raises(ValueError, match=rf"distance {name}.*\({B},\).*\({B}, 1\)"):
        d(a, b)
    with pytest.raises(ValueError, match=name):
        d(b, a)


def test_kl_refuses_mismatched_shapes_and_mixed_distributions():
    p = PolicyOutput(mean=jnp.zeros((B, ACT)), log_std=jnp.zeros((B, ACT)))
    q = PolicyOutput(mean=jnp.zeros((B, 1)), log_std=jnp.zeros((B, 1)))
    with pytest.raises(ValueError, match="distance kl"):
        distances.kl(p, q)
    with pytest.raises(ValueError, match="Gaussian"):
        distances.kl(p, PolicyOutput(logits=jnp.zeros((B, ACT))))
    with pytest.raises(TypeError):
        distances.kl(jnp.zeros(B), jnp.zeros(B))


@pytest.mark.parametrize("name", ELEMENTWISE)
@pytest.mark.parametrize("shape", [(), (B,), (B, ACT)])
def test_elementwise_distance_of_a_to_itself_is_zero_with_zero_gradient(name, shape):
    a = jnp.asarray(np.random.default_rng(0).normal(size=shape), jnp.float32)
    d = distances.get(name)
    assert float(d(a, a)) == 0.0
    ga, gb = jax.grad(d, argnums=(0, 1))(a, a)
    np.testing.assert_array_equal(np.asarray(ga), 0.0)
    np.testing.assert_array_equal(np.asarray(gb), 0.0)


@pytest.mark.parametrize("kind", ["gaussian", "categorical"])
def test_kl_of_a_distribution_to_itself_is_zero_with_zero_gradient(kind):
    rng = np.random.default_rng(0)
    if kind == "gaussian":
        a = PolicyOutput(mean=jnp.asarray(rng.normal(size=(B, ACT))), log_std=jnp.asarray(rng.normal(size=(B, ACT))))
    else:
        a = PolicyOutput(logits=jnp.asarray(rng.normal(size=(B, NCAT))))
    a = jax.tree.map(lambda x: x.astype(jnp.float32), a)
    assert abs(float(distances.kl(a, a))) < 1e-6
    g = jax.grad(distances.kl, argnums=1)(a, a)
    assert _max_abs(g) < 1e-6


# ---------------------------------------------------------------------------------------------
# anchors


def _tree(seed):
    rng = np.random.default_rng(seed)
    return {"w": jnp.asarray(rng.normal(size=(3, 2)), jnp.float32), "b": jnp.asarray(rng.normal(size=2), jnp.float32)}


def test_ema_with_decay_zero_equals_previous_over_several_updates():
    ema, prev = px.anchors.ema(0.0), px.anchors.previous()
    assert ema.tracks_params and prev.tracks_params and (ema.name, prev.name) == ("ema", "previous")
    s_e, s_p = ema.init(_tree(0), None), prev.init(_tree(0), None)
    for seed in (1, 2, 3):
        s_e, s_p = ema.update(s_e, _tree(seed), None), prev.update(s_p, _tree(seed), None)
        jax.tree.map(np.testing.assert_array_equal, s_e, s_p)
        jax.tree.map(np.testing.assert_array_equal, s_e.params, _tree(seed))
    f = lambda p: p["w"].sum(0)  # noqa: E731
    np.testing.assert_array_equal(ema.statistic(s_e, f, None), prev.statistic(s_p, f, None))


@pytest.mark.parametrize("anchor", [px.anchors.ema(0.9), px.anchors.previous(), px.anchors.ema_statistic(0.9)])
def test_anchors_receive_no_gradient(anchor):
    theta = _tree(0)
    f = lambda p: jnp.tanh(p["w"]).sum(0) + p["b"]  # noqa: E731
    state = anchor.init(_tree(1), f(_tree(1)))
    state = anchor.update(state, _tree(2), f(_tree(2)))
    # neither through the anchor's state ...
    g_state = jax.grad(lambda s: jnp.sum(anchor.statistic(s, f, f(theta)) ** 2), allow_int=True)(state)
    assert _max_abs(g_state) == 0.0
    # ... nor through the current parameters that the anchor statistic may be evaluated at or fall back on
    g_theta = jax.grad(lambda p: jnp.sum(anchor.statistic(state, f, f(p)) ** 2))(theta)
    assert _max_abs(g_theta) == 0.0
    # ... nor through an update, which takes the new parameters (or statistic) as constants
    g_update = jax.grad(lambda p: sum(jnp.sum(x) for x in jax.tree.leaves(anchor.update(state, p, f(p)))))(theta)
    assert _max_abs(g_update) == 0.0
    # and the anchor statistic is not f(theta) (not vacuous)
    assert float(jnp.max(jnp.abs(anchor.statistic(state, f, f(theta)) - f(theta)))) > 1e-3


def test_ema_statistic_is_zero_debiased_by_hand():
    # decay 0.9, statistics x1, x2, x3: m_n = 0.9 m_{n-1} + 0.1 x_n, f~_n = m_n / (1 - 0.9^n)
    anchor = px.anchors.ema_statistic(0.9)
    assert not anchor.tracks_params and anchor.name == "ema_statistic"
    xs = [np.array([1.0, -2.0]), np.array([3.0, 0.5]), np.array([-1.0, 4.0])]
    state = anchor.init(None, jnp.zeros(2))
    current = jnp.array([7.0, 8.0])
    np.testing.assert_array_equal(np.asarray(anchor.statistic(state, None, current)), [7.0, 8.0])  # n = 0
    m = np.zeros(2)
    for n, x in enumerate(xs, start=1):
        state = anchor.update(state, None, jnp.asarray(x, jnp.float32))
        m = 0.9 * m + 0.1 * x
        assert int(state.count) == n
        np.testing.assert_allclose(np.asarray(state.mean), m, rtol=1e-6)
        np.testing.assert_allclose(np.asarray(anchor.statistic(state, None, current)), m / (1 - 0.9**n), rtol=1e-6)
    # n = 1 gives x1 itself: 0.1 x1 / 0.1
    one = anchor.update(anchor.init(None, jnp.zeros(2)), None, jnp.asarray(xs[0], jnp.float32))
    np.testing.assert_allclose(np.asarray(anchor.statistic(one, None, current)), xs[0], rtol=1e-6)


@pytest.mark.parametrize("make", [px.anchors.ema, px.anchors.ema_statistic])
@pytest.mark.parametrize("decay", [1.0, -0.1, 1.5])
def test_anchor_decay_out_of_range_is_refused(make, decay):
    with pytest.raises(ValueError, match="decay"):
        make(decay)


# ---------------------------------------------------------------------------------------------
# magnitudes


def _ks(m, distances_seq):
    s = m.init()
    out = [float(s.k)]
    for d in distances_seq:
        s = m.update(s, jnp.float32(d))
        out.append(float(s.k))
    return out, int(s.count)


def test_as_magnitude_of_a_float_is_constant():
    m = px.magnitudes.as_magnitude(0.05)
    assert m.name == "constant"
    ks, count = _ks(m, [10.0, 0.0, 1.0])
    assert ks == pytest.approx([0.05] * 4) and count == 0
    assert px.magnitudes.as_magnitude(2).name == "constant"


def test_as_magnitude_of_an_optax_schedule():
    m = px.magnitudes.as_magnitude(optax.linear_schedule(1.0, 0.0, 4))
    assert m.name == "schedule"
    ks, count = _ks(m, [0.0] * 6)
    np.testing.assert_allclose(ks, [1.0, 0.75, 0.5, 0.25, 0.0, 0.0, 0.0], atol=1e-7)
    assert count == 6


def test_as_magnitude_of_a_controller_is_the_controller():
    m = px.magnitudes.adaptive(0.1, 0.01)
    assert px.magnitudes.as_magnitude(m) is m
    custom = px.magnitudes.Magnitude(
        lambda: px.magnitudes.MagnitudeState(jnp.float32(3.0), jnp.int32(0)),
        lambda s, d: px.magnitudes.MagnitudeState(s.k + d, s.count + 1),
    )
    assert px.magnitudes.as_magnitude(custom) is custom
    assert _ks(custom, [1.0, 2.0])[0] == pytest.approx([3.0, 4.0, 6.0])
    with pytest.raises(TypeError):
        px.magnitudes.as_magnitude("0.01")
    with pytest.raises(ValueError):
        px.magnitudes.constant(-1.0)
    with pytest.raises(ValueError):
        px.magnitudes.constant(float("inf"))


def test_adaptive_doubles_and_halves():
    # target 0.01: double above 0.015, halve below 0.00667, else keep
    ks, count = _ks(px.magnitudes.adaptive(0.1, 0.01), [0.02, 0.02, 0.001, 0.01, 0.015, 0.0066, 1.0])
    assert ks == pytest.approx([0.1, 0.2, 0.4, 0.2, 0.2, 0.2, 0.1, 0.2])
    assert count == 7
    with pytest.raises(ValueError, match="target"):
        px.magnitudes.adaptive(0.1, 0.0)


def test_linear_by_hand():
    # k_n = k0 + (k_final - k0) min(n / N, 1): 0.2 -> 1.0 over N = 4
    ks, count = _ks(px.magnitudes.linear(0.2, 1.0, 4), [0.0] * 6)
    np.testing.assert_allclose(ks, [0.2, 0.4, 0.6, 0.8, 1.0, 1.0, 1.0], rtol=1e-6)
    assert count == 6


def test_exponential_by_hand():
    ks, _ = _ks(px.magnitudes.exponential(2.0, 0.5), [0.0] * 3)
    assert ks == pytest.approx([2.0, 1.0, 0.5, 0.25])


# ---------------------------------------------------------------------------------------------
# constraint(...).penalty by hand


def _gaussian_policy(params, obs):
    mean = jnp.tanh(obs @ params["w"])
    return PolicyOutput(mean=mean, log_std=jnp.broadcast_to(params["log_std"], mean.shape), value=obs @ params["v"])


def _categorical_policy(params, obs):
    return PolicyOutput(logits=obs @ params["w"], value=obs @ params["v"])


def _gaussian_params(seed):
    rng = np.random.default_rng(seed)
    return {
        "w": jnp.asarray(rng.normal(size=(OBS, ACT)), jnp.float32),
        "log_std": jnp.asarray(rng.normal(size=ACT) * 0.3, jnp.float32),
        "v": jnp.asarray(rng.normal(size=OBS), jnp.float32),
    }


def _categorical_params(seed):
    rng = np.random.default_rng(seed)
    return {"w": jnp.asarray(rng.normal(size=(OBS, NCAT)), jnp.float32), "v": jnp.asarray(rng.normal(size=OBS))}


OBS_BATCH = jnp.asarray(np.random.default_rng(9).normal(size=(B, OBS)), jnp.float32)


def _np(x):
    return np.asarray(x, np.float64)


def test_constraint_penalty_by_hand_gaussian():
    theta, anchor = _gaussian_params(0), _gaussian_params(1)
    obs = _np(OBS_BATCH)
    mu = lambda p: np.tanh(obs @ _np(p["w"]))  # noqa: E731
    ent = lambda p: np.sum(_np(p["log_std"]) + 0.5 * np.log(2 * np.pi * np.e))  # noqa: E731
    cases = {
        ("entropy", "squared"): (ent(anchor) - ent(theta)) ** 2,
        ("mean_action", "squared"): np.mean((mu(anchor) - mu(theta)) ** 2),
        ("mean_action", "absolute"): np.mean(np.abs(mu(anchor) - mu(theta))),
        ("log_std", "squared"): np.mean((_np(anchor["log_std"]) - _np(theta["log_std"])) ** 2),
        ("value", "squared"): np.mean((obs @ _np(anchor["v"]) - obs @ _np(theta["v"])) ** 2),
    }
    sa, sb = np.exp(_np(anchor["log_std"])), np.exp(_np(theta["log_std"]))
    kl = np.log(sb / sa) + (sa**2 + (mu(anchor) - mu(theta)) ** 2) / (2 * sb**2) - 0.5
    cases["distribution", "kl"] = np.mean(kl.sum(-1))
    k = 0.3
    for (stat, dist), d in cases.items():
        con = px.constraint(stat, dist, px.anchors.ema(0.5), k=k)
        assert con.name == stat
        state = con.init(anchor, _gaussian_policy, OBS_BATCH)
        pen, aux = con.penalty(state, theta, _gaussian_policy, OBS_BATCH)
        assert d > 1e-3, (stat, dist)
        assert float(pen) == pytest.approx(k * d, rel=1e-5), (stat, dist)
        assert float(aux.distance) == pytest.approx(d, rel=1e-5) and float(aux.penalty) == float(pen)
        assert float(aux.k) == pytest.approx(k)


def test_constraint_penalty_by_hand_categorical():
    theta, anchor = _categorical_params(0), _categorical_params(1)
    obs = _np(OBS_BATCH)

    def probs(p):
        z = obs @ _np(p["w"])
        e = np.exp(z - z.max(-1, keepdims=True))
        return e / e.sum(-1, keepdims=True)

    pa, pb = probs(anchor), probs(theta)
    ent = lambda p: np.mean(-np.sum(p * np.log(p), -1))  # noqa: E731
    k = 2.0
    con = px.constraint(px.statistics.entropy, px.distances.squared, px.anchors.previous(), k=k)
    pen, _ = con.penalty(con.init(anchor, _categorical_policy, OBS_BATCH), theta, _categorical_policy, OBS_BATCH)
    assert float(pen) == pytest.approx(k * (ent(pa) - ent(pb)) ** 2, rel=1e-4)
    con = px.constraint("distribution", "kl", px.anchors.previous(), k=k)
    pen, _ = con.penalty(con.init(anchor, _categorical_policy, OBS_BATCH), theta, _categorical_policy, OBS_BATCH)
    assert float(pen) == pytest.approx(k * np.mean(np.sum(pa * np.log(pa / pb), -1)), rel=1e-5)


def test_constraint_penalty_gives_no_gradient_to_k_or_the_anchor():
    theta, anchor = _gaussian_params(0), _gaussian_params(1)
    con = px.constraint("mean_action", "squared", px.anchors.ema(0.5), k=0.7)
    state = con.init(anchor, _gaussian_policy, OBS_BATCH)
    g = jax.grad(lambda s: con.penalty(s, theta, _gaussian_policy, OBS_BATCH)[0], allow_int=True)(state)
    assert float(g.magnitude.k) == 0.0
    assert _max_abs(g) == 0.0
    g_theta = jax.grad(lambda p: con.penalty(state, p, _gaussian_policy, OBS_BATCH)[0])(theta)
    assert _max_abs(g_theta) > 1e-4


@pytest.mark.parametrize(
    "stat, out, field",
    [
        ("mean_action", PolicyOutput(logits=jnp.zeros((B, NCAT))), "mean"),
        ("log_std", PolicyOutput(mean=jnp.zeros((B, ACT))), "log_std"),
        ("entropy", PolicyOutput(mean=jnp.zeros((B, ACT))), "log_std"),
        ("value", PolicyOutput(mean=jnp.zeros((B, ACT)), log_std=jnp.zeros((B, ACT))), "value"),
        ("value_variance", PolicyOutput(logits=jnp.zeros((B, NCAT))), "value"),
        ("distribution", PolicyOutput(mean=jnp.zeros((B, ACT))), "log_std"),
        ("marginal_action_entropy", PolicyOutput(log_std=jnp.zeros((B, ACT))), "mean"),
    ],
)
def test_a_missing_policy_output_field_raises_naming_it(stat, out, field):
    con = px.constraint(stat, "kl" if stat == "distribution" else "squared", px.anchors.previous())
    with pytest.raises(ValueError, match=rf"{stat} needs PolicyOutput\.{field}\b"):
        con.init({}, lambda params, obs: out, OBS_BATCH)


@pytest.mark.parametrize(
    "stat",
    sorted(n for n, s in px.statistics.REGISTRY.items() if s.fn.__module__ == "proxrl.formulas.statistics"),
)
def test_a_statistic_given_something_else_than_a_policy_output_raises_type_error(stat):
    old_style = (jnp.zeros((B, ACT)), jnp.zeros((B, ACT)))  # the (mean, log_std) tuple of ActorCritic.dist
    with pytest.raises(TypeError, match="PolicyOutput"):
        px.statistics.get(stat)(old_style)


def test_constraint_refuses_a_non_anchor_and_unknown_names():
    with pytest.raises(TypeError, match="anchor"):
        px.constraint("entropy", "squared", "ema")
    with pytest.raises(KeyError, match="registered"):
        px.constraint("entropyy", "squared", px.anchors.ema(0.9))
    with pytest.raises(KeyError, match="registered"):
        px.constraint("entropy", "sqaured", px.anchors.ema(0.9))


# ---------------------------------------------------------------------------------------------
# combine, update


def _three():
    return (
        px.constraint("entropy", "squared", px.anchors.ema(0.5), k=0.3),
        px.constraint("entropy", "absolute", px.anchors.previous(), k=2.0),
        px.constraint("mean_action", "squared", px.anchors.ema(0.9), k=1.5),
    )


def test_combine_sums_penalties_and_dedups_names_and_metric_keys():
    theta, anchor = _gaussian_params(0), _gaussian_params(1)
    cons = _three()
    cs = px.combine(*cons)
    assert [c.name for c in cs.constraints] == ["entropy", "entropy_1", "mean_action"]
    states = cs.init(anchor, _gaussian_policy, OBS_BATCH)
    total, auxes = cs.penalty(states, theta, _gaussian_policy, OBS_BATCH)
    singles = [
        c.penalty(c.init(anchor, _gaussian_policy, OBS_BATCH), theta, _gaussian_policy, OBS_BATCH)[0] for c in cons
    ]
    assert all(float(p) > 1e-4 for p in singles)
    assert float(total) == pytest.approx(float(sum(singles)), rel=1e-6)
    assert [float(a.penalty) for a in auxes] == pytest.approx([float(p) for p in singles], rel=1e-6)
    metrics = cs.metrics(auxes)
    parts = ("statistic", "anchor", "distance", "penalty", "k")
    assert set(metrics) == {f"proximity/{n}/{p}" for n in ("entropy", "entropy_1", "mean_action") for p in parts}
    assert float(metrics["proximity/entropy_1/k"]) == pytest.approx(2.0)
    assert float(metrics["proximity/entropy/penalty"]) == pytest.approx(float(singles[0]), rel=1e-6)
    assert set(cs.metrics(auxes, prefix="px")) == {k.replace("proximity/", "px/", 1) for k in metrics}
    # the inputs are left as they were
    assert [c.name for c in cons] == ["entropy", "entropy", "mean_action"]
    with pytest.raises(TypeError):
        px.combine(cs)


def test_combine_of_nothing_is_a_zero_penalty():
    cs = px.combine()
    total, auxes = cs.penalty(
        cs.init({}, _gaussian_policy, OBS_BATCH), _gaussian_params(0), _gaussian_policy, OBS_BATCH
    )
    assert float(total) == 0.0 and auxes == () and cs.metrics(auxes) == {}


def test_combine_names_are_unique_even_when_a_suffix_is_taken():
    a = px.constraint("entropy", "squared", px.anchors.previous(), name="entropy_1")
    b = px.constraint("entropy", "squared", px.anchors.previous())
    names = [c.name for c in px.combine(a, b, b).constraints]
    assert len(set(names)) == 3, names


def test_update_is_update_anchor_then_update_magnitude():
    theta, anchor, new = _gaussian_params(0), _gaussian_params(1), _gaussian_params(2)
    con = px.constraint("mean_action", "squared", px.anchors.ema(0.5), k=px.magnitudes.adaptive(0.1, 1e-6))
    state = con.init(anchor, _gaussian_policy, OBS_BATCH)
    _, aux = con.penalty(state, theta, _gaussian_policy, OBS_BATCH)
    assert float(aux.distance) > 1.5e-6
    got = con.update(state, new, aux)
    want = con.update_magnitude(con.update_anchor(state, new, aux), aux.distance)
    jax.tree.map(np.testing.assert_array_equal, got, want)
    # both parts moved: the anchor to 0.5 anchor + 0.5 new, k doubled (distance above 1.5 x target)
    jax.tree.map(
        lambda x, a, n: np.testing.assert_allclose(np.asarray(x), 0.5 * np.asarray(a) + 0.5 * np.asarray(n), rtol=1e-6),
        got.anchor.params,
        anchor,
        new,
    )
    assert float(got.k) == pytest.approx(0.2) and int(got.magnitude.count) == 1
    # update_anchor leaves k alone and update_magnitude leaves the anchor alone
    only_anchor = con.update_anchor(state, new, aux)
    assert float(only_anchor.k) == pytest.approx(0.1)
    only_k = con.update_magnitude(state, aux.distance)
    jax.tree.map(np.testing.assert_array_equal, only_k.anchor, state.anchor)
    # the same through a ConstraintSet
    cs = px.combine(
        con, px.constraint("entropy", "squared", px.anchors.previous(), k=optax.linear_schedule(1.0, 0.0, 2))
    )
    states = cs.init(anchor, _gaussian_policy, OBS_BATCH)
    _, auxes = cs.penalty(states, theta, _gaussian_policy, OBS_BATCH)
    got = cs.update(states, new, auxes)
    want = cs.update_magnitude(cs.update_anchor(states, new, auxes), [a.distance for a in auxes])
    jax.tree.map(np.testing.assert_array_equal, got, want)
    assert [float(s.k) for s in got] == pytest.approx([0.2, 0.5])


def test_constraint_works_under_jit_and_grad():
    theta, anchor = _gaussian_params(0), _gaussian_params(1)
    cs = px.combine(*_three())
    states = cs.init(anchor, _gaussian_policy, OBS_BATCH)

    @jax.jit
    def step(states, params):
        (pen, auxes), g = jax.value_and_grad(
            lambda p: cs.penalty(states, p, _gaussian_policy, OBS_BATCH), has_aux=True
        )(params)
        new = jax.tree.map(lambda p, gg: p - 0.01 * gg, params, g)
        return cs.update(states, new, auxes), new, pen

    s1, p1, pen = step(states, theta)
    assert np.isfinite(float(pen))
    jax.tree.map(np.testing.assert_array_equal, s1[1].anchor.params, p1)  # 'previous' moved to the new params


# ---------------------------------------------------------------------------------------------
# import hygiene

ROOT = Path(__file__).resolve().parents[1]
_PROBE = """
import json, sys
import jax
{imports}
def flag(name):
    return getattr(jax.config, name) if hasattr(jax.config, name) else jax.config.read(name)
heavy = ("gymnasium", "mujoco", "flax", "proxrl.train", "proxrl.config", "proxrl.envs")
print(json.dumps({{
    "async": flag("jax_cpu_enable_async_dispatch"),
    "cache": flag("jax_compilation_cache_dir"),
    "loaded": sorted(m for m in heavy if m in sys.modules),
}}))
"""


def _probe(imports):
    env_free = {k: v for k, v in os.environ.items() if not k.startswith(("PROXRL_", "JAX_"))}
    r = subprocess.run(
        [sys.executable, "-c", _PROBE.format(imports=imports)],
        capture_output=True,
        text=True,
        env=env_free,
        cwd=ROOT,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_importing_proxrl_and_the_core_has_no_side_effects():
    baseline = _probe("")
    assert baseline["loaded"] == []
    for imports in ("import proxrl.proximity", "import proxrl", "import proxrl.proximity as px\nimport proxrl"):
        got = _probe(imports)
        assert got["async"] == baseline["async"], imports
        assert got["cache"] == baseline["cache"], imports
        assert got["loaded"] == [], (imports, got["loaded"])
    # not vacuous: the probe does see the trainer's modules and JAX settings
    trainer = _probe("import proxrl.train\nproxrl._jax_setup.configure_jax()")
    assert {"proxrl.train", "proxrl.config", "gymnasium"} <= set(trainer["loaded"])
    assert trainer["async"] != baseline["async"] and trainer["cache"] != baseline["cache"]


def test_proxrl_train_is_a_callable_module():
    code = (
        "import proxrl, proxrl.train\n"
        "from proxrl import train\n"
        "assert train is proxrl.train is __import__('sys').modules['proxrl.train']\n"
        "assert callable(proxrl.train) and callable(proxrl.train.resume) and callable(proxrl.train.train)\n"
        "import inspect\n"
        "assert list(inspect.signature(type(proxrl.train).__call__).parameters)[:2] == ['self', 'cfg']\n"
        "print('ok')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_calling_the_train_module_runs_train(monkeypatch):
    import proxrl
    import proxrl.train as train_module

    calls = []
    monkeypatch.setattr(train_module, "train", lambda cfg, *a, **kw: calls.append((cfg, a, kw)) or "result")
    assert proxrl.train("cfg", resume=False) == "result"
    assert calls == [("cfg", (), {"resume": False})]
