"""Diagonal Gaussian and Categorical: log-density, entropy and KL, as small pure functions.

Gaussian functions take the mean ``mu`` and log standard deviation ``log_std`` with the action
dimension last and sum over it; categorical ones take unnormalised ``logits``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

__all__ = [
    "gaussian_log_prob",
    "gaussian_entropy",
    "gaussian_kl",
    "gaussian_sample",
    "categorical_log_prob",
    "categorical_entropy",
    "categorical_kl",
]

_LOG_2PI = math.log(2.0 * math.pi)


def gaussian_log_prob(mu: jax.Array, log_std: jax.Array, x: jax.Array) -> jax.Array:
    """log N(x; mu, sigma^2) = -sum_i [ (x_i - mu_i)^2 / (2 sigma_i^2) + log sigma_i + log(2 pi)/2 ]."""
    z = (x - mu) * jnp.exp(-log_std)
    return -jnp.sum(0.5 * z**2 + log_std + 0.5 * _LOG_2PI, axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """H(N(mu, sigma^2)) = sum_i [ log sigma_i + log(2 pi e)/2 ]."""
    return jnp.sum(log_std + 0.5 * (_LOG_2PI + 1.0), axis=-1)


def gaussian_kl(mu_p: jax.Array, log_std_p: jax.Array, mu_q: jax.Array, log_std_q: jax.Array) -> jax.Array:
    """KL(p || q) = sum_i [ log(sigma_q/sigma_p) + (sigma_p^2 + (mu_p - mu_q)^2) / (2 sigma_q^2) - 1/2 ]."""
    var_ratio = jnp.exp(2.0 * (log_std_p - log_std_q))
    mean_term = ((mu_p - mu_q) * jnp.exp(-log_std_q)) ** 2
    return jnp.sum(log_std_q - log_std_p + 0.5 * (var_ratio + mean_term) - 0.5, axis=-1)


def gaussian_sample(key: jax.Array, mu: jax.Array, log_std: jax.Array) -> jax.Array:
    """x = mu + sigma * eps, eps ~ N(0, I)."""
    return mu + jnp.exp(log_std) * jax.random.normal(key, mu.shape, mu.dtype)


def categorical_log_prob(logits: jax.Array, a: jax.Array) -> jax.Array:
    """log pi(a) = log_softmax(logits)[a]."""
    logp = jax.nn.log_softmax(logits, axis=-1)
    return jnp.take_along_axis(logp, a[..., None].astype(jnp.int32), axis=-1)[..., 0]


def categorical_entropy(logits: jax.Array) -> jax.Array:
    """H(pi) = -sum_a pi(a) log pi(a)."""
    logp = jax.nn.log_softmax(logits, axis=-1)
    return -jnp.sum(jnp.exp(logp) * logp, axis=-1)


def categorical_kl(logits_p: jax.Array, logits_q: jax.Array) -> jax.Array:
    """KL(p || q) = sum_a p(a) (log p(a) - log q(a))."""
    lp = jax.nn.log_softmax(logits_p, axis=-1)
    lq = jax.nn.log_softmax(logits_q, axis=-1)
    return jnp.sum(jnp.exp(lp) * (lp - lq), axis=-1)
