"""EnvPool's C++ vector env (``env_backend="envpool"``; :mod:`proxrl.envpool_backend`, docs/envpool.md)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from proxrl.env_backends import one_process, register
from proxrl.errors import ConfigError

__all__ = ["EnvPoolBackend"]


@dataclass(frozen=True)
class EnvPoolBackend:
    """EnvPool's envs behind Gymnasium's vector API, in one process (EnvPool has its own threads)."""

    name: str = "envpool"
    on_device: bool = False
    host: str = "envpool"

    def check(self, cfg: Any) -> None:
        """No env kwargs, one env process; the id is checked against EnvPool's own list when the envs are made."""
        if cfg.env_kwargs:
            raise ConfigError("env_kwargs", cfg.env_kwargs, "is not supported with env_backend 'envpool'")
        one_process(self, cfg)

    def processes(self, cfg: Any) -> tuple[int, str]:
        return 1, "EnvPool steps its envs in its own threads"

    def make(self, env_id: str, num_envs: int, processes: int = 1, env_kwargs: dict[str, Any] | None = None) -> Any:
        if env_kwargs:
            raise ConfigError("env_kwargs", env_kwargs, "is not supported with env_backend 'envpool'")
        from proxrl.envpool_backend import EnvPoolVectorEnv

        return EnvPoolVectorEnv(env_id, num_envs)


register(EnvPoolBackend(), "EnvPool's C++ vector env (pip install 'proxrl[envpool]')")
