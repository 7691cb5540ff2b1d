"""proxrl.fast_mujoco: the fast vector step must give exactly what Gymnasium's SyncVectorEnv gives."""

import gymnasium as gym
import jax
import numpy as np
import pytest

from proxrl import PPOConfig, TrainConfig
from proxrl import fast_mujoco as fm
from proxrl.envs import make_vec_env
from proxrl.envstate import get_env_states, set_env_states
from proxrl.train import train


def _sync(env_id: str, n: int, **kwargs) -> gym.vector.VectorEnv:
    return gym.make_vec(
        env_id,
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
        **kwargs,
    )


def _compare(env_id: str, steps: int, n: int = 4, scale: float = 0.5, make=None, **kwargs) -> tuple[int, int]:
    """Step Gymnasium's SyncVectorEnv and ``make(env_id, n, **kwargs)`` (default: MujocoVectorEnv) with the
    same float32 actions; assert identical outputs; return the numbers of terminations and truncations."""
    ref, fast = _sync(env_id, n, **kwargs), (make or fm.MujocoVectorEnv)(env_id, n, **kwargs)
    seeds = [7 + i for i in range(n)]
    o_ref, _ = ref.reset(seed=seeds)
    o_fast, _ = fast.reset(seed=seeds)
    assert np.array_equal(o_ref, o_fast) and o_ref.dtype == o_fast.dtype
    space = ref.single_action_space
    rng = np.random.default_rng(0)
    n_term = n_trunc = 0
    for t in range(steps):
        a = np.clip(rng.normal(0.0, scale, (n, *space.shape)), space.low, space.high).astype(np.float32)
        r = ref.step(a)
        f = fast.step(a)
        for k, what in enumerate(("observation", "reward", "terminated", "truncated")):
            assert np.array_equal(r[k], f[k]), f"{env_id} step {t}: {what} differs"
            assert r[k].dtype == f[k].dtype, f"{env_id}: {what} dtype {r[k].dtype} vs {f[k].dtype}"
        done = r[2] | r[3]
        for i in np.flatnonzero(done):
            assert np.array_equal(r[4]["final_obs"][i], f[4]["final_obs"][i]), f"{env_id} step {t}: final obs"
        n_term += int(r[2].sum())
        n_trunc += int((r[3] & ~r[2]).sum())
    ref.close()
    fast.close()
    return n_term, n_trunc


@pytest.mark.parametrize("env_id", sorted(fm.TASKS))
def test_bit_identical_to_sync_vector_env_with_terminations_and_truncations(env_id):
    # a short time limit makes truncations happen; large random actions make the walkers fall
    n_term, n_trunc = _compare(env_id, 400, scale=1.0, max_episode_steps=20)
    assert n_trunc > 0
    if env_id in ("Hopper-v5", "Walker2d-v5"):  # they fall; HalfCheetah never ends, Ant rarely flips
        assert n_term > 0


def test_bit_identical_over_long_episodes_on_hopper():
    # small actions: Hopper stands for a while, so states far from the reset are compared too
    n_term, _ = _compare("Hopper-v5", 1500, n=3, scale=0.1)
    assert n_term > 0


def test_gymnasium_keyword_arguments_are_honoured():
    kwargs = dict(ctrl_cost_weight=0.5, healthy_reward=2.0, terminate_when_unhealthy=False)
    n_term, _ = _compare("Hopper-v5", 300, scale=1.0, **kwargs)
    assert n_term == 0  # terminate_when_unhealthy=False reached the fast step
    _compare("Walker2d-v5", 200, exclude_current_positions_from_observation=False)
    _compare("HalfCheetah-v5", 200, forward_reward_weight=2.0)
    _compare("Ant-v5", 200, include_cfrc_ext_in_observation=False, main_body="torso", contact_cost_weight=1e-3)


def test_ant_terminates_identically_when_it_leaves_its_height_range():
    # a narrow healthy range makes Ant's termination (z outside [lo, hi], inclusive) happen often
    n_term, _ = _compare("Ant-v5", 300, scale=1.0, healthy_z_range=(0.45, 0.75))
    assert n_term > 0


def test_make_vec_env_picks_the_fast_step_only_where_it_applies():
    fast = make_vec_env("Hopper-v5", 2)
    assert isinstance(fast, fm.MujocoVectorEnv)
    sync = make_vec_env("Hopper-v5", 2, "gymnasium-sync")
    assert isinstance(sync, gym.vector.SyncVectorEnv)
    other = make_vec_env("Pendulum-v1", 2)
    assert isinstance(other, gym.vector.SyncVectorEnv)
    for e in (fast, sync, other):
        e.close()


def test_a_mismatch_falls_back_to_gymnasium_with_a_warning(monkeypatch):
    task = fm.TASKS["Hopper-v5"]

    def off_by_a_bit(u, qpos, qvel, xv, a):
        obs, reward, term = task.outputs(u, qpos, qvel, xv, a)
        return obs, reward + 1e-12, term

    monkeypatch.setitem(fm.TASKS, "Hopper-v5", fm.Task(task.env_class, off_by_a_bit))
    with pytest.warns(UserWarning, match="does not match Gymnasium's .*reward at step 0"):
        envs = make_vec_env("Hopper-v5", 2)
    assert isinstance(envs, gym.vector.SyncVectorEnv)
    envs.close()


def test_wrong_action_shape_is_named():
    envs = fm.MujocoVectorEnv("Hopper-v5", 2)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions of shape \(2, 2\); expected \(2, 3\)"):
        envs.step(np.zeros((2, 2)))
    envs.close()


def test_env_state_capture_restores_the_same_future():
    envs = fm.MujocoVectorEnv("Hopper-v5", 2)
    envs.reset(seed=3)
    a = np.full((2, 3), 0.2, np.float32)
    for _ in range(30):
        envs.step(a)
    states = get_env_states(envs)
    assert states is not None
    first = [envs.step(a)[0] for _ in range(40)]
    set_env_states(envs, states)
    again = [envs.step(a)[0] for _ in range(40)]
    assert all(np.array_equal(x, y) for x, y in zip(first, again, strict=True))
    envs.close()


@pytest.mark.parametrize("env_id", ["Ant-v5", "Humanoid-v5", "Hopper-v5", "HalfCheetah-v5"])
def test_a_twin_given_the_state_mid_episode_steps_like_the_original(env_id):
    # another env object (another process, a resumed run) receives the state after 30 steps: every
    # output of the next 30 steps equals the original's. Ant reads its torso's xpos and Humanoid its
    # mass centre (xipos) before each step; with only mj_forward on the restored qpos the first reward
    # after the copy differed (the kinematics after mj_step are those before its integration)
    a, b = _sync(env_id, 2), _sync(env_id, 2)
    a.reset(seed=[1, 2])
    b.reset(seed=[5, 6])
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-0.4, 0.4, a.action_space.shape).astype(np.float32) for _ in range(60)]
    for t in range(30):
        a.step(actions[t])
    set_env_states(b, get_env_states(a))
    for t in range(30, 60):
        for x, y in zip(a.step(actions[t])[:4], b.step(actions[t])[:4], strict=True):
            assert np.array_equal(x, y), (env_id, t)
    a.close()
    b.close()


def test_training_is_bit_identical_with_either_step():
    def run(backend, processes=1):
        cfg = TrainConfig(
            env="Hopper-v5",
            total_steps=2 * 2 * 64,
            num_envs=2,
            env_backend=backend,
            env_processes=processes,
            ppo=PPOConfig(num_steps=64, num_minibatches=4, num_epochs=2),
            progress=False,
            tensorboard=False,
        )
        rows = []
        result = train(cfg, callback=lambda it, row: rows.append(row))
        params.append(jax.tree.leaves(result.learner))
        return rows

    params = []
    fast, sync, split = run("gymnasium"), run("gymnasium-sync"), run("gymnasium", 2)
    assert len(fast) == 2
    for other in params[1:]:  # the same parameter bytes with either step and with 1 or 2 env processes
        for x, y in zip(params[0], other, strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    for a, b in [*zip(fast, sync, strict=True), *zip(fast, split, strict=True)]:
        for k in a:
            if k not in ("charts/sps", "charts/time"):
                assert a[k] == b[k] or (np.isnan(a[k]) and np.isnan(b[k])), k
