"""The state every JAX environment returns from ``reset`` and ``step``."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax

__all__ = ["EnvState"]


class EnvState(NamedTuple):
    """One environment's state after ``reset`` or ``step`` (a pytree: ``jax.vmap`` stacks it).

    ``obs`` is the observation of ``physics`` (float32); ``reward``, ``terminated`` and ``truncated``
    belong to the step that produced this state (0 and False after ``reset``), as Gymnasium's
    ``step`` returns them; ``truncated`` is the time limit alone and, as with Gymnasium's
    ``TimeLimit``, may be True together with ``terminated``. ``steps`` counts the episode's steps.
    """

    physics: Any
    obs: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    steps: jax.Array
    info: dict[str, jax.Array]
