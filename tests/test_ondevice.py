"""The on-device trainer (proxrl.ondevice): its normaliser and rollout against the host's, and a short
run on the MJX Hopper.

The rollout is checked against :class:`proxrl.rollout.Collector` on a small point-mass task written
twice (NumPy for Gymnasium, JAX for the device) that ends episodes both ways, by termination and by
the time limit, so autoreset, the truncation bootstrap, normalisation order and episode bookkeeping
are all compared; it compiles in seconds. The Hopper run (one compile of the whole iteration, shared
by the tests through a module fixture) checks the real thing end to end.
"""

import csv
import math
import os
import signal
from pathlib import Path

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import proxrl
from proxrl import ConstraintConfig, PPOConfig, TrainConfig
from proxrl.checkpoint import CheckpointError
from proxrl.config import ConfigError, validate
from proxrl.envs import Normalizer
from proxrl.jax_envs import EnvState
from proxrl.learner import build_learner
from proxrl.nets import ActorCritic
from proxrl.ondevice import JaxNormalizer, make_rollout, make_trainer, resume_on_device, train_on_device
from proxrl.rollout import Collector
from proxrl.train import resume, train

LIMIT = 5  # time limit of the point mass
BOUND = 0.6  # it terminates beyond |x| > BOUND


def _dynamics(x, v, a):
    v = 0.8 * v + 0.25 * a
    x = x + v
    return x, v, 1.0 - x * x - 0.1 * a * a


class PointMass(gym.Env):
    """x, v <- x + v', 0.8 v + 0.25 a; reward 1 - x^2 - 0.1 a^2; terminated when |x| > BOUND."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.v = 0.05, 0.0
        return np.array([self.x, self.v]), {}

    def step(self, action):
        self.x, self.v, r = _dynamics(self.x, self.v, float(action[0]))
        return np.array([self.x, self.v]), r, abs(self.x) > BOUND, False, {}


class JaxPointMass:
    """The same task as pure JAX functions (the proxrl.jax_envs interface)."""

    obs_dim, act_dim, max_episode_steps = 2, 1, LIMIT
    action_low, action_high = np.array([-1.0], np.float32), np.array([1.0], np.float32)

    def reset(self, key):
        obs = jnp.array([0.05, 0.0], jnp.float32)
        z = jnp.zeros((), jnp.float32)
        return EnvState(obs, obs, z, jnp.zeros((), bool), jnp.zeros((), bool), jnp.zeros((), jnp.int32), {})

    def step(self, state, action):
        x, v, r = _dynamics(state.physics[0], state.physics[1], action[0])
        obs = jnp.stack([x, v])
        steps = state.steps + 1
        return EnvState(obs, obs, r, jnp.abs(x) > BOUND, steps >= LIMIT, steps, {})


def test_normalizer_matches_host_on_fixed_numbers():
    rng = np.random.default_rng(0)
    N, d, gamma = 4, 3, 0.99
    host = Normalizer(d, N, gamma, clip_obs=5.0, clip_reward=2.0)
    dev = JaxNormalizer(d, N, gamma, clip_obs=5.0, clip_reward=2.0)
    s = dev.init()
    for t in range(40):
        scale = np.array([1.0, 10.0, 100.0]) * (20.0 if t == 30 else 1.0)  # t=30: values that hit the clip
        obs = rng.normal([1.0, -2.0, 0.5], scale, (N, d))
        reward = rng.normal(1.0, 3.0, N) * (50.0 if t == 35 else 1.0)
        done = rng.random(N) < 0.2
        want_o, want_r = host.obs(obs), host.reward(reward, done)
        s, got_o = dev.obs(s, jnp.asarray(obs))
        s, got_r = dev.reward(s, jnp.asarray(reward), jnp.asarray(done))
        np.testing.assert_allclose(np.asarray(got_o), want_o, rtol=2e-5, atol=2e-5)
        np.testing.assert_allclose(np.asarray(got_r), want_r, rtol=2e-5, atol=2e-5)
        np.testing.assert_allclose(np.asarray(dev.apply_obs(s, obs)), host.apply_obs(obs), rtol=2e-5, atol=2e-5)
    assert (np.abs(want_o) <= 5.0).all() and (np.abs(np.asarray(got_r)) <= 2.0).all()
    back = dev.to_host(s)
    for k, v in host.state_dict().items():
        np.testing.assert_allclose(back.state_dict()[k], v, rtol=2e-5, atol=1e-5, err_msg=k)
    off = JaxNormalizer(d, N, gamma, normalize_obs=False, normalize_reward=False)
    s0 = off.init()
    np.testing.assert_array_equal(np.asarray(off.obs(s0, jnp.asarray(obs))[1]), obs.astype(np.float32))
    np.testing.assert_array_equal(np.asarray(off.reward(s0, jnp.asarray(reward), done)[1]), reward.astype(np.float32))


def test_rollout_matches_host_collector():
    """Same policy, same noise, same task: the device rollout is the host Collector's, step by step."""
    T, N, gamma = 24, 3, 0.99
    model = ActorCritic(2, 1, (8,), log_std_init=-0.3)
    params = model.init(jax.random.PRNGKey(3))
    noise = np.asarray(model.noise(jax.random.PRNGKey(4), (T, N)))
    envs = gym.vector.SyncVectorEnv(
        [lambda: gym.wrappers.TimeLimit(PointMass(), LIMIT)] * N, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
    )
    host_norm = Normalizer(2, N, gamma)
    collector = Collector(envs, model, [host_norm], T)
    collector.reset([0])
    want, returns, lengths = collector.collect(params, noise, 0)
    envs.close()

    dev_norm = JaxNormalizer(2, N, gamma)
    reset, collect = make_rollout(JaxPointMass(), model, dev_norm, N)
    state = reset(jax.random.PRNGKey(0))
    state, got, info = jax.jit(collect)(params, state, jnp.asarray(noise))

    dones = np.asarray(got.dones)
    np.testing.assert_array_equal(dones, want.dones)
    np.testing.assert_array_equal(np.asarray(got.truncated), want.truncated)
    assert want.truncated.sum() > 0 and (want.dones.sum() - want.truncated.sum()) > 0  # both kinds of ending
    for name in ("obs", "actions", "rewards", "final_obs", "last_obs"):
        np.testing.assert_allclose(np.asarray(getattr(got, name)), getattr(want, name), atol=5e-5, err_msg=name)
    # episodes in the host's order (step, then env)
    np.testing.assert_allclose(np.asarray(info["ep_ret"])[dones > 0], returns[0], atol=1e-5)
    np.testing.assert_array_equal(np.asarray(info["ep_len"])[dones > 0], lengths[0])
    np.testing.assert_allclose(np.asarray(state.ep_ret), collector.ep_ret, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(state.ep_len), collector.ep_len)
    back = dev_norm.to_host(state.norm).state_dict()
    for k, v in host_norm.state_dict().items():
        np.testing.assert_allclose(back[k], v, rtol=1e-5, atol=1e-5, err_msg=k)
    assert int(np.asarray(info["bad_env"]).sum()) == 0 and int(np.asarray(info["bad_action"]).sum()) == 0


def _tiny(**changes):
    base = dict(
        algo="pc-ppo",
        num_envs=4,
        total_steps=4 * 16 * 2,
        ppo=PPOConfig(num_steps=16, num_minibatches=2, num_epochs=2),
        progress=False,
        tensorboard=False,
    )
    return TrainConfig(**(base | changes))


def _changed(a, b):
    return any(not np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def _check_rows(result, cfg):
    assert [r["iteration"] for r in result.metrics] == list(range(1, cfg.num_iterations + 1))
    assert [r["global_step"] for r in result.metrics] == [cfg.batch_size * i for i in range(1, cfg.num_iterations + 1)]
    for row in result.metrics:
        for k in ("losses/total", "losses/policy_loss", "losses/value_loss", "losses/entropy", "charts/sps"):
            assert math.isfinite(row[k]), (k, row)
        assert row["charts/sps"] > 0 and row["env/nonfinite"] == 0 and row["losses/nonfinite"] == 0
    assert all(math.isfinite(c) and c > 0 for c in result.timing.call_s) and result.timing.compile_s > 0


def test_train_on_device_point_mass_partial_last_call():
    """3 iterations at 2 per call: the last call runs one and skips one (its metrics are not reported)."""
    cfg = _tiny(total_steps=4 * 16 * 3)
    env = JaxPointMass()
    r = train_on_device(cfg, env=env, iterations_per_call=2)
    _check_rows(r, cfg)
    assert len(r.timing.call_s) == 2 and all(math.isfinite(m["charts/episodic_return"]) for m in r.metrics)
    _, _, init = build_learner(cfg, env.obs_dim, env.act_dim)
    assert _changed(init.params, r.params)
    assert int(r.learner.iteration) == 3
    # the normaliser saw the first observations and every step of the 3 iterations
    assert r.normalizer.obs_rms.count == pytest.approx(4 * (16 * 3 + 1) + 1e-4)
    assert r.normalizer.ret_rms.count == pytest.approx(4 * 16 * 3 + 1e-4)


def test_unsupported_configurations_are_refused_before_compiling():
    env = JaxPointMass()
    with pytest.raises(ConfigError, match="num_seeds"):
        make_trainer(_tiny(num_seeds=2), env)
    with pytest.raises(ConfigError, match="iterations_per_call"):
        make_trainer(_tiny(), env, iterations_per_call=0)
    with pytest.raises(ConfigError, match="no JAX port"):
        make_trainer(_tiny(env="Walker2d-v5"))


def _stop_after(iteration):
    """A callback that sends this process SIGINT after ``iteration`` (0-based): the loop stops cleanly."""

    def cb(it, row):
        if it == iteration:
            os.kill(os.getpid(), signal.SIGINT)

    return cb


@pytest.mark.parametrize("per_call", [1, 2])
def test_on_device_run_dir_checkpoints_and_exact_resume(tmp_path, per_call):
    """The on-device source in the one training loop: metrics.csv, checkpoints, SIGINT and an exact resume."""
    env = JaxPointMass()
    total = dict(total_steps=4 * 16 * 6, checkpoint_every=3)
    straight = train_on_device(_tiny(run_dir=str(tmp_path / "a"), **total), env=env, iterations_per_call=per_call)
    cut = train_on_device(
        _tiny(run_dir=str(tmp_path / "b"), **total), env=env, iterations_per_call=per_call, callback=_stop_after(1)
    )
    assert cut.interrupted and len(cut.metrics) == 2
    again = resume_on_device(tmp_path / "b", env=env, iterations_per_call=per_call)
    assert not again.interrupted
    for x, y in zip(jax.tree.leaves(straight.learner), jax.tree.leaves(again.learner), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    for k, v in straight.normalizer.state_dict().items():
        np.testing.assert_array_equal(again.normalizer.state_dict()[k], v, err_msg=k)
    rows = list(csv.DictReader((tmp_path / "b" / "metrics.csv").read_text().splitlines()))
    assert [int(r["iteration"]) for r in rows] == list(range(1, 7))
    want = list(csv.DictReader((tmp_path / "a" / "metrics.csv").read_text().splitlines()))
    for r, w in zip(rows, want, strict=True):
        assert r["total"] == w["total"] and r["episodic_return"] == w["episodic_return"]
    # every 3 iterations (at 2 per call: the call that ends at 4 holds iteration 3), the last, and the stop
    names = sorted(p.name for p in (tmp_path / "a" / "checkpoints").iterdir())
    assert names[-1] == "ckpt_00000006.msgpack"
    assert ("ckpt_00000003.msgpack" if per_call == 1 else "ckpt_00000004.msgpack") in names


def test_on_device_and_host_checkpoints_do_not_mix(tmp_path):
    env = JaxPointMass()
    cfg = _tiny(run_dir=str(tmp_path / "dev"), checkpoint_every=1)
    train_on_device(cfg, env=env, callback=_stop_after(0))
    with pytest.raises(CheckpointError, match="written by the device training loop.*resume_on_device"):
        resume(tmp_path / "dev")
    gym.register("ProxrlPointMass-v0", entry_point=PointMass, max_episode_steps=LIMIT)
    try:
        host = _tiny(env="ProxrlPointMass-v0", env_backend="gymnasium-sync", run_dir=str(tmp_path / "host"))
        train(host, callback=_stop_after(0))
        with pytest.raises(CheckpointError, match="written by the host training loop.*proxrl resume"):
            resume_on_device(tmp_path / "host", env=env)
    finally:
        gym.registry.pop("ProxrlPointMass-v0", None)


def test_env_backend_jax_is_checked_before_anything_compiles():
    with pytest.raises(ConfigError, match="env.*no JAX port.*Hopper-v5"):
        validate(_tiny(env="Walker2d-v5", env_backend="jax"))
    with pytest.raises(ConfigError, match="num_seeds"):
        validate(_tiny(env_backend="jax", num_seeds=2))
    with pytest.raises(ConfigError, match="env_kwargs"):
        validate(_tiny(env_backend="jax", env_kwargs={"ctrl_cost_weight": 0.1}))
    with pytest.raises(ConfigError, match="device_iterations"):
        validate(_tiny(env_backend="jax", device_iterations=0))


@pytest.fixture(scope="module")
def hopper_run(tmp_path_factory):
    """proxrl.train with env_backend 'jax': the on-device source through the command line's entry point."""
    pytest.importorskip("mujoco.mjx", reason="needs mujoco-mjx: pip install proxrl[mjx]")
    run_dir = tmp_path_factory.mktemp("mjx") / "run"
    cfg = _tiny(proximity=ConstraintConfig(statistic="entropy", k=0.01), env_backend="jax", run_dir=str(run_dir))
    return cfg, train(cfg)


@pytest.mark.slow
@pytest.mark.xdist_group("ondevice_hopper")  # one worker builds the fixture (an MJX compile of ~1 min), not two
def test_a_jax_backend_run_loads_and_acts_on_gymnasium_hopper(hopper_run):
    """Its checkpoint records Gymnasium's spaces, so proxrl.load and eval work on the real Hopper-v5."""
    cfg, r = hopper_run
    policy = proxrl.load(cfg.run_dir)
    env = gym.make("Hopper-v5")
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs, deterministic=True)
    env.close()
    assert np.shape(action) == (3,) and np.isfinite(action).all()
    assert (Path(cfg.run_dir) / "metrics.csv").exists()


@pytest.mark.xdist_group("ondevice_hopper")
def test_train_on_device_hopper(hopper_run):
    cfg, r = hopper_run
    _check_rows(r, cfg)
    _, _, init = build_learner(cfg, 11, 3)
    assert _changed(init.params, r.params)
    assert int(r.learner.iteration) == cfg.num_iterations
    assert "proximity/entropy/distance" in r.metrics[-1] and math.isfinite(r.metrics[-1]["proximity/entropy/distance"])
    # a random policy falls within ~10-40 steps: episodes end and their returns are Hopper's (~1 per step)
    episodes = sum(m["charts/episodes"] for m in r.metrics)
    assert episodes > 0
    rets = [m["charts/episodic_return"] for m in r.metrics if m["charts/episodes"] > 0]
    lens = [m["charts/episodic_length"] for m in r.metrics if m["charts/episodes"] > 0]
    assert all(0 < ret < 2 * ln + 5 for ret, ln in zip(rets, lens, strict=True))
    assert r.normalizer.obs_rms.count == pytest.approx(4 * (16 * 2 + 1) + 1e-4)
    assert np.isfinite(r.normalizer.obs_rms.mean).all() and (r.normalizer.obs_rms.var > 0).all()
