"""EnvPool as an environment backend (``TrainConfig.env_backend = "envpool"``).

:class:`EnvPoolVectorEnv` wraps an EnvPool pool (sync mode, one batch = all envs) so that it looks
to proxrl like the Gymnasium vector env of :func:`proxrl.envs.make_vec_env`:

* **SAME_STEP autoreset.** EnvPool 1.x resets a finished env on the *next* ``step`` (it ignores
  that step's action and returns reward 0). The adapter never lets that happen: as soon as a step
  ends some envs' episodes, it resets exactly those envs (``reset(env_id)``), puts their first
  observations into the returned batch and the true final observations into
  ``info["final_obs"]``. Every action sent is applied to a live episode, so no transition is lost,
  none is invented and no ignored action reaches the rollout.
* **Time limit as Gymnasium's.** EnvPool reports a step that both terminates and reaches the time
  limit as truncated only (``terminated = done & ~trunc``), which would bootstrap a terminal
  state. The pool is therefore built with an unreachable limit and the adapter counts steps itself:
  ``terminated`` is the env's own termination, ``truncated`` is ``elapsed >= max_episode_steps`` of
  the Gymnasium registration (1000 for Hopper-v5), both can be true, as with Gymnasium's TimeLimit.
* **Seeding.** EnvPool seeds its envs when the pool is built, so ``reset(seed=s)`` builds a new
  pool whose env ``i`` has seed ``s + i`` (a list gives one seed per env), the convention of
  Gymnasium's vector envs. ``reset()`` without a seed keeps the pool and its random streams.
  The same seeds give the same run; they do not give Gymnasium's numbers (another RNG).

The env states cannot be captured (:func:`proxrl.envstate.get_env_states` returns ``None``), so
``proxrl resume`` of an EnvPool run starts from reset envs and warns that it is not bit-identical.
See docs/envpool.md for the comparison of EnvPool's Hopper-v5 with Gymnasium's.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space

from proxrl.errors import ConfigError, closest

__all__ = ["EnvPoolVectorEnv", "SUPPORTED", "supported_ids"]

_MUJOCO = (
    "Ant",
    "HalfCheetah",
    "Hopper",
    "Humanoid",
    "HumanoidStandup",
    "InvertedDoublePendulum",
    "InvertedPendulum",
    "Pusher",
    "Reacher",
    "Swimmer",
    "Walker2d",
)
SUPPORTED: dict[str, str] = {f"{t}-{v}": f"{t}-{v}" for t in _MUJOCO for v in ("v4", "v5")} | {
    gid: gid for gid in ("CartPole-v1", "Acrobot-v1", "MountainCar-v0", "MountainCarContinuous-v0", "Pendulum-v1")
}
"""Gymnasium id -> EnvPool id of the tasks this backend offers (EnvPool registers them under the
same names; only Hopper-v5 has been compared in detail, see docs/envpool.md)."""

_NO_LIMIT = 2**31 - 1  # EnvPool's own time limit, never reached: the adapter truncates
_SEED_MAX = 2**31 - 1  # EnvPool seeds are C++ ints


def _import_envpool() -> Any:
    try:
        import envpool
    except ImportError as e:
        raise ConfigError(
            "env_backend", "envpool", f"needs the envpool package ({e}): pip install proxrl[envpool]"
        ) from e
    return envpool


def supported_ids() -> list[str]:
    """The Gymnasium ids this backend can make with the installed EnvPool."""
    envpool = _import_envpool()
    available = set(envpool.list_all_envs())
    return sorted(gid for gid, pid in SUPPORTED.items() if pid in available)


class EnvPoolVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` EnvPool copies of a Gymnasium id, with the vector API and SAME_STEP autoreset of Gymnasium.

    ``max_episode_steps`` defaults to the Gymnasium registration's time limit; ``envpool_kwargs``
    go to ``envpool.make`` (task options such as ``terminate_when_unhealthy``, or ``num_threads``).
    """

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(
        self, env_id: str, num_envs: int, seed: int = 0, max_episode_steps: int | None = None, **envpool_kwargs: Any
    ) -> None:
        self._envpool = _import_envpool()
        if env_id not in SUPPORTED or SUPPORTED[env_id] not in set(self._envpool.list_all_envs()):
            ids = supported_ids()
            raise ConfigError(
                "env_backend",
                "envpool",
                f"does not offer {env_id!r}{closest(env_id, ids)}; it supports: {', '.join(ids)}",
            )
        self.env_id, self.pool_id = env_id, SUPPORTED[env_id]
        self.num_envs = int(num_envs)
        limit = gym.spec(env_id).max_episode_steps if max_episode_steps is None else max_episode_steps
        self.max_episode_steps: int | None = limit
        self._kwargs = dict(envpool_kwargs)
        self._pool: Any = None
        self._build(self._seeds(seed))
        self.single_observation_space = self._pool.observation_space
        self.single_action_space = self._pool.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._elapsed = np.zeros(self.num_envs, np.int64)
        self._ids = np.arange(self.num_envs, dtype=np.int32)

    def _seeds(self, seed: int | list[int]) -> list[int]:
        seeds = [int(seed) + i for i in range(self.num_envs)] if np.isscalar(seed) else [int(s) for s in seed]
        if len(seeds) != self.num_envs:
            raise ValueError(f"reset got {len(seeds)} seeds for {self.num_envs} envs")
        if not all(0 <= s <= _SEED_MAX for s in seeds):
            raise ValueError(f"EnvPool seeds must lie in [0, {_SEED_MAX}] (seed + env index), got {seeds}")
        return seeds

    def _build(self, seeds: list[int]) -> None:
        if self._pool is not None:
            self._pool.close()
        self._pool = self._envpool.make(
            self.pool_id,
            env_type="gymnasium",
            num_envs=self.num_envs,
            batch_size=self.num_envs,
            env_seed=seeds,
            max_episode_steps=_NO_LIMIT,
            **self._kwargs,
        )

    def _scatter(self, rows: np.ndarray, info: dict[str, Any], out: np.ndarray | None = None) -> np.ndarray:
        """Rows of a pool answer put in env-index order (EnvPool tags each row with its env_id)."""
        ids = np.asarray(info["env_id"])
        if out is None:
            out = np.empty((self.num_envs, *rows.shape[1:]), rows.dtype)
        out[ids] = rows
        return out

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every env; a seed rebuilds the pool with env ``i`` seeded ``seed + i`` (or ``seed[i]``)."""
        if options:
            raise ValueError(f"EnvPoolVectorEnv.reset takes no options, got {sorted(options)}")
        if seed is not None:
            self._build(self._seeds(seed))
        obs, info = self._pool.reset()
        self._elapsed[:] = 0
        return self._scatter(np.asarray(obs), info), {}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step of every env; an env whose episode ends is reset within the same step."""
        actions = np.asarray(actions)
        if actions.shape[0] != self.num_envs:
            raise ValueError(f"step got actions for {actions.shape[0]} envs, the pool has {self.num_envs}")
        obs, reward, term, trunc, info = self._pool.step(actions, self._ids)
        obs = self._scatter(np.asarray(obs), info)
        reward = self._scatter(np.asarray(reward, np.float64), info)
        terminated = self._scatter(np.asarray(term, bool), info)
        if np.asarray(trunc).any():  # the pool's own limit is unreachable; a truncation there is a bug
            raise RuntimeError(f"EnvPool truncated {self.env_id} although its time limit is {_NO_LIMIT}")
        self._elapsed += 1
        if self.max_episode_steps is None:
            truncated = np.zeros(self.num_envs, bool)
        else:
            truncated = self._elapsed >= self.max_episode_steps
        done = terminated | truncated
        infos: dict[str, Any] = {}
        if done.any():
            ended = np.flatnonzero(done).astype(np.int32)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in ended:
                final_obs[i] = obs[i].copy()
            first, rinfo = self._pool.reset(ended)
            self._scatter(np.asarray(first), rinfo, out=obs)
            self._elapsed[ended] = 0
            infos = {"final_obs": final_obs, "_final_obs": done.copy()}
        return obs, reward, terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        pool = getattr(self, "_pool", None)  # absent when __init__ failed
        if pool is not None:
            pool.close()
            self._pool = None

    def __repr__(self) -> str:
        return f"EnvPoolVectorEnv({self.env_id}, num_envs={self.num_envs})"
