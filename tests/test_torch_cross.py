"""proxrl.torch against the JAX core proxrl.proximity: same parameters, observations and anchor give the
same penalty and the same gradient w.r.t. the network's parameters (float64 on both sides), for every
registered statistic x every compatible distance, every anchor and every magnitude.

``python tests/test_torch_cross.py`` prints the largest errors over all cases.
"""

from __future__ import annotations

import functools
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")
jax = pytest.importorskip("jax")

import jax.numpy as jnp  # noqa: E402

import proxrl.proximity as px  # noqa: E402
import proxrl.torch as pxt  # noqa: E402

torch.set_num_threads(1)

OBS, HID, ACT, CAT, B = 3, 5, 2, 3, 6
SHAPES = {
    "w1": (OBS, HID),
    "b1": (HID,),
    "wm": (HID, ACT),
    "bm": (ACT,),
    "wls": (HID, ACT),
    "bls": (ACT,),
    "wc": (HID, CAT),
    "bc": (CAT,),
    "wv": (HID, 1),
    "bv": (1,),
}
DISTANCES = {
    "squared": ("squared", {}),
    "absolute": ("absolute", {}),
    "huber": ("huber", {}),
    "huber_0.05": ("huber", {"delta": 0.05}),
    "inverse_huber": ("inverse_huber", {}),
}
ANCHORS = {
    "ema": (px.anchors.ema, pxt.anchors.ema, (0.5,)),
    "previous": (px.anchors.previous, pxt.anchors.previous, ()),
    "ema_statistic": (px.anchors.ema_statistic, pxt.anchors.ema_statistic, (0.9,)),
}


def _params(seed: int, scale: float = 0.6) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {k: scale * rng.standard_normal(s) for k, s in SHAPES.items()}


def _perturb(p: dict[str, np.ndarray], seed: int, scale: float) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {k: v + scale * rng.standard_normal(v.shape) for k, v in p.items()}


def jax_policy(params, obs, kind: str):
    h = jnp.tanh(obs @ params["w1"] + params["b1"])
    value = (h @ params["wv"] + params["bv"])[:, 0]
    if kind == "categorical":
        return px.PolicyOutput(logits=h @ params["wc"] + params["bc"], value=value)
    return px.PolicyOutput(mean=h @ params["wm"] + params["bm"], log_std=h @ params["wls"] + params["bls"], value=value)


class TorchNet(torch.nn.Module):
    """The same MLP as :func:`jax_policy`, one ``nn.Parameter`` per entry of :data:`SHAPES`."""

    def __init__(self, params: dict[str, np.ndarray]) -> None:
        super().__init__()
        for k, v in params.items():
            self.register_parameter(k, torch.nn.Parameter(torch.tensor(v, dtype=torch.float64)))

    def set(self, params: dict[str, np.ndarray]) -> None:
        with torch.no_grad():
            for k, v in params.items():
                getattr(self, k).copy_(torch.tensor(v, dtype=torch.float64))


def torch_policy(net: TorchNet, obs, kind: str):
    h = torch.tanh(obs @ net.w1 + net.b1)
    value = (h @ net.wv + net.bv)[:, 0]
    if kind == "categorical":
        return pxt.PolicyOutput(logits=h @ net.wc + net.bc, value=value)
    return pxt.PolicyOutput(mean=h @ net.wm + net.bm, log_std=h @ net.wls + net.bls, value=value)


def compare(stat: str, dist: str, anchor: str, kind: str, k: float = 0.37, seed: int = 0) -> tuple[float, float, float]:
    """(|pen_jax - pen_torch|, max |grad_jax - grad_torch|, |pen_jax|) after init at p0, an anchor update at p1
    and the penalty at p2."""
    p0 = _params(seed)
    p1 = _perturb(p0, seed + 1, 0.3)
    p2 = _perturb(p1, seed + 2, 0.3)
    obs = np.random.default_rng(seed + 3).standard_normal((B, OBS))
    dname, dkw = DISTANCES.get(dist, (dist, {}))
    jax_anchor, torch_anchor, args = ANCHORS[anchor]

    with jax.enable_x64(True):
        jcon = px.constraint(stat, px.distances.get(dname, **dkw), jax_anchor(*args), k=k)
        jf = functools.partial(jax_policy, kind=kind)
        jp = [jax.tree.map(jnp.asarray, p) for p in (p0, p1, p2)]
        jobs = jnp.asarray(obs)
        s = jcon.init(jp[0], jf, jobs)
        _, aux = jcon.penalty(s, jp[1], jf, jobs)
        s = jcon.update(s, jp[1], aux)
        jpen, jaux = jcon.penalty(s, jp[2], jf, jobs)
        jgrad = jax.grad(lambda p: jcon.penalty(s, p, jf, jobs)[0])(jp[2])
        jpen = float(jpen)
        jgrad = {n: np.asarray(g) for n, g in jgrad.items()}

    tcon = pxt.constraint(stat, pxt.distances.get(dname, **dkw), torch_anchor(*args), k=k)
    tf = functools.partial(torch_policy, kind=kind)
    net = TorchNet(p0)
    tobs = torch.tensor(obs, dtype=torch.float64)
    ts = tcon.init(net, tf, tobs)
    net.set(p1)
    _, taux = tcon.penalty(ts, net, tf, tobs)
    ts = tcon.update(ts, net, taux)
    net.set(p2)
    tpen, taux = tcon.penalty(ts, net, tf, tobs)
    tpen.backward()
    assert tpen.dtype == torch.float64
    gerr = 0.0
    for n, g in jgrad.items():
        tg = getattr(net, n).grad
        tg = np.zeros_like(g) if tg is None else tg.numpy()
        gerr = max(gerr, float(np.max(np.abs(g - tg))))
    return abs(jpen - float(tpen.detach())), gerr, abs(jpen)


def _cases() -> list[tuple[str, str, str, str]]:
    """Every statistic x every compatible distance with the EMA anchor, and each other anchor with the
    statistic's first distance (the EMA of the statistic only for statistics that are not per state)."""
    cases = []
    # the built-in statistics (other test modules register their own, e.g. the placebo's, in the JAX registry)
    builtin = {n: s for n, s in px.statistics.REGISTRY.items() if s.fn.__module__ == "proxrl.formulas.statistics"}
    assert len(builtin) >= 8
    for name, s in builtin.items():
        assert name in pxt.statistics.REGISTRY, f"proxrl.torch lacks the statistic {name}"
        for kind in ("gaussian", "categorical"):
            if kind == "categorical" and s.needs_gaussian:
                continue
            dists = ["kl"] if s.kind == "distribution" else list(DISTANCES)
            cases += [(name, d, "ema", kind) for d in dists]
            cases.append((name, dists[0], "previous", kind))
            if not s.per_state:
                cases.append((name, dists[0], "ema_statistic", kind))
    return cases


CASES = _cases()


@pytest.mark.parametrize("stat,dist,anchor,kind", CASES, ids=["-".join(c) for c in CASES])
def test_penalty_and_gradient_match_jax(stat, dist, anchor, kind):
    perr, gerr, pen = compare(stat, dist, anchor, kind)
    assert perr <= 1e-12 * max(1.0, pen), (perr, pen)
    assert gerr <= 1e-11, gerr


def _built_in(registry, module):
    """The entries of ``registry`` that ``module`` defines (other tests may register their own)."""
    return {n for n, e in registry.items() if e.fn.__module__ == module}


def test_registries_match():
    # one registry serves both frameworks: the same entries, the same functions
    assert _built_in(pxt.statistics.REGISTRY, "proxrl.formulas.statistics") == _built_in(
        px.statistics.REGISTRY, "proxrl.formulas.statistics"
    )
    assert len(_built_in(px.distances.REGISTRY, "proxrl.formulas.distances")) >= 5
    # the same names (other tests may register plugins, whose parametrised closures are built per view)
    assert set(pxt.distances.REGISTRY) == set(px.distances.REGISTRY)
    for n in _built_in(px.distances.REGISTRY, "proxrl.formulas.distances"):
        assert pxt.distances.REGISTRY[n] == px.distances.REGISTRY[n]
    for n in _built_in(px.statistics.REGISTRY, "proxrl.formulas.statistics"):
        assert getattr(pxt.statistics, n) is getattr(px.statistics, n)
        s = px.statistics.REGISTRY[n]
        t = pxt.statistics.REGISTRY[n]
        assert (t.kind, t.per_state, t.needs_gaussian) == (s.kind, s.per_state, s.needs_gaussian)


@pytest.mark.parametrize(
    "make",
    [
        lambda m: m.constant(0.01),
        lambda m: m.linear(0.1, 0.01, 5),
        lambda m: m.exponential(0.1, 0.9),
        lambda m: m.adaptive(0.1, 0.02),
        lambda m: m.schedule(lambda n: 0.1 / (1.0 + n)),
    ],
    ids=["constant", "linear", "exponential", "adaptive", "schedule"],
)
def test_magnitudes_match_jax(make):
    jm, tm = make(px.magnitudes), make(pxt.magnitudes)
    js, ts = jm.init(), tm.init()
    for d in [0.001, 0.05, 0.02, 0.0, 0.1, 0.01, 0.03, 0.5]:
        js, ts = jm.update(js, jnp.asarray(d, jnp.float32)), tm.update(ts, torch.tensor(d))
        # the built-in controllers agree bit for bit; a user's schedule to float32 rounding
        assert float(js.k) == pytest.approx(float(ts.k), rel=1e-6 if jm.name == "schedule" else 0.0)
        assert int(js.count) == int(ts.count)
        assert ts.k.dtype == torch.float32


def test_shape_mismatch_raises_like_jax():
    for name in ("squared", "absolute", "huber", "inverse_huber"):
        with pytest.raises(ValueError):
            px.distances.get(name)(jnp.zeros(4), jnp.zeros((4, 1)))
        with pytest.raises(ValueError):
            pxt.distances.get(name)(torch.zeros(4), torch.zeros(4, 1))
    with pytest.raises(TypeError):
        pxt.distances.kl(torch.zeros(2), torch.zeros(2))


def test_metrics_keys_match_jax():
    p0 = _params(0)
    obs = np.random.default_rng(3).standard_normal((B, OBS))
    jcon = px.constraint("entropy", "squared", px.anchors.ema(0.99))
    jf = functools.partial(jax_policy, kind="gaussian")
    jp = jax.tree.map(lambda v: jnp.asarray(v, jnp.float32), p0)
    _, jaux = jcon.penalty(jcon.init(jp, jf, jnp.asarray(obs, jnp.float32)), jp, jf, jnp.asarray(obs, jnp.float32))
    tcon = pxt.constraint("entropy", "squared", pxt.anchors.ema(0.99))
    net = TorchNet(p0)
    tf = functools.partial(torch_policy, kind="gaussian")
    tobs = torch.tensor(obs)
    _, taux = tcon.penalty(tcon.init(net, tf, tobs), net, tf, tobs)
    assert set(jcon.metrics(jaux)) == set(tcon.metrics(taux))


def test_combine_and_state_dict_roundtrip(tmp_path):
    net = TorchNet(_params(0))
    tf = functools.partial(torch_policy, kind="gaussian")
    obs = torch.tensor(np.random.default_rng(3).standard_normal((B, OBS)))
    cs = pxt.combine(
        pxt.constraint("entropy", "squared", pxt.anchors.ema(0.9)),
        pxt.constraint("entropy", "absolute", pxt.anchors.ema_statistic(0.9)),
        pxt.constraint("distribution", "kl", pxt.anchors.previous(), k=0.1),
    )
    st = cs.init(net, tf, obs)
    net.set(_params(1))
    pen, aux = cs.penalty(st, net, tf, obs)
    st = cs.update(st, net, aux)
    assert set(cs.metrics(aux)) >= {"proximity/entropy_1/k", "proximity/distribution/penalty"}
    torch.save(cs.state_dict(st), tmp_path / "s.pth")
    st2 = cs.load_state_dict(torch.load(tmp_path / "s.pth", weights_only=True))
    p1, _ = cs.penalty(st, net, tf, obs)
    p2, _ = cs.penalty(st2, net, tf, obs)
    assert float(p1.detach()) == float(p2.detach())


def test_import_without_jax():
    code = (
        "import sys; sys.modules['jax'] = None; sys.modules['jaxlib'] = None; sys.modules['flax'] = None\n"
        "import proxrl, proxrl.torch as pxt\n"
        "assert pxt.constraint('entropy', 'squared', pxt.anchors.ema(0.99)).name == 'entropy'\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('jax', 'flax', 'optax') and sys.modules[m] is not None]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


if __name__ == "__main__":
    worst = {"penalty": 0.0, "gradient": 0.0}
    for c in CASES:
        perr, gerr, _ = compare(*c)
        worst["penalty"], worst["gradient"] = max(worst["penalty"], perr), max(worst["gradient"], gerr)
    print(
        f"{len(CASES)} cases (statistic x distance x anchor x policy); max |penalty error| {worst['penalty']:.3g}, "
        f"max |gradient error| {worst['gradient']:.3g}"
    )


@pytest.mark.parametrize("name", sorted(pxt.statistics.REGISTRY))
def test_statistics_reject_a_non_policy_output_with_type_error(name):
    with pytest.raises(TypeError):
        pxt.statistics.get(name)((torch.zeros(2, 3), torch.zeros(3)))


def test_combine_names_are_unique_even_when_a_suffix_is_taken():
    a = pxt.constraint("entropy", "squared", pxt.anchors.ema(0.9), name="entropy_1")
    b = pxt.constraint("entropy", "squared", pxt.anchors.ema(0.9))
    assert [c.name for c in pxt.combine(a, b, b).constraints] == ["entropy_1", "entropy", "entropy_2"]
