"""Saved programs (proxrl.aot): read back instead of traced, the same bits as plain ``jax.jit``."""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import proxrl.aot as aot
from proxrl.config import TrainConfig


class State(NamedTuple):
    w: dict
    step: jax.Array


def _fn(calls: list):
    def step(state: State, x: np.ndarray) -> tuple[State, dict]:
        calls.append(1)  # once per trace
        w = jax.tree.map(lambda a: a - 0.1 * jnp.tanh(a * x.sum()), state.w)
        return State(w, state.step + 1), {"norm": sum(jnp.sum(a * a) for a in jax.tree.leaves(w))}

    return step


def _state() -> State:
    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    w = {"a": jax.random.normal(k1, (3, 4)), "b": {"c": jax.random.normal(k2, (5,))}}
    return State(w, jnp.zeros((), jnp.int32))


def _bytes(tree) -> list[bytes]:
    return [np.asarray(x).tobytes() for x in jax.tree.leaves(tree)]


def test_a_saved_program_is_read_back_untraced_with_the_plain_jit_bits(monkeypatch, tmp_path):
    """The first wrapper traces and writes the program; a second one (a later process) reads it and never
    calls the Python function; both give ``jax.jit``'s bytes, call after call, the state donated."""
    monkeypatch.setattr(aot, "programs_dir", lambda: tmp_path)
    x = np.linspace(-1, 1, 7, dtype=np.float32)
    plain_calls: list = []
    plain = jax.jit(_fn(plain_calls), donate_argnums=(0,))
    want, s = [], _state()
    for _ in range(3):
        s, m = plain(s, x)
        want.append(_bytes((s, m)))

    for expected_traces, source in ((1, "new"), (0, "saved")):
        calls: list = []
        f = aot.jit(_fn(calls), "step", "test", donate_argnums=(0,))
        s = _state()
        for i in range(3):
            s, m = f(s, x)
            assert _bytes((s, m)) == want[i], f"call {i + 1} differs from jax.jit ({source})"
        assert isinstance(s, State) and set(m) == {"norm"}
        assert (len(calls), f.source) == (expected_traces, source)
    assert [p.name.split("-")[0] for p in tmp_path.iterdir()] == ["step"]


def test_another_key_shape_or_damaged_file_traces_again(monkeypatch, tmp_path):
    monkeypatch.setattr(aot, "programs_dir", lambda: tmp_path)
    x = np.ones(7, np.float32)
    calls: list = []
    aot.jit(_fn(calls), "step", "one")(_state(), x)
    aot.jit(_fn(calls), "step", "two")(_state(), x)  # another key
    aot.jit(_fn(calls), "step", "one")(_state(), np.ones(6, np.float32))  # another shape
    assert len(calls) == 3 and len(list(tmp_path.iterdir())) == 3
    for p in tmp_path.iterdir():
        p.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00not a program")
    f = aot.jit(_fn(calls), "step", "one")
    s, _ = f(_state(), x)
    want, _ = jax.jit(_fn([]))(_state(), x)
    assert f.source == "new" and len(calls) == 4 and _bytes(s) == _bytes(want)
    with pytest.raises(TypeError, match="called with a tree unlike its first call's"):
        f({"other": x}, x)


def test_no_key_or_no_cache_is_the_plain_jit(monkeypatch, tmp_path):
    x = np.ones(7, np.float32)
    assert not isinstance(aot.jit(_fn([]), "step", None), aot._Saved)
    monkeypatch.setattr(aot, "programs_dir", lambda: None)
    calls: list = []
    f = aot.jit(_fn(calls), "step", "k")
    f(_state(), x), f(_state(), x)
    assert f.source == "plain" and len(calls) == 1


def test_program_key_holds_every_setting_but_those_that_cannot_change_a_program():
    from proxrl.nets import ActorCritic

    model = ActorCritic(11, 3)
    key = lambda cfg: aot.program_key(cfg, model, 11, 3)  # noqa: E731
    base = TrainConfig()
    same = [
        TrainConfig(seed=7),
        TrainConfig(run_dir="/tmp/somewhere"),
        TrainConfig(progress=False, tensorboard=False),
        TrainConfig(checkpoint_every=3),
    ]
    assert all(key(c) == key(base) for c in same)
    other = [
        TrainConfig(ppo={"learning_rate": 1e-3}),
        TrainConfig(proximity={"k": 0.02}),
        TrainConfig(total_steps=2048),  # the learning-rate annealing's length
        TrainConfig(update="exact"),
        TrainConfig(policy={"log_std_init": -1.0}),
    ]
    assert len({key(c) for c in [base, *other]}) == 1 + len(other)
    assert aot.program_key(base, model, 11, 4) != key(base)
    assert aot.program_key(TrainConfig(imports=("json",)), model, 11, 3) is None  # a plugin's code: not saved


def test_a_network_or_extension_from_outside_proxrl_is_never_saved(monkeypatch):
    """A builder from a plugin (its module is not proxrl's, or None for code made by exec) turns saving off."""
    from proxrl.nets import NETWORKS, ActorCritic

    model = ActorCritic(11, 3)
    assert aot.program_key(TrainConfig(), model, 11, 3) is not None
    made_by_exec = eval("lambda cfg, obs_space, act_space: None", {})
    assert made_by_exec.__module__ is None
    for builder in (made_by_exec, _fn):
        monkeypatch.setitem(NETWORKS, "plugin_net", builder)
        assert aot.program_key(TrainConfig(), model, 11, 3) is None


WALL = ("charts/sps", "charts/time")
"""Metrics of the wall clock, not of the run."""


@pytest.mark.slow
def test_a_training_run_from_saved_programs_has_the_plain_jit_bits(monkeypatch, tmp_path):
    """PC-PPO, twice with saved programs (written, then read back: no trace of the update or the initial
    state) and once with the plain jit: the same learner bytes and metrics."""
    from jax import monitoring

    import proxrl.train as ptrain

    traced: list[str] = []

    def listen(name, secs, **kw):
        if name == "/jax/core/compile/jaxpr_trace_duration":
            traced.append(kw.get("fun_name", ""))

    monitoring.register_event_duration_secs_listener(listen)
    cfg = TrainConfig(env="Hopper-v5", algo="pc-ppo", total_steps=4096, progress=False, env_processes=1)
    runs = []
    for where in (None, tmp_path, tmp_path):
        monkeypatch.setattr(aot, "programs_dir", lambda where=where: where)
        traced.clear()
        res = ptrain.train(cfg)
        rows = [sorted((k, v) for k, v in r.items() if k not in WALL) for r in res.metrics]
        runs.append((_bytes(res.learner), rows, list(traced)))
    assert runs[0][:2] == runs[1][:2] == runs[2][:2]
    assert {"update", "init"} <= set(runs[0][2])
    assert {"update", "init", "flat"}.isdisjoint(runs[2][2]), runs[2][2]
    assert sorted(p.name.split("-")[0] for p in tmp_path.iterdir()) == ["init", "update"]
