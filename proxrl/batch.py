"""The arrays an on-policy algorithm learns from: the time-major :class:`Rollout` the environment loop
collects and the flat :class:`Batch` (with advantages and returns) its loss reads."""

from __future__ import annotations

from typing import NamedTuple

import jax

__all__ = ["Rollout", "Batch"]


class Rollout(NamedTuple):
    """What the environment loop collects, time-major (T, N, ...)."""

    obs: jax.Array  # normalised observations s_t
    actions: jax.Array  # sampled (unclipped) actions a_t
    rewards: jax.Array  # scaled rewards r_t
    dones: jax.Array  # 1.0 where the episode ended at t (terminated or truncated)
    truncated: jax.Array  # 1.0 where it ended by the time limit only
    final_obs: jax.Array  # normalised true final observation where truncated, else 0
    last_obs: jax.Array  # (N, obs_dim): s_T, to bootstrap the last step


class Batch(NamedTuple):
    """A (mini)batch of transitions; every field has the batch dimension first."""

    obs: jax.Array
    actions: jax.Array
    logp: jax.Array
    values: jax.Array
    advantages: jax.Array
    returns: jax.Array
