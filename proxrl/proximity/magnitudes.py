"""Magnitude k of a proximity constraint, updated once per iteration.

* ``constant``: k_t = k_0 (the paper: 0.01).
* ``exponential``: k_{t+1} = k_decay * k_t.
* ``linear``: k_t = k_0 + (k_final - k_0) * t / T.
* ``adaptive``: k doubles when the mean distance exceeds 1.5 x target and halves below
  target / 1.5 (the KL-penalty PPO rule of Schulman et al. 2017).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["magnitude_update"]


def magnitude_update(
    kind: str,
    k: jax.Array,
    *,
    k0: float,
    iteration: jax.Array,
    num_iterations: int,
    k_decay: float = 1.0,
    k_final: float = 0.0,
    target: float = 0.01,
    distance: jax.Array | float = 0.0,
) -> jax.Array:
    """k for the next iteration, after iteration ``iteration`` (0-based) has finished."""
    if kind == "constant":
        return k
    if kind == "exponential":
        return k * k_decay
    if kind == "linear":
        frac = jnp.minimum((iteration + 1).astype(jnp.float32) / num_iterations, 1.0)
        return jnp.asarray(k0 + (k_final - k0) * frac, k.dtype)
    if kind == "adaptive":
        up = distance > 1.5 * target
        down = distance < target / 1.5
        return jnp.where(up, k * 2.0, jnp.where(down, k * 0.5, k))
    raise ValueError(f"unknown magnitude schedule {kind!r}")
