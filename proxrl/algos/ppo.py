"""PPO's loss (Schulman et al. 2017), as in openai/baselines ppo2 for MuJoCo."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from proxrl.algos.base import register_algorithm
from proxrl.batch import Batch
from proxrl.config import PPOConfig

__all__ = ["ppo_loss", "clipped_surrogate", "value_loss"]


def clipped_surrogate(ratio: jax.Array, adv: jax.Array, clip: float) -> jax.Array:
    """L^CLIP as a loss: mean max(-A r, -A clip(r, 1 - eps, 1 + eps))."""
    return jnp.mean(jnp.maximum(-adv * ratio, -adv * jnp.clip(ratio, 1.0 - clip, 1.0 + clip)))


def value_loss(v: jax.Array, v_old: jax.Array, returns: jax.Array, clip: float | None) -> jax.Array:
    """1/2 mean (V - R)^2, or with clipping 1/2 mean max((V - R)^2, (V_old + clip(V - V_old) - R)^2)."""
    unclipped = (v - returns) ** 2
    if clip is None:
        return 0.5 * jnp.mean(unclipped)
    v_clipped = v_old + jnp.clip(v - v_old, -clip, clip)
    return 0.5 * jnp.mean(jnp.maximum(unclipped, (v_clipped - returns) ** 2))


def ppo_loss(model: Any, params: Any, batch: Batch, cfg: PPOConfig) -> tuple[jax.Array, dict[str, jax.Array]]:
    """loss = L^CLIP + vf_coef * L^V - ent_coef * H (a loss to minimise: -L of the paper)."""
    dist = model.dist(params, batch.obs)
    logp = model.log_prob(dist, batch.actions)
    log_ratio = logp - batch.logp
    ratio = jnp.exp(log_ratio)
    adv = batch.advantages
    if cfg.norm_adv:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg_loss = clipped_surrogate(ratio, adv, cfg.clip_coef)
    v = model.value(params, batch.obs)
    v_loss = value_loss(v, batch.values, batch.returns, cfg.clip_coef if cfg.clip_vloss else None)
    entropy = jnp.mean(model.entropy(dist))
    loss = pg_loss + cfg.vf_coef * v_loss - cfg.ent_coef * entropy
    metrics = {
        "losses/policy_loss": pg_loss,
        "losses/value_loss": v_loss,
        "losses/entropy": entropy,
        "losses/approx_kl": jnp.mean((ratio - 1.0) - log_ratio),
        "losses/clipfrac": jnp.mean((jnp.abs(ratio - 1.0) > cfg.clip_coef).astype(jnp.float32)),
    }
    if model.kind == "gaussian":
        metrics["charts/log_std"] = jnp.mean(dist[1])
    return loss, metrics


register_algorithm("ppo", PPOConfig, ppo_loss, "PPO (clipped surrogate, clipped value loss), as openai/baselines ppo2")
