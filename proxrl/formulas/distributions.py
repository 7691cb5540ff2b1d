"""Diagonal Gaussian and Categorical: log-density, entropy and KL, written once for JAX and PyTorch.

Gaussian functions take the mean ``mu`` and log standard deviation ``log_std`` with the action
dimension last and sum over it; categorical ones take unnormalised ``logits``. Each takes the array
namespace of its arguments (:func:`proxrl.formulas.xp.namespace`).
"""

from __future__ import annotations

import math
from typing import Any

from proxrl.formulas.xp import namespace

__all__ = [
    "gaussian_log_prob",
    "gaussian_entropy",
    "gaussian_kl",
    "categorical_log_prob",
    "categorical_entropy",
    "categorical_kl",
]

_LOG_2PI = math.log(2.0 * math.pi)


def gaussian_log_prob(mu: Any, log_std: Any, x: Any) -> Any:
    """log N(x; mu, sigma^2) = -sum_i [ (x_i - mu_i)^2 / (2 sigma_i^2) + log sigma_i + log(2 pi)/2 ]."""
    xp = namespace(mu, log_std, x)
    z = (x - mu) * xp.exp(-log_std)
    return -xp.sum(0.5 * z**2 + log_std + 0.5 * _LOG_2PI, axis=-1)


def gaussian_entropy(log_std: Any) -> Any:
    """H(N(mu, sigma^2)) = sum_i [ log sigma_i + log(2 pi e)/2 ]."""
    xp = namespace(log_std)
    return xp.sum(log_std + 0.5 * (_LOG_2PI + 1.0), axis=-1)


def gaussian_kl(mu_p: Any, log_std_p: Any, mu_q: Any, log_std_q: Any) -> Any:
    """KL(p || q) = sum_i [ log(sigma_q/sigma_p) + (sigma_p^2 + (mu_p - mu_q)^2) / (2 sigma_q^2) - 1/2 ]."""
    xp = namespace(mu_p, log_std_p, mu_q, log_std_q)
    var_ratio = xp.exp(2.0 * (log_std_p - log_std_q))
    mean_term = ((mu_p - mu_q) * xp.exp(-log_std_q)) ** 2
    return xp.sum(log_std_q - log_std_p + 0.5 * (var_ratio + mean_term) - 0.5, axis=-1)


def categorical_log_prob(logits: Any, a: Any) -> Any:
    """log pi(a) = log_softmax(logits)[a]."""
    xp = namespace(logits, a)
    logp = xp.log_softmax(logits, axis=-1)
    return xp.take_along_axis(logp, a[..., None], axis=-1)[..., 0]


def categorical_entropy(logits: Any) -> Any:
    """H(pi) = -sum_a pi(a) log pi(a)."""
    xp = namespace(logits)
    logp = xp.log_softmax(logits, axis=-1)
    return -xp.sum(xp.exp(logp) * logp, axis=-1)


def categorical_kl(logits_p: Any, logits_q: Any) -> Any:
    """KL(p || q) = sum_a p(a) (log p(a) - log q(a))."""
    xp = namespace(logits_p, logits_q)
    lp = xp.log_softmax(logits_p, axis=-1)
    lq = xp.log_softmax(logits_q, axis=-1)
    return xp.sum(xp.exp(lp) * (lp - lq), axis=-1)
