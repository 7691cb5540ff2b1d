"""A user module that never touches proxrl's files registers an anchor, a magnitude with a parameter and a
distance with a parameter (issue 33's acceptance); all three work from ``proxrl train --import``, from
``proxrl.proximity``, from ``proxrl.torch`` and from ``PCPPO(proximity=dict(...))``, and they round-trip
through config.json, resume and a sweep spec. The built-in ``initial`` anchor is checked here too."""

from __future__ import annotations

import importlib
import json
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

torch = pytest.importorskip("torch")

import proxrl.proximity as px  # noqa: E402
import proxrl.torch as pxt  # noqa: E402
from proxrl.config import ConstraintConfig  # noqa: E402
from proxrl.errors import ConfigError  # noqa: E402
from proxrl.formulas.settings import resolve  # noqa: E402

PLUGIN = textwrap.dedent(
    '''
    """A user's extensions: written once, for JAX and PyTorch."""
    from dataclasses import dataclass

    from proxrl.formulas.anchors import Anchor, ParamsAnchorState, params_init, params_statistic
    from proxrl.formulas.magnitudes import Magnitude, MagnitudeState
    from proxrl.formulas.xp import namespace
    from proxrl.registry import registry


    @dataclass(frozen=True)
    class HalfwayParams:
        rate: float = 0.5


    @registry("anchor").register("halfway", params=HalfwayParams)
    def halfway(rate):
        """theta~ <- theta~ + rate (theta - theta~)."""

        def update(state, params, stat):
            xp = namespace(params)
            new = xp.params(params)
            return ParamsAnchorState(xp.tree_map(lambda a, p: a + rate * (p - a), state.params, new))

        return Anchor(params_init, update, params_statistic, "halfway")


    @dataclass(frozen=True)
    class GrowParams:
        k: float = 0.01
        factor: float = 2.0


    @registry("magnitude").register("grow", params=GrowParams)
    def grow(k, factor):
        """k_{n+1} = factor * k_n."""

        def init(xp):
            return MagnitudeState(xp.asarray(k, xp.float32), xp.zeros((), xp.int32))

        def update(state, distance):
            return MagnitudeState(state.k * factor, state.count + 1)

        return Magnitude(init, update, "grow")


    @dataclass(frozen=True)
    class PowerParams:
        p: float = 2.0


    @registry("distance").register("power", params=PowerParams)
    def power(p):
        """d(a, b) = mean |a - b|^p."""

        def d(a, b):
            xp = namespace(a, b)
            x = a - b
            return xp.mean((x * xp.stop_gradient(xp.sign(x))) ** p)

        return d
    '''
)

SETTINGS = dict(
    statistic="log_std",
    distance="power",
    anchor="halfway",
    magnitude="grow",
    k=0.1,
    distance_params={"p": 3.0},
    anchor_params={"rate": 0.25},
    magnitude_params={"factor": 1.5},
)


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    (tmp_path / "userplug.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("userplug", None)
    return importlib.import_module("userplug")


def _jax_policy(params, obs):
    return px.PolicyOutput(mean=obs @ params["w"], log_std=jnp.broadcast_to(params["ls"], (obs.shape[0], 2)))


class _Net(torch.nn.Module):
    def __init__(self, params):
        super().__init__()
        self.w = torch.nn.Parameter(torch.tensor(np.asarray(params["w"]), dtype=torch.float64))
        self.ls = torch.nn.Parameter(torch.tensor(np.asarray(params["ls"]), dtype=torch.float64))


def _torch_policy(net, obs):
    return pxt.PolicyOutput(mean=obs @ net.w, log_std=net.ls.expand(obs.shape[0], 2))


def test_a_plugin_works_in_jax_and_torch_with_hand_values(plugin):
    r = resolve(ConstraintConfig(**SETTINGS), num_updates=10)
    assert (r.params["anchor"].rate, r.params["distance"].p, r.params["magnitude"].factor) == (0.25, 3.0, 1.5)
    p0 = {"w": np.zeros((3, 2)), "ls": np.array([0.0, 0.0])}
    p1 = {"w": np.zeros((3, 2)), "ls": np.array([0.4, -0.8])}
    p2 = {"w": np.zeros((3, 2)), "ls": np.array([1.0, 0.2])}
    obs = np.ones((4, 3))
    # by hand: theta~ = 0 + 0.25 (p1 - 0) = (0.1, -0.2); d = mean |ls~ - ls|^3 at p2 = (0.9^3 + 0.4^3) / 2;
    # k after one update = 0.1 * 1.5; the gradient in ls_i is k (3/2) |x_i|^2 sign(ls_i - ls~_i)
    want_d = (0.9**3 + 0.4**3) / 2
    want_grad = 0.15 * 1.5 * np.array([0.9**2, 0.4**2])
    with jax.enable_x64(True):
        con = px.constraint(*resolve(SETTINGS, num_updates=10).parts)
        jp = [jax.tree.map(jnp.asarray, p) for p in (p0, p1, p2)]
        o = jnp.asarray(obs)
        s = con.init(jp[0], _jax_policy, o)
        _, aux = con.penalty(s, jp[1], _jax_policy, o)
        s = con.update(s, jp[1], aux)
        np.testing.assert_allclose(s.anchor.params["ls"], [0.1, -0.2], atol=1e-12)
        assert float(s.k) == pytest.approx(0.15)
        pen, aux = con.penalty(s, jp[2], _jax_policy, o)
        grad = jax.grad(lambda p: con.penalty(s, p, _jax_policy, o)[0])(jp[2])
        assert float(aux.distance) == pytest.approx(want_d, rel=1e-6)
        np.testing.assert_allclose(grad["ls"], want_grad, rtol=1e-6)

    tcon = pxt.constraint(*resolve(SETTINGS, num_updates=10).parts)
    net, tobs = _Net(p0), torch.tensor(obs)
    ts = tcon.init(net, _torch_policy, tobs)
    with torch.no_grad():
        net.ls.copy_(torch.tensor(p1["ls"]))
    _, taux = tcon.penalty(ts, net, _torch_policy, tobs)
    ts = tcon.update(ts, net, taux)
    assert ts.k.dtype == torch.float32 and float(ts.k) == pytest.approx(0.15)
    with torch.no_grad():
        net.ls.copy_(torch.tensor(p2["ls"]))
    tpen, taux = tcon.penalty(ts, net, _torch_policy, tobs)
    tpen.backward()
    assert float(taux.distance.detach()) == pytest.approx(want_d, rel=1e-6)
    np.testing.assert_allclose(net.ls.grad.numpy(), want_grad, rtol=1e-6)
    assert float(tpen.detach()) == pytest.approx(float(pen), rel=1e-6)


def test_plugin_parameters_are_checked_against_the_registry(plugin):
    with pytest.raises(ConfigError, match=r"proximity\.anchor_params\.rat\b.*rate"):
        resolve({**SETTINGS, "anchor_params": {"rat": 0.3}})
    with pytest.raises(ConfigError, match=r"proximity\.magnitude_params\.factor"):
        resolve({**SETTINGS, "magnitude_params": {"factor": "fast"}})
    with pytest.raises(ConfigError, match=r"proximity\.anchor=.*halfway"):
        resolve({**SETTINGS, "anchor": "halfwey"})


def test_pcppo_takes_the_plugin_and_saves_and_loads_it(plugin, tmp_path):
    pytest.importorskip("stable_baselines3")
    from proxrl.sb3 import PCPPO

    prox = {**SETTINGS, "statistic": "entropy"}
    model = PCPPO("MlpPolicy", "CartPole-v1", n_steps=32, batch_size=32, n_epochs=1, proximity=prox, seed=0)
    c = model.proximity.constraints[0]
    assert c.anchor.name == "halfway" and c.magnitude.name == "grow"
    model.learn(64)  # two rollouts: k grows twice
    assert float(model.proximity_states.state[0].k) == pytest.approx(0.1 * 1.5**2)
    model.save(tmp_path / "m.zip")
    again = PCPPO.load(tmp_path / "m.zip")
    assert float(again.proximity_states.state[0].k) == pytest.approx(0.1 * 1.5**2)
    assert again.proximity.constraints[0].anchor.name == "halfway"


def test_initial_anchor_never_moves_and_its_gradient_is_l2_init():
    con = px.constraint(px.statistics.mean_action, "squared", px.anchors.initial(), k=0.5)
    p0 = {"w": jnp.ones((3, 2)), "ls": jnp.zeros(2)}
    obs = jnp.eye(3)
    s = con.init(p0, _jax_policy, obs)
    for scale in (2.0, -1.0, 3.0):
        p = jax.tree.map(lambda x, scale=scale: scale * x, p0)
        _, aux = con.penalty(s, p, _jax_policy, obs)
        s = con.update(s, p, aux)
        jax.tree.map(np.testing.assert_array_equal, s.anchor.params, p0)  # never moved
    # f = mu(s) = obs @ w = w (obs = I); d = mean (w0 - w)^2 over 6 entries; dpen/dw = k * 2 (w - w0) / 6
    w = jnp.full((3, 2), 3.0)
    grad = jax.grad(lambda q: con.penalty(s, q, _jax_policy, obs)[0])({"w": w, "ls": jnp.zeros(2)})
    np.testing.assert_allclose(grad["w"], 0.5 * 2 * (3.0 - 1.0) / 6, rtol=1e-6)
    assert pxt.anchors.initial is px.anchors.initial
    assert resolve({**ConstraintConfig().__dict__, "anchor": "initial"}).anchor.name == "initial"


def test_plugin_from_proxrl_train_round_trips_config_resume_and_sweep(plugin, tmp_path):
    from proxrl.cli import main
    from proxrl.config import from_dict
    from proxrl.runsets.sweep import sweep_units
    from proxrl.train import resume

    run = tmp_path / "run"
    args = ["train", "--env", "CartPole-v1", "--algo", "pc-ppo", "--import", "userplug", "--no-progress"]
    args += ["--num-envs", "2", "--ppo.num-steps", "32", "--ppo.num-minibatches", "2", "--ppo.num-epochs", "1"]
    args += ["--total-steps", "128", "--checkpoint-every", "1", "--run-dir", str(run)]
    args += ["--proximity.statistic", "entropy", "--proximity.distance", "power", "--proximity.distance-params", "p=3"]
    args += ["--proximity.anchor", "halfway", "--proximity.anchor-params", "rate=0.25"]
    args += ["--proximity.magnitude", "grow", "--proximity.magnitude-params", "factor=1.5", "--proximity.k", "0.1"]
    assert main(args) == 0
    meta = json.loads((run / "config.json").read_text())
    prox = meta["config"]["proximity"]
    assert (prox["anchor"], prox["anchor_params"]) == ("halfway", {"rate": 0.25})
    assert (prox["magnitude_params"], prox["distance_params"]) == ({"factor": 1.5}, {"p": 3})
    cfg = from_dict(meta["config"])
    assert cfg.proximity.anchor_params == {"rate": 0.25} and resolve(cfg.proximity).params["distance"].p == 3.0
    rows = (run / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    ks = [float(r.split(",")[header.index("proximity/entropy/k")]) for r in rows[1:]]
    assert ks == pytest.approx([0.1 * 1.5**i for i in range(len(ks))], rel=1e-6)
    # resume from the checkpoint before the last: the same k and parameters as the straight run
    straight = resume(run)  # nothing left to do: the finished run as it is
    ckpts = sorted((run / "checkpoints").glob("ckpt_*.msgpack"))
    ckpts[-1].unlink()
    resumed = resume(run)
    jax.tree.map(np.testing.assert_array_equal, resumed.params, straight.params)
    # a sweep spec names the plugin's parts and parameters like any field
    base = {"env": "CartPole-v1", "algo": "pc-ppo", "imports": ["userplug"]}
    base |= {f"proximity.{k}": v for k, v in {**SETTINGS, "statistic": "entropy"}.items() if k != "anchor_params"}
    spec = {"base": base, "grid": {"proximity.anchor_params": [{"rate": 0.25}, {"rate": 0.75}]}}
    units = sweep_units(spec, tmp_path / "sweep")
    assert sorted(u.config.proximity.anchor_params["rate"] for u, _ in units) == [0.25, 0.75]
    assert {u.config.proximity.magnitude for u, _ in units} == {"grow"}


def test_the_old_flat_fields_and_the_params_dicts_are_one_rule():
    """Old config.json files and flags (--proximity.decay, --proximity.huber-delta, --proximity.k-final ...)
    resolve as before; a *_params entry names the same parameter and wins."""
    from proxrl.config import from_dict

    old = {"algo": "pc-ppo", "proximity": {"distance": "huber", "huber_delta": 2.0, "decay": 0.9, "k": 0.3}}
    c = from_dict(old).proximity
    assert (c.anchor_params, c.distance_params, c.magnitude_params) == ({}, {}, {})
    r = resolve(c, num_updates=4)
    assert (r.params["distance"].delta, r.params["anchor"].decay, r.params["magnitude"].k) == (2.0, 0.9, 0.3)
    assert r.distance.keywords == {"delta": 2.0}  # the function the trainer always used: huber with delta bound
    same = resolve(ConstraintConfig(distance="huber", distance_params={"delta": 2.0}, decay=0.9, k=0.3))
    assert same.params == r.params
    lin = resolve(ConstraintConfig(magnitude="linear", k=0.0, k_final=0.2), num_updates=4)
    assert not lin.inactive and resolve(ConstraintConfig(k=0.0)).inactive
    assert resolve(ConstraintConfig(anchor="previous")).follows_params
    assert resolve(ConstraintConfig(decay=0.0)).follows_params and not resolve(ConstraintConfig()).follows_params
    with pytest.raises(ConfigError, match="num_updates"):
        resolve(ConstraintConfig(magnitude="linear"))  # the run's length is context, not a setting
