"""Diagonal Gaussian and Categorical entropy and KL in PyTorch (the formulas of :mod:`proxrl.distributions`).

Gaussian functions take ``mu`` and ``log_std`` with the action dimension last and sum over it;
categorical ones take unnormalised ``logits``.
"""

from __future__ import annotations

import math

import torch

__all__ = ["gaussian_entropy", "gaussian_kl", "categorical_entropy", "categorical_kl"]

_LOG_2PI = math.log(2.0 * math.pi)


def gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
    """H(N(mu, sigma^2)) = sum_i [ log sigma_i + log(2 pi e)/2 ]."""
    return torch.sum(log_std + 0.5 * (_LOG_2PI + 1.0), dim=-1)


def gaussian_kl(
    mu_p: torch.Tensor, log_std_p: torch.Tensor, mu_q: torch.Tensor, log_std_q: torch.Tensor
) -> torch.Tensor:
    """KL(p || q) = sum_i [ log(sigma_q/sigma_p) + (sigma_p^2 + (mu_p - mu_q)^2) / (2 sigma_q^2) - 1/2 ]."""
    var_ratio = torch.exp(2.0 * (log_std_p - log_std_q))
    mean_term = ((mu_p - mu_q) * torch.exp(-log_std_q)) ** 2
    return torch.sum(log_std_q - log_std_p + 0.5 * (var_ratio + mean_term) - 0.5, dim=-1)


def categorical_entropy(logits: torch.Tensor) -> torch.Tensor:
    """H(pi) = -sum_a pi(a) log pi(a)."""
    logp = torch.log_softmax(logits, dim=-1)
    return -torch.sum(torch.exp(logp) * logp, dim=-1)


def categorical_kl(logits_p: torch.Tensor, logits_q: torch.Tensor) -> torch.Tensor:
    """KL(p || q) = sum_a p(a) (log p(a) - log q(a))."""
    lp = torch.log_softmax(logits_p, dim=-1)
    lq = torch.log_softmax(logits_q, dim=-1)
    return torch.sum(torch.exp(lp) * (lp - lq), dim=-1)
