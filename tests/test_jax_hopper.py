"""The MJX Hopper (proxrl.jax_envs.hopper) against Gymnasium's Hopper-v5 from the same states.

Tolerances: MJX runs in float32, MuJoCo in float64. One float32 rounding of a position near 1 is
~1e-7; the reward's x-velocity divides a position difference by dt = 0.008 (x125), and the
contact-rich dynamics let rounding differences grow step by step. Measured on trajectories like
these (CPU, MuJoCo 4.0.1, mujoco-mjx 3.17.0, 6 seeds, up to 40 steps, 12-30 of them with the foot
on the floor): observations within 1.3e-5, rewards within 1.9e-6, the same termination step. The
bounds below are 5-10x those: loose enough for another XLA backend's rounding, tight enough that a
modelling difference (a wrong term, frame skip, clip, sign or index: >= 1e-3 here) fails. Longer
runs drift further (zero actions: 4e-3 in the observation by the fall at step 141, which both
simulators still place at the same step), as any two float precisions do on this system.
"""

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mujoco.mjx", reason="needs mujoco-mjx: pip install proxrl[mjx]")

from proxrl.jax_envs import make  # noqa: E402
from proxrl.jax_envs.hopper import Hopper  # noqa: E402

# one xdist worker runs the module, so the jitted MJX step (about 30 s to compile) is compiled once, not per worker
pytestmark = pytest.mark.xdist_group("jax_hopper")

OBS_ATOL = 1e-4
REWARD_ATOL = 1e-5


@pytest.fixture(scope="module")
def hopper():
    """One Hopper and its jitted functions, compiled once for the module."""
    env = Hopper()
    return env, jax.jit(env.reset_to), jax.jit(env.step)


def _gym_hopper():
    return gym.make("Hopper-v5")


def test_model_and_spaces_are_gymnasiums(hopper):
    env, _, _ = hopper
    g = _gym_hopper()
    u = g.unwrapped
    assert env.obs_dim == g.observation_space.shape[0] == 11
    assert env.act_dim == g.action_space.shape[0] == 3
    np.testing.assert_array_equal(env.action_low, g.action_space.low)
    np.testing.assert_array_equal(env.action_high, g.action_space.high)
    assert env.frame_skip == u.frame_skip and env.dt == pytest.approx(u.dt)
    assert env.max_episode_steps == g.spec.max_episode_steps == 1000
    np.testing.assert_array_equal(env.init_qpos, u.init_qpos.astype(np.float32))
    assert env.mj_model.opt.integrator == u.model.opt.integrator  # RK4
    assert env.mj_model.opt.timestep == u.model.opt.timestep
    g.close()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_trajectories_match_gymnasium(hopper, seed):
    """Same initial state, same actions: same observations, rewards and termination step."""
    env, reset_to, step = hopper
    rng = np.random.default_rng(seed)
    g = _gym_hopper()
    g.reset(seed=seed)
    u = g.unwrapped
    qpos = u.init_qpos + rng.uniform(-5e-3, 5e-3, u.model.nq)
    qvel = u.init_qvel + rng.uniform(-5e-3, 5e-3, u.model.nv)
    u.set_state(qpos, qvel)
    s = reset_to(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32))
    np.testing.assert_allclose(np.asarray(s.obs), u._get_obs(), atol=OBS_ATOL, rtol=0)
    contact_steps, n = 0, 0
    # small actions keep it up longer (the foot lands after ~10 steps), a few large ones test the clamp
    scale = 0.3 if seed < 2 else 1.5
    for n in range(1, 41):  # noqa: B007
        a = (scale * rng.uniform(-1, 1, 3)).astype(np.float32)
        obs, reward, term, trunc, _ = g.step(a)
        s = step(s, jnp.asarray(a))
        contact_steps += int(any(u.data.contact[i].dist < 0 for i in range(u.data.ncon)))
        np.testing.assert_allclose(np.asarray(s.obs), obs, atol=OBS_ATOL, rtol=0, err_msg=f"step {n}")
        assert abs(float(s.reward) - reward) < REWARD_ATOL, (n, float(s.reward), reward)
        assert bool(s.terminated) == term, n
        assert not bool(s.truncated) and not trunc
        assert int(s.steps) == n
        if term:
            break
    assert n >= 10
    assert contact_steps > 0, "the trajectory never touched the floor: contacts untested"
    g.close()


def _gym_healthy(qpos, qvel):
    g = _gym_hopper()
    g.reset(seed=0)
    g.unwrapped.set_state(np.asarray(qpos, np.float64), np.asarray(qvel, np.float64))
    out = g.unwrapped.is_healthy
    g.close()
    return out


@pytest.mark.parametrize(
    "change",
    [
        {},
        {"qpos": (1, 0.69)},  # z below 0.7
        {"qpos": (1, 0.71)},
        {"qpos": (2, 0.21)},  # torso angle outside (-0.2, 0.2)
        {"qpos": (2, -0.21)},
        {"qpos": (2, 0.19)},
        {"qpos": (3, -100.5)},  # a joint outside the state range
        {"qvel": (0, 150.0)},  # qvel[0] is part of state_vector()[2:]
        {"qvel": (5, -99.0)},
        {"qpos": (0, 500.0)},  # x is not checked
    ],
)
def test_healthy_rules_are_gymnasiums(hopper, change):
    env, _, _ = hopper
    qpos = np.array(env.init_qpos, np.float64)
    qvel = np.zeros(env.nv)
    for name, (i, v) in change.items():
        (qpos if name == "qpos" else qvel)[i] = v
    ours = bool(env.is_healthy(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32)))
    assert ours == _gym_healthy(qpos, qvel)


def test_unhealthy_step_terminates_without_healthy_reward(hopper):
    env, reset_to, step = hopper
    qpos = np.array(env.init_qpos)
    qpos[2] = 0.5  # far outside the angle range
    s = step(reset_to(jnp.asarray(qpos), jnp.zeros(env.nv)), jnp.zeros(3))
    assert bool(s.terminated)
    assert float(s.info["reward_survive"]) == 0.0
    assert float(s.reward) == pytest.approx(float(s.info["reward_forward"]), abs=1e-6)


def test_time_limit_truncates_at_step_1000(hopper):
    env, reset_to, step = hopper
    s = reset_to(jnp.asarray(env.init_qpos), jnp.zeros(env.nv))
    s = step(s._replace(steps=jnp.asarray(998, jnp.int32)), jnp.zeros(3))
    assert int(s.steps) == 999 and not bool(s.truncated)
    s = step(s, jnp.zeros(3))
    assert int(s.steps) == 1000 and bool(s.truncated) and not bool(s.terminated)


def test_reset_noise_is_uniform_5e_3_and_vmaps(hopper):
    env, _, _ = hopper
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 512))
    dq = np.asarray(states.physics.qpos) - env.init_qpos
    dv = np.asarray(states.physics.qvel)
    for d in (dq, dv):
        assert d.shape == (512, 6)
        assert np.abs(d).max() <= 5e-3 + 1e-7
        assert np.abs(d).max() > 4.5e-3  # it does spread over the whole interval
        assert abs(d.mean()) < 5e-4 and d.std() == pytest.approx(5e-3 / np.sqrt(3), rel=0.1)
    obs = np.asarray(states.obs)
    np.testing.assert_array_equal(obs[:, :5], np.asarray(states.physics.qpos)[:, 1:])
    np.testing.assert_array_equal(obs[:, 5:], dv)
    assert not np.asarray(states.terminated).any() and (np.asarray(states.steps) == 0).all()


def test_make_knows_hopper_only():
    from proxrl.config import ConfigError

    assert isinstance(make("Hopper-v5"), Hopper)
    with pytest.raises(ConfigError, match="Hopper-v5"):
        make("Hoper-v5")
