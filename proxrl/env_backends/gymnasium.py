"""Gymnasium's envs: ``gymnasium`` (the default) and ``gymnasium-sync`` (always Gymnasium's SyncVectorEnv).

With ``gymnasium``, a task of :data:`proxrl.fast_mujoco.TASKS` with its default kwargs is stepped by
:class:`proxrl.fast_mujoco.MujocoVectorEnv` (bit-identical to SyncVectorEnv, faster), and can be cut
into several processes (:class:`proxrl.env_workers.ProcessVectorEnv`): :meth:`GymnasiumBackend.fast` is
the one place that asks whether a run's envs are stepped so. Every other id, and ``gymnasium-sync``,
runs in Gymnasium's SyncVectorEnv.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from proxrl.env_backends import one_process, register
from proxrl.errors import ConfigError

__all__ = ["GymnasiumBackend"]


@dataclass(frozen=True)
class GymnasiumBackend:
    """Gymnasium's envs; with ``fast_step`` proxrl's fast vector step where it applies."""

    name: str
    fast_step: bool
    on_device: bool = False

    @property
    def host(self) -> str:
        return self.name

    def fast(self, env_id: str, env_kwargs: dict[str, Any] | None) -> bool:
        """Whether ``env_id`` with ``env_kwargs`` is stepped by :mod:`proxrl.fast_mujoco` here: this
        backend steps fast, the task is one of its :data:`~proxrl.fast_mujoco.TASKS`, with the default kwargs."""
        if not self.fast_step or env_kwargs:
            return False
        from proxrl.fast_mujoco import TASKS

        return env_id in TASKS

    def check(self, cfg: Any) -> None:
        """The env id is registered (importing the module of a ``module:Id``); more than one env process
        only for envs of the fast step, on POSIX, at most one per env."""
        from proxrl.envs import check_env_id

        if cfg.env_processes not in (1, "auto"):
            if cfg.env_kwargs:
                raise ConfigError(
                    "env_processes", cfg.env_processes, "above 1 needs the env's default kwargs (no env_kwargs)"
                )
            if not self.fast(cfg.env, cfg.env_kwargs):
                one_process(self, cfg)
            if os.name != "posix":
                raise ConfigError(
                    "env_processes", cfg.env_processes, f"above 1 needs a POSIX system (this is {os.name})"
                )
            n = cfg.num_envs * cfg.num_seeds
            if cfg.env_processes > n:
                raise ConfigError("env_processes", cfg.env_processes, f"must be at most num_envs * num_seeds = {n}")
        check_env_id(cfg.env)

    def processes(self, cfg: Any) -> tuple[int, str]:
        """A number of the config as it is; ``"auto"``: :func:`proxrl.env_workers.auto_processes` for envs
        of the fast step, else 1."""
        if cfg.env_processes != "auto":
            return cfg.env_processes, "env_processes"
        if not self.fast(cfg.env, cfg.env_kwargs):
            return 1, "the envs are not stepped by proxrl.fast_mujoco with default kwargs"
        from proxrl.env_workers import auto_processes

        return auto_processes(cfg.num_envs * cfg.num_seeds)

    def make(self, env_id: str, num_envs: int, processes: int = 1, env_kwargs: dict[str, Any] | None = None) -> Any:
        env_kwargs = dict(env_kwargs or {})
        if self.fast(env_id, env_kwargs):
            from proxrl.fast_mujoco import MujocoVectorEnv, fast_step_supported

            if fast_step_supported(env_id):
                if processes > 1:
                    from proxrl.env_workers import ProcessVectorEnv

                    return ProcessVectorEnv(env_id, num_envs, processes)
                return MujocoVectorEnv(env_id, num_envs)
        return gym.make_vec(
            env_id,
            num_envs=num_envs,
            vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
            **env_kwargs,
        )


register(
    GymnasiumBackend("gymnasium", fast_step=True),
    "Gymnasium's envs; Hopper, Walker2d, HalfCheetah, Ant v5 stepped by proxrl.fast_mujoco, others in SyncVectorEnv",
)
register(GymnasiumBackend("gymnasium-sync", fast_step=False), "Gymnasium's SyncVectorEnv for every env (the reference)")
