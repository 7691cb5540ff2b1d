"""Environments written in JAX, so that a whole rollout can run inside one ``jax.jit`` on the device.

Each environment is an object with pure, vmappable functions ``reset(key) -> EnvState`` and
``step(state, action) -> EnvState`` and the attributes ``obs_dim``, ``act_dim``, ``action_low``,
``action_high`` and ``max_episode_steps``. :func:`make` maps a Gymnasium id to its JAX port.

Needs the optional MuJoCo MJX package: ``pip install proxrl[mjx]`` (or ``proxrl[gpu]``).
"""

from __future__ import annotations

from typing import Any

from proxrl.errors import ConfigError, closest
from proxrl.jax_envs.base import EnvState

__all__ = ["EnvState", "make", "REGISTRY"]

REGISTRY = ("Hopper-v5",)
"""The Gymnasium ids with a JAX port (``env_backend="jax"``)."""


def make(env_id: str, **kwargs: Any) -> Any:
    """The JAX port of Gymnasium's ``env_id`` (keyword arguments go to its constructor)."""
    if env_id == "Hopper-v5":
        from proxrl.jax_envs.hopper import Hopper

        return Hopper(**kwargs)
    raise ConfigError("env", env_id, f"has no JAX port; available: {', '.join(REGISTRY)}{closest(env_id, REGISTRY)}")
