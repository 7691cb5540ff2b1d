"""The statistics beyond the paper (its future work): value variance and the action-marginal entropy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from proxrl import ConstraintConfig, train
from proxrl.nets import ActorCritic
from proxrl.proximity import statistics
from tests.conftest import small_config


@pytest.fixture
def model_params():
    model = ActorCritic(5, 2)
    params = model.init(jax.random.PRNGKey(3))
    # scale the actor's output layer (64 x 2) so that the mean action depends on the state measurably
    params = jax.tree.map(lambda p: p * 200.0 if p.shape == (64, 2) else p, params)
    obs = jax.random.normal(jax.random.PRNGKey(4), (256, 5))
    return model, params, obs


def test_value_variance_is_the_batch_variance_of_v(model_params):
    model, params, obs = model_params
    v = np.asarray(model.value(params, obs), np.float64)
    got = float(statistics.REGISTRY["value_variance"](model.outputs(params, obs)))
    assert got == pytest.approx(np.mean((v - v.mean()) ** 2), rel=1e-4)
    assert got > 0


def test_marginal_action_entropy_matches_a_numpy_computation_and_a_sample_estimate(model_params):
    model, params, obs = model_params
    mu, ls = (np.asarray(x, np.float64) for x in model.dist(params, obs))
    cov = np.cov(mu.T, bias=True) + np.diag(np.mean(np.exp(2 * ls), axis=0))
    hand = 0.5 * np.log(np.linalg.det(2 * np.pi * np.e * cov))
    got = float(statistics.REGISTRY["marginal_action_entropy"](model.outputs(params, obs)))
    assert got == pytest.approx(hand, rel=1e-4)
    # the Gaussian with the marginal's covariance upper-bounds the marginal's entropy: check against a
    # Monte-Carlo estimate of H[p(a)], p(a) = mean_s N(a; mu(s), sigma(s)^2)
    rng = np.random.default_rng(0)
    idx = rng.integers(0, len(mu), 4000)
    a = mu[idx] + np.exp(ls[idx]) * rng.normal(size=(4000, 2))
    z = (a[:, None, :] - mu[None]) / np.exp(ls[None])
    logp = np.log(np.mean(np.exp(-0.5 * (z**2).sum(-1) - ls.sum(-1)[None] - np.log(2 * np.pi)), axis=1))
    mc = -logp.mean()
    assert mc <= got + 0.05 and got - mc < 1.5


def test_marginal_action_entropy_grows_with_state_dependence(model_params):
    model, params, obs = model_params
    stat = statistics.REGISTRY["marginal_action_entropy"]
    f = lambda model, p, obs: stat(model.outputs(p, obs))
    flat = jax.tree.map(lambda p: p * 0.0 if p.shape == (64, 2) else p, params)
    # a state-independent N(0, I) policy: the marginal is N(0, I), entropy log(2 pi e) for 2 dims
    assert float(f(model, flat, obs)) == pytest.approx(np.log(2 * np.pi * np.e), rel=1e-5)
    assert float(f(model, params, obs)) > float(f(model, flat, obs)) + 0.2
    g = jax.grad(lambda p: f(model, p, obs))(params)
    assert np.isfinite(np.asarray(jax.flatten_util.ravel_pytree(g)[0])).all()


@pytest.mark.parametrize("statistic", ["value_variance", "marginal_action_entropy"])
def test_new_statistics_train_as_proximity_constraints(statistic):
    cfg = small_config(algo="pc-ppo", proximity=ConstraintConfig(statistic=statistic, anchor="ema", k=0.1))
    m = train(cfg).metrics[-1]
    assert np.isfinite(m[f"proximity/{statistic}/distance"]) and m[f"proximity/{statistic}/distance"] >= 0
    assert jnp.isfinite(m["losses/total"])
