"""The EnvPool backend: SAME_STEP autoreset from EnvPool's next-step autoreset, time limit, seeding,
errors, and a short training run."""

import inspect
import math
import sys
from types import SimpleNamespace

import numpy as np
import pytest

envpool = pytest.importorskip("envpool")

from proxrl import PPOConfig, TrainConfig, train  # noqa: E402
from proxrl.config import ConfigError  # noqa: E402
from proxrl.envpool_backend import EnvPoolVectorEnv  # noqa: E402
from proxrl.envs import Normalizer, make_vec_env, probe_env  # noqa: E402
from proxrl.envstate import get_env_states  # noqa: E402

ENV = "Hopper-v5"


def raw_pool(seeds, **kw):
    """EnvPool itself, with its own time limit and next-step autoreset: the reference."""
    n = len(seeds)
    return envpool.make(ENV, env_type="gymnasium", num_envs=n, batch_size=n, env_seed=list(seeds), **kw)


class Recorder:
    """Passes everything to the vector env and keeps the actions ``step`` received."""

    def __init__(self, envs):
        self._envs, self.actions = envs, []

    def __getattr__(self, name):
        return getattr(self._envs, name)

    def step(self, actions):
        self.actions.append(np.array(actions, np.float64))
        return self._envs.step(actions)


def replay(actions, seeds):
    """Replay ``actions`` on the reference pool, giving every finished env EnvPool's own reset step
    (its action is ignored); returns per-step (obs, reward, terminated, truncated, reset obs after
    the step or None) and the finished episodes' returns and lengths in the order they ended."""
    ref = raw_pool(seeds)
    ref.reset()
    n = len(seeds)
    ids = np.arange(n, dtype=np.int32)
    pending = np.zeros(n, bool)
    ep_ret, ep_len = np.zeros(n), np.zeros(n, int)
    steps, returns, lengths = [], [], []
    for a in actions:
        o, r, te, tr, info = ref.step(a, ids)
        assert (info["elapsed_step"] > 0).all()  # every action reached a live episode
        ep_ret += r
        ep_len += 1
        done = te | tr
        returns += [float(ep_ret[i]) for i in np.flatnonzero(done)]
        lengths += [int(ep_len[i]) for i in np.flatnonzero(done)]
        ep_ret[done], ep_len[done] = 0.0, 0
        first = None
        if done.any():  # EnvPool's autoreset: one step of the finished envs, action ignored, reward 0
            pending = done
            ro, rr, _, _, rinfo = ref.step(np.zeros((int(done.sum()), 3)), ids[pending])
            assert (rinfo["elapsed_step"] == 0).all() and (rr == 0).all()
            first = np.full((n, o.shape[1]), np.nan)
            first[rinfo["env_id"]] = ro
        steps.append((o.copy(), r.astype(np.float64), te.copy(), tr.copy(), first))
    ref.close()
    return steps, returns, lengths


def test_same_step_autoreset_matches_envpools_own_autoreset():
    n, T = 4, 120
    envs = EnvPoolVectorEnv(ENV, n)
    envs.reset(seed=3)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (T, n, 3))
    ref, ref_returns, _ = replay(actions, [3 + i for i in range(n)])
    transitions = ends = 0
    for t in range(T):
        obs, reward, term, trunc, info = envs.step(actions[t])
        assert obs.dtype == np.float64 and reward.dtype == np.float64
        assert term.dtype == bool and trunc.dtype == bool
        r_obs, r_rew, r_term, _, r_first = ref[t]
        transitions += n
        np.testing.assert_array_equal(reward, r_rew)
        np.testing.assert_array_equal(term, r_term)
        assert not trunc.any()  # random actions never reach the time limit
        done = term | trunc
        for i in range(n):
            if done[i]:  # the first observation of the next episode, and the true final one aside
                ends += 1
                np.testing.assert_array_equal(info["final_obs"][i], r_obs[i])
                np.testing.assert_array_equal(obs[i], r_first[i])
                assert not np.array_equal(obs[i], r_obs[i])
            else:
                np.testing.assert_array_equal(obs[i], r_obs[i])
                assert "final_obs" not in info or info["final_obs"][i] is None
    assert transitions == T * n and ends == len(ref_returns) and ends >= 8
    envs.close()


def _collector(envs, T):
    from proxrl.rollout import Collector

    model = SimpleNamespace(obs_dim=11, act_dim=3, kind="gaussian", action_dtype=np.float32)
    norm = Normalizer(11, envs.num_envs, 0.99)
    if "normalizers" in inspect.signature(Collector).parameters:
        collector = Collector(envs, model, [norm], T)
        collector.reset([5])
    else:
        collector = Collector(envs, model, norm, T)
        collector.reset(5)
    return collector


def test_collector_episodes_match_envpool_accounting(monkeypatch):
    import proxrl.rollout

    # the "policy" returns its noise: actions drawn here, some beyond the bounds (the Collector clips)
    monkeypatch.setattr(proxrl.rollout, "act", lambda model, params, obs, noise: noise)
    n, T = 4, 64
    envs = Recorder(EnvPoolVectorEnv(ENV, n))
    collector = _collector(envs, T)
    noise = np.random.default_rng(1).uniform(-1.2, 1.2, (T, n, 3)).astype(np.float32)
    rollout, returns, lengths = collector.collect(None, noise, 0)
    if returns and isinstance(returns[0], list):  # per seed
        returns, lengths = returns[0], lengths[0]
    assert len(envs.actions) == T and collector.global_step == T * n
    assert np.asarray(rollout.obs if hasattr(rollout, "obs") else rollout[0]).shape[:2] == (T, n)
    assert np.abs(np.array(envs.actions)).max() <= 1.0
    _, ref_returns, ref_lengths = replay(envs.actions, [5 + i for i in range(n)])
    assert len(returns) >= 4
    assert lengths == ref_lengths
    np.testing.assert_allclose(returns, ref_returns, rtol=0, atol=1e-9)
    envs.close()


def test_time_limit_is_gymnasiums_a_termination_on_the_last_step_is_both():
    n, k = 64, 15
    envs = EnvPoolVectorEnv(ENV, n, max_episode_steps=k)
    envs.reset(seed=0)
    free = raw_pool(range(n))  # EnvPool's own flags (limit 1000) for the first episode of each env
    free.reset()
    rng = np.random.default_rng(2)
    alive = np.ones(n, bool)  # first episode still running
    for t in range(k):
        a = rng.uniform(-1, 1, (n, 3))
        _, _, term, trunc, info = envs.step(a)
        _, _, f_term, _, _ = free.step(a)
        np.testing.assert_array_equal(term[alive], f_term[alive])
        if t < k - 1:
            assert not trunc.any()
            alive &= ~f_term
    np.testing.assert_array_equal(trunc, alive)  # exactly the episodes that reached step k
    both, only_trunc = alive & f_term, alive & ~f_term
    assert both.any() and term[both].all()  # terminated on the last step: terminated and truncated
    assert only_trunc.any() and not term[only_trunc].any()
    assert all(info["final_obs"][i] is not None for i in np.flatnonzero(trunc))
    envs.close()
    free.close()


def test_same_seed_same_observations_and_list_seeds():
    def run(seed):
        envs = EnvPoolVectorEnv(ENV, 3)
        obs = [envs.reset(seed=seed)[0]]
        rng = np.random.default_rng(0)
        for _ in range(60):
            obs.append(envs.step(rng.uniform(-1, 1, (3, 3)))[0])
        envs.close()
        return np.array(obs)

    a, b = run(11), run(11)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, run(12))
    envs = EnvPoolVectorEnv(ENV, 3)
    first = envs.reset(seed=[11, 12, 13])[0]
    np.testing.assert_array_equal(first, a[0])
    envs.step(np.zeros((3, 3)))
    np.testing.assert_array_equal(envs.reset(seed=11)[0], a[0])  # a seed rebuilds the pool
    envs.close()


def test_unknown_id_and_missing_envpool_are_config_errors(monkeypatch):
    with pytest.raises(ConfigError, match=r"Hopper-v9.*supports: .*Hopper-v5") as e:
        make_vec_env("Hopper-v9", 2, "envpool")
    assert e.value.field == "env_backend"
    with pytest.raises(ConfigError, match="Breakout-v5"):  # in EnvPool, but not offered here
        make_vec_env("Breakout-v5", 2, "envpool")
    with pytest.raises(ConfigError, match="env_backend"):
        make_vec_env(ENV, 2, "brax")
    monkeypatch.setitem(sys.modules, "envpool", None)
    with pytest.raises(ConfigError, match=r"pip install proxrl\[envpool\]") as e:
        make_vec_env(ENV, 2, "envpool")
    assert e.value.field == "env_backend"


def test_checks_run_and_state_is_not_captured():
    envs = make_vec_env(ENV, 2, "envpool")  # check_spaces and probe_env ran
    probe_env(ENV, envs)
    assert envs.single_observation_space.shape == (11,) and envs.single_action_space.shape == (3,)
    assert get_env_states(envs) is None
    envs.close()


def test_short_training_run_is_finite():
    cfg = TrainConfig(
        env=ENV,
        env_backend="envpool",
        algo="ppo",
        total_steps=4096,
        num_envs=4,
        ppo=PPOConfig(num_steps=256, num_minibatches=4, num_epochs=2),
        progress=False,
        tensorboard=False,
    )
    result = train(cfg)
    assert len(result.metrics) == 4
    last = result.metrics[-1]
    assert last["global_step"] == 4096
    losses = {k: v for k, v in last.items() if k.startswith("losses/")}
    assert "losses/total" in losses and "losses/value_loss" in losses
    assert all(math.isfinite(v) for v in losses.values()), losses
    assert last["losses/nonfinite"] == 0
    assert result.metrics[-1]["charts/episodes"] > 0 and math.isfinite(last["charts/episodic_return"])


def test_resume_warns_that_envpool_state_is_not_captured(tmp_path):
    from proxrl.train import resume

    cfg = TrainConfig(
        env=ENV,
        env_backend="envpool",
        total_steps=512,
        num_envs=2,
        ppo=PPOConfig(num_steps=64, num_minibatches=2, num_epochs=1),
        progress=False,
        tensorboard=False,
        run_dir=str(tmp_path / "run"),
        checkpoint_every=1,
    )
    train(cfg)
    checkpoints = sorted((tmp_path / "run" / "checkpoints").glob("ckpt_*.msgpack"))
    checkpoints[-1].unlink()  # as if stopped before the last iteration
    with pytest.warns(UserWarning, match="not be bit-identical"):
        result = resume(tmp_path / "run")
    assert result.metrics[-1]["global_step"] == 512
