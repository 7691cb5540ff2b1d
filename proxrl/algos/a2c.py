"""A2C's loss (synchronous advantage actor-critic, Mnih et al. 2016)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from proxrl.algos.base import register_algorithm
from proxrl.algos.ppo import value_loss
from proxrl.batch import Batch
from proxrl.config import A2CConfig, OnPolicyConfig

__all__ = ["a2c_loss"]


def a2c_loss(model: Any, params: Any, batch: Batch, cfg: OnPolicyConfig) -> tuple[jax.Array, dict[str, jax.Array]]:
    """loss = -mean(A * log pi(a|s)) + vf_coef * 1/2 mean (V - R)^2 - ent_coef * H.

    One full-batch step per rollout (``TrainConfig.schedule``), so the
    behaviour policy is the current one; approx_kl is logged for comparison with PPO.
    """
    dist = model.dist(params, batch.obs)
    logp = model.log_prob(dist, batch.actions)
    adv = batch.advantages
    if cfg.norm_adv:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg_loss = -jnp.mean(jax.lax.stop_gradient(adv) * logp)
    v = model.value(params, batch.obs)
    v_loss = value_loss(v, batch.values, batch.returns, None)
    entropy = jnp.mean(model.entropy(dist))
    log_ratio = logp - batch.logp
    metrics = {
        "losses/policy_loss": pg_loss,
        "losses/value_loss": v_loss,
        "losses/entropy": entropy,
        "losses/approx_kl": jnp.mean(jnp.exp(log_ratio) - 1.0 - log_ratio),
    }
    if model.kind == "gaussian":
        metrics["charts/log_std"] = jnp.mean(dist[1])
    return pg_loss + cfg.vf_coef * v_loss - cfg.ent_coef * entropy, metrics


register_algorithm("a2c", A2CConfig, a2c_loss, "A2C: one full-batch advantage actor-critic step per rollout")
