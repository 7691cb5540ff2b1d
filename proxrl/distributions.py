"""Diagonal Gaussian and Categorical: log-density, entropy and KL (:mod:`proxrl.formulas.distributions`,
written once for JAX and PyTorch), and sampling, which is JAX's own (its random keys).

Gaussian functions take the mean ``mu`` and log standard deviation ``log_std`` with the action
dimension last and sum over it; categorical ones take unnormalised ``logits``.
"""

from __future__ import annotations

import jax

from proxrl.formulas.distributions import (
    categorical_entropy,
    categorical_kl,
    categorical_log_prob,
    gaussian_entropy,
    gaussian_kl,
    gaussian_log_prob,
)

__all__ = [
    "gaussian_log_prob",
    "gaussian_entropy",
    "gaussian_kl",
    "gaussian_sample",
    "categorical_log_prob",
    "categorical_entropy",
    "categorical_kl",
]


def gaussian_sample(key: jax.Array, mu: jax.Array, log_std: jax.Array) -> jax.Array:
    """x = mu + sigma * eps, eps ~ N(0, I)."""
    return mu + jax.numpy.exp(log_std) * jax.random.normal(key, mu.shape, mu.dtype)
