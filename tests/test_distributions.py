"""proxrl.distributions (diagonal Gaussian, Categorical) against scipy, closed forms and sampling estimates.

Monte-Carlo checks use a fixed key (deterministic) and a tolerance of 5 standard errors of the
estimate, the standard error being measured from the same samples: a correct formula fails with
probability ~6e-7, while the errors such a check is meant to catch (a missing 1/2, log sigma
instead of log sigma^2, the KL's arguments swapped) are tens to hundreds of standard errors off.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from proxrl.distributions import (
    categorical_entropy,
    categorical_kl,
    categorical_log_prob,
    gaussian_entropy,
    gaussian_kl,
    gaussian_log_prob,
    gaussian_sample,
)

N_SAMPLES = 200_000
N_SE = 5.0

MU = np.array([0.3, -1.2, 2.0], np.float32)
LOG_STD = np.array([-0.5, 0.0, 0.7], np.float32)


def _mc_check(samples: np.ndarray, expected: float) -> None:
    """|mean(samples) - expected| < N_SE standard errors of the mean, with a non-degenerate SE."""
    samples = np.asarray(samples, np.float64)
    se = samples.std(ddof=1) / np.sqrt(samples.size)
    assert 0 < se < 0.05, se
    assert abs(samples.mean() - expected) < N_SE * se, (samples.mean(), expected, se)


def test_log_prob_matches_scipy_norm():
    rng = np.random.default_rng(0)
    mu = rng.normal(size=(5, 3)).astype(np.float32)
    log_std = rng.uniform(-2.0, 1.0, size=(5, 3)).astype(np.float32)
    x = rng.normal(size=(5, 3)).astype(np.float32) * 2.0
    expected = stats.norm.logpdf(x, loc=mu, scale=np.exp(log_std)).sum(axis=-1)
    got = gaussian_log_prob(jnp.asarray(mu), jnp.asarray(log_std), jnp.asarray(x))
    assert got.shape == (5,)
    np.testing.assert_allclose(np.asarray(got), expected, rtol=1e-5, atol=1e-5)


def test_log_prob_literal_value():
    # N(x=1; mu=0, sigma=e): -(1/e^2)/2 - 1 - log(2 pi)/2 = -2.986582...
    expected = -0.5 * np.exp(-2.0) - 1.0 - 0.5 * np.log(2 * np.pi)
    got = gaussian_log_prob(jnp.array([0.0]), jnp.array([1.0]), jnp.array([1.0]))
    np.testing.assert_allclose(float(got), expected, rtol=1e-6)


def test_log_prob_broadcasts_a_state_independent_log_std():
    rng = np.random.default_rng(1)
    mu = rng.normal(size=(4, 3)).astype(np.float32)
    x = rng.normal(size=(4, 3)).astype(np.float32)
    got = gaussian_log_prob(jnp.asarray(mu), jnp.asarray(LOG_STD), jnp.asarray(x))
    expected = stats.norm.logpdf(x, loc=mu, scale=np.exp(LOG_STD)).sum(axis=-1)
    np.testing.assert_allclose(np.asarray(got), expected, rtol=1e-5, atol=1e-5)


def test_entropy_matches_scipy_closed_form():
    expected = stats.norm(scale=np.exp(LOG_STD)).entropy().sum()
    np.testing.assert_allclose(float(gaussian_entropy(jnp.asarray(LOG_STD))), expected, rtol=1e-6)
    # batched: one entropy per row
    batch = np.stack([LOG_STD, LOG_STD - 1.0])
    got = np.asarray(gaussian_entropy(jnp.asarray(batch)))
    np.testing.assert_allclose(got, [expected, expected - 3.0], rtol=1e-5)


def test_entropy_equals_sampled_negative_mean_log_prob():
    # -log p(x) for x ~ p has variance D/2 (half a chi^2_D): SE = sqrt(1.5 / 2e5) ~ 0.0027 here.
    x = gaussian_sample(jax.random.PRNGKey(0), jnp.broadcast_to(MU, (N_SAMPLES, 3)), jnp.asarray(LOG_STD))
    neg_logp = -np.asarray(gaussian_log_prob(jnp.asarray(MU), jnp.asarray(LOG_STD), x))
    _mc_check(neg_logp, float(gaussian_entropy(jnp.asarray(LOG_STD))))


def test_sample_has_the_right_mean_and_std():
    x = np.asarray(
        gaussian_sample(jax.random.PRNGKey(1), jnp.broadcast_to(MU, (N_SAMPLES, 3)), jnp.asarray(LOG_STD)),
        np.float64,
    )
    sigma = np.exp(LOG_STD.astype(np.float64))
    # mean: SE sigma / sqrt(n); std: SE ~ sigma / sqrt(2 n)
    assert np.all(np.abs(x.mean(0) - MU) < N_SE * sigma / np.sqrt(N_SAMPLES))
    assert np.all(np.abs(x.std(0) - sigma) < N_SE * sigma / np.sqrt(2 * N_SAMPLES))


def test_sample_is_reproducible_for_a_key():
    a = gaussian_sample(jax.random.PRNGKey(3), jnp.asarray(MU), jnp.asarray(LOG_STD))
    b = gaussian_sample(jax.random.PRNGKey(3), jnp.asarray(MU), jnp.asarray(LOG_STD))
    c = gaussian_sample(jax.random.PRNGKey(4), jnp.asarray(MU), jnp.asarray(LOG_STD))
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not np.array_equal(np.asarray(a), np.asarray(c))


def test_kl_of_a_distribution_with_itself_is_zero_with_zero_gradient():
    mu, ls = jnp.asarray(MU), jnp.asarray(LOG_STD)
    assert float(gaussian_kl(mu, ls, mu, ls)) == 0.0
    g_mu, g_ls = jax.grad(lambda m, s: gaussian_kl(mu, ls, m, s), argnums=(0, 1))(mu, ls)
    np.testing.assert_array_equal(np.asarray(g_mu), 0.0)
    np.testing.assert_array_equal(np.asarray(g_ls), 0.0)


def test_kl_literal_value():
    # KL(N(0,1) || N(1, e^2)) = log e + (1 + 1) / (2 e^2) - 1/2 = 1/2 + e^-2 = 0.635335...
    got = gaussian_kl(jnp.array([0.0]), jnp.array([0.0]), jnp.array([1.0]), jnp.array([1.0]))
    np.testing.assert_allclose(float(got), 0.5 + np.exp(-2.0), rtol=1e-6)


def _kl_numpy(mu_p, ls_p, mu_q, ls_q):
    """Per-dimension closed form, written independently: log(s_q/s_p) + (s_p^2 + dmu^2)/(2 s_q^2) - 1/2."""
    sp, sq = np.exp(ls_p), np.exp(ls_q)
    return np.sum(np.log(sq / sp) + (sp**2 + (mu_p - mu_q) ** 2) / (2 * sq**2) - 0.5, axis=-1)


def test_kl_matches_closed_form_and_is_nonnegative():
    rng = np.random.default_rng(2)
    args = [rng.normal(size=(6, 3)).astype(np.float32) * s for s in (1.0, 0.5, 1.0, 0.5)]
    got = np.asarray(gaussian_kl(*map(jnp.asarray, args)))
    assert got.shape == (6,)
    np.testing.assert_allclose(got, _kl_numpy(*[a.astype(np.float64) for a in args]), rtol=1e-5, atol=1e-6)
    assert np.all(got > 0)


@pytest.mark.parametrize("swap", [False, True], ids=["p||q", "q||p"])
def test_kl_matches_monte_carlo_estimate(swap):
    p = (MU, LOG_STD)
    q = (MU + np.array([0.5, -0.3, 0.2], np.float32), LOG_STD + np.array([0.3, -0.2, 0.1], np.float32))
    if swap:
        p, q = q, p
    mu_p, ls_p = map(jnp.asarray, p)
    mu_q, ls_q = map(jnp.asarray, q)
    x = gaussian_sample(jax.random.PRNGKey(2), jnp.broadcast_to(mu_p, (N_SAMPLES, 3)), ls_p)
    log_ratio = np.asarray(gaussian_log_prob(mu_p, ls_p, x), np.float64) - np.asarray(
        gaussian_log_prob(mu_q, ls_q, x), np.float64
    )
    kl = float(gaussian_kl(mu_p, ls_p, mu_q, ls_q))
    _mc_check(log_ratio, kl)
    # the check can tell the two directions apart (so a swapped KL would fail it)
    kl_reverse = float(gaussian_kl(mu_q, ls_q, mu_p, ls_p))
    se = log_ratio.std(ddof=1) / np.sqrt(N_SAMPLES)
    assert abs(kl - kl_reverse) > 20 * se


# ---------------------------------------------------------------------------------------------
# Categorical (logits)

LOGITS = np.array([[0.5, -1.0, 2.0, 0.0], [3.0, 3.0, -2.0, 1.0]], np.float32)


def _softmax(z):
    e = np.exp(z - z.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def test_categorical_log_prob_is_log_softmax_at_the_action():
    p = _softmax(LOGITS.astype(np.float64))
    a = np.array([2, 3])
    got = np.asarray(categorical_log_prob(jnp.asarray(LOGITS), jnp.asarray(a)))
    np.testing.assert_allclose(got, np.log(p[[0, 1], a]), rtol=1e-6)
    # invariant to a constant shift of the logits
    shifted = categorical_log_prob(jnp.asarray(LOGITS + 7.0), jnp.asarray(a))
    np.testing.assert_allclose(np.asarray(shifted), got, rtol=1e-6)


def test_categorical_entropy_and_kl_match_scipy():
    p = _softmax(LOGITS.astype(np.float64))
    q_logits = LOGITS[::-1].copy()
    q = _softmax(q_logits.astype(np.float64))
    np.testing.assert_allclose(
        np.asarray(categorical_entropy(jnp.asarray(LOGITS))), stats.entropy(p, axis=-1), rtol=1e-6
    )
    kl = np.asarray(categorical_kl(jnp.asarray(LOGITS), jnp.asarray(q_logits)))
    np.testing.assert_allclose(kl, stats.entropy(p, q, axis=-1), rtol=1e-5)
    assert np.all(kl > 0.1)
    np.testing.assert_allclose(np.asarray(categorical_kl(jnp.asarray(LOGITS), jnp.asarray(LOGITS))), 0.0, atol=1e-7)
    # uniform logits: the maximum entropy log(4)
    assert float(categorical_entropy(jnp.zeros(4))) == pytest.approx(np.log(4.0), rel=1e-6)
