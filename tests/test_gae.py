"""GAE (proxrl.onpolicy.gae) against hand computations, and the truncation bootstrap of make_update.

Conventions (onpolicy.py): arrays are time-major (T, N); ``dones[t] = 1`` when the episode ended
at step t, so s_{t+1} belongs to the next episode; a *truncated* step is a done step whose reward
already carries the bootstrap gamma * V(final_obs).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from proxrl.config import PolicyConfig, PPOConfig, TrainConfig
from proxrl.learner import build_learner
from proxrl.onpolicy import Rollout, gae, make_update


def reference_gae(rewards, values, dones, last_value, gamma, lam):
    """A_t = sum_{l >= 0} (gamma lam)^l delta_{t+l}, the sum stopping after the step that ends the episode.

    delta_t = r_t + gamma V(s_{t+1}) (1 - done_t) - V(s_t), with V(s_T) = last_value.
    Written as the explicit double sum (not the backward recursion gae uses), per env column.
    """
    rewards, values, dones = (np.asarray(a, np.float64) for a in (rewards, values, dones))
    last_value = np.asarray(last_value, np.float64)
    T, N = rewards.shape
    adv = np.zeros((T, N))
    for n in range(N):
        deltas = []
        for t in range(T):
            nxt = last_value[n] if t == T - 1 else values[t + 1, n]
            deltas.append(rewards[t, n] + gamma * nxt * (1.0 - dones[t, n]) - values[t, n])
        for t in range(T):
            total, weight = 0.0, 1.0
            for u in range(t, T):
                total += weight * deltas[u]
                if dones[u, n]:
                    break
                weight *= gamma * lam
            adv[t, n] = total
    return adv, adv + values


def discounted_returns(rewards, dones, last_value, gamma):
    """G_t = r_t + gamma G_{t+1} (1 - done_t), G_T = last_value: the lambda = 1 target."""
    rewards, dones = np.asarray(rewards, np.float64), np.asarray(dones, np.float64)
    T, N = rewards.shape
    out = np.zeros((T, N))
    for n in range(N):
        g = float(last_value[n])
        for t in reversed(range(T)):
            g = rewards[t, n] + gamma * g * (1.0 - dones[t, n])
            out[t, n] = g
    return out


def _gae(rewards, values, dones, last_value, gamma, lam):
    adv, ret = gae(
        jnp.asarray(rewards, jnp.float32),
        jnp.asarray(values, jnp.float32),
        jnp.asarray(dones, jnp.float32),
        jnp.asarray(last_value, jnp.float32),
        gamma,
        lam,
    )
    return np.asarray(adv), np.asarray(ret)


def _random_rollout(seed, T=12, N=3):
    rng = np.random.default_rng(seed)
    rewards = rng.normal(size=(T, N))
    values = rng.normal(size=(T, N))
    dones = np.zeros((T, N))
    dones[3, 0] = dones[9, 0] = 1.0  # env 0: two episode ends
    dones[T - 1, 1] = 1.0  # env 1: ends on the last step (last_value must be ignored)
    dones[0, 2] = 1.0  # env 2: ends on the first step
    last_value = rng.normal(size=(N,))
    return rewards, values, dones, last_value


def test_tiny_case_with_literal_numbers():
    # T=3, N=1, gamma=0.5, lam=0.5, the episode terminates at t=1:
    #   r = [1, 2, 3], V = [0.5, 1, 2], done = [0, 1, 0], V(s_3) = 4
    #   delta_0 = 1 + 0.5 * 1 - 0.5 = 1.0
    #   delta_1 = 2 + 0 (terminal) - 1 = 1.0
    #   delta_2 = 3 + 0.5 * 4 - 2 = 3.0
    #   A_2 = 3.0;  A_1 = delta_1 (the episode ends) = 1.0;  A_0 = 1.0 + 0.25 * 1.0 = 1.25
    #   returns = A + V = [1.75, 2.0, 5.0]
    adv, ret = _gae([[1.0], [2.0], [3.0]], [[0.5], [1.0], [2.0]], [[0.0], [1.0], [0.0]], [4.0], 0.5, 0.5)
    np.testing.assert_allclose(adv[:, 0], [1.25, 1.0, 3.0], rtol=1e-6)
    np.testing.assert_allclose(ret[:, 0], [1.75, 2.0, 5.0], rtol=1e-6)


def test_termination_and_truncation_in_the_same_rollout():
    # gamma = 0.9, lam = 0.8 (gamma lam = 0.72), one env, T = 5:
    #   t=1 terminates (reward 1, no bootstrap); t=3 is truncated by the time limit with raw reward 1
    #   and V(final_obs) = 10, so the caller passes r_3 = 1 + 0.9 * 10 = 10.
    #   r = [1, 1, 1, 10, 1], V = [2, 3, 4, 5, 6], done = [0, 1, 0, 1, 0], V(s_5) = 7
    #   delta = [1 + 0.9*3 - 2, 1 - 3, 1 + 0.9*5 - 4, 10 - 5, 1 + 0.9*7 - 6] = [1.7, -2, 1.5, 5, 1.3]
    #   A_4 = 1.3;  A_3 = 5 (the step ends the episode);  A_2 = 1.5 + 0.72 * 5 = 5.1
    #   A_1 = -2;  A_0 = 1.7 + 0.72 * -2 = 0.26
    final_value, gamma = 10.0, 0.9
    rewards = np.array([1.0, 1.0, 1.0, 1.0 + gamma * final_value, 1.0])[:, None]
    values = np.array([2.0, 3.0, 4.0, 5.0, 6.0])[:, None]
    dones = np.array([0.0, 1.0, 0.0, 1.0, 0.0])[:, None]
    adv, ret = _gae(rewards, values, dones, [7.0], gamma, 0.8)
    np.testing.assert_allclose(adv[:, 0], [0.26, -2.0, 5.1, 5.0, 1.3], rtol=1e-5)
    np.testing.assert_allclose(ret[:, 0], [2.26, 1.0, 9.1, 10.0, 7.3], rtol=1e-5)
    # the truncated step's return is r + gamma V(final_obs), not r + gamma V(next episode's s_0) = 1 + 0.9 * 6
    assert ret[3, 0] == pytest.approx(1.0 + gamma * final_value)


@pytest.mark.parametrize("gamma, lam", [(0.99, 0.95), (0.9, 0.5), (1.0, 1.0), (0.0, 0.95), (0.99, 0.0)])
def test_matches_reference_on_a_multi_env_rollout(gamma, lam):
    rewards, values, dones, last_value = _random_rollout(0)
    adv, ret = _gae(rewards, values, dones, last_value, gamma, lam)
    ref_adv, ref_ret = reference_gae(rewards, values, dones, last_value, gamma, lam)
    assert adv.shape == ret.shape == rewards.shape
    np.testing.assert_allclose(adv, ref_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, ref_ret, rtol=1e-5, atol=1e-5)


def test_envs_are_independent_columns():
    rewards, values, dones, last_value = _random_rollout(1)
    adv, _ = _gae(rewards, values, dones, last_value, 0.99, 0.95)
    for n in range(rewards.shape[1]):
        col, _ = _gae(
            rewards[:, n : n + 1], values[:, n : n + 1], dones[:, n : n + 1], last_value[n : n + 1], 0.99, 0.95
        )
        np.testing.assert_allclose(adv[:, n], col[:, 0], rtol=1e-6, atol=1e-6)
    # and changing one env's data leaves the others untouched
    rewards2 = rewards.copy()
    rewards2[:, 1] += 5.0
    adv2, _ = _gae(rewards2, values, dones, last_value, 0.99, 0.95)
    np.testing.assert_array_equal(adv2[:, [0, 2]], adv[:, [0, 2]])
    assert not np.allclose(adv2[:, 1], adv[:, 1])


def test_lambda_one_gives_discounted_returns_minus_values():
    gamma = 0.97
    rewards, values, dones, last_value = _random_rollout(2)
    adv, ret = _gae(rewards, values, dones, last_value, gamma, 1.0)
    G = discounted_returns(rewards, dones, last_value, gamma)
    np.testing.assert_allclose(adv, G - values, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, G, rtol=1e-5, atol=1e-5)


def test_lambda_zero_gives_one_step_td_errors():
    gamma = 0.97
    rewards, values, dones, last_value = _random_rollout(3)
    adv, ret = _gae(rewards, values, dones, last_value, gamma, 0.0)
    next_values = np.concatenate([values[1:], last_value[None]], axis=0)
    td = rewards + gamma * next_values * (1.0 - dones) - values
    np.testing.assert_allclose(adv, td, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, rewards + gamma * next_values * (1.0 - dones), rtol=1e-5, atol=1e-5)


def test_gamma_zero_gives_reward_minus_value():
    rewards, values, dones, last_value = _random_rollout(4)
    adv, ret = _gae(rewards, values, dones, last_value, 0.0, 0.95)
    np.testing.assert_allclose(adv, rewards - values, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ret, rewards, rtol=1e-6, atol=1e-6)


def test_make_update_bootstraps_truncated_steps_from_the_final_observation():
    """With learning rate 0 the parameters never move, so the logged value loss (no value clipping) is
    0.5 * mean over the whole batch of (V(s) - R)^2 = 0.5 * mean(A^2): it pins the advantages that
    ``prepare`` computed, which must include r + gamma V(final_obs) on truncated steps only."""
    T, N, obs_dim, act_dim, gamma, lam = 8, 2, 3, 2, 0.9, 0.8
    ppo = PPOConfig(num_steps=T, num_minibatches=2, num_epochs=2, learning_rate=0.0, anneal_lr=False, clip_vloss=False)
    cfg = TrainConfig(algo="ppo", num_envs=N, total_steps=T * N, ppo=ppo, policy=PolicyConfig(hidden_sizes=(16,)))
    model, ctx, learner = build_learner(cfg, obs_dim, act_dim)
    rng = np.random.default_rng(5)
    obs = rng.normal(size=(T, N, obs_dim)).astype(np.float32)
    final_obs = np.zeros((T, N, obs_dim), np.float32)
    rewards = rng.normal(size=(T, N)).astype(np.float32)
    dones = np.zeros((T, N), np.float32)
    truncated = np.zeros((T, N), np.float32)
    dones[2, 0] = 1.0  # env 0: termination at t=2
    dones[5, 0] = truncated[5, 0] = 1.0  # env 0: truncation at t=5
    dones[3, 1] = truncated[3, 1] = 1.0  # env 1: truncation at t=3
    final_obs[5, 0] = rng.normal(size=obs_dim) * 3.0
    final_obs[3, 1] = rng.normal(size=obs_dim) * 3.0
    last_obs = rng.normal(size=(N, obs_dim)).astype(np.float32)
    actions = rng.normal(size=(T, N, act_dim)).astype(np.float32)
    rollout = Rollout(*map(jnp.asarray, (obs, actions, rewards, dones, truncated, final_obs, last_obs)))

    params = learner.params
    values = np.asarray(model.value(params, jnp.asarray(obs)), np.float64)
    v_final = np.asarray(model.value(params, jnp.asarray(final_obs)), np.float64)
    v_last = np.asarray(model.value(params, jnp.asarray(last_obs)), np.float64)
    assert np.abs(v_final[truncated == 1]).min() > 1e-3  # the bootstrap is visible
    boot_rewards = rewards + gamma * v_final * truncated
    adv, _ = reference_gae(boot_rewards, values, dones, v_last, gamma, lam)
    adv_no_boot, _ = reference_gae(rewards, values, dones, v_last, gamma, lam)
    expected, wrong = 0.5 * np.mean(adv**2), 0.5 * np.mean(adv_no_boot**2)
    assert abs(expected - wrong) > 1e-3 * expected

    update = make_update(ctx, gamma, lam)
    before = jax.tree.map(np.array, params)
    new, metrics = update(learner, rollout)
    jax.tree.map(np.testing.assert_array_equal, before, jax.tree.map(np.asarray, new.params))
    np.testing.assert_allclose(float(metrics["losses/value_loss"]), expected, rtol=1e-4)
