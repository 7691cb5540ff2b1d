"""Diagonal Gaussian and Categorical log-density, entropy and KL for tensors: :mod:`proxrl.formulas.distributions`
(written once for JAX and PyTorch)."""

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
    "categorical_log_prob",
    "categorical_entropy",
    "categorical_kl",
]
