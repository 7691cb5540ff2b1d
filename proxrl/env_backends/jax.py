"""JAX ports of Gymnasium's envs, stepped on the device (``env_backend="jax"``; :mod:`proxrl.jax_envs`,
trained by :mod:`proxrl.ondevice`, docs/gpu.md)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from proxrl.env_backends import one_process, register
from proxrl.errors import ConfigError, closest

__all__ = ["JaxBackend"]


@dataclass(frozen=True)
class JaxBackend:
    """A JAX port of the env, vmapped and stepped inside the compiled rollout; its host twin (for eval
    and :func:`proxrl.load`, which need the Gymnasium env's spaces) is gymnasium-sync."""

    name: str = "jax"
    on_device: bool = True
    host: str = "gymnasium-sync"

    def check(self, cfg: Any) -> None:
        """A JAX port of the env, one seed, the env's defaults, the envs on the device."""
        from proxrl.jax_envs import REGISTRY

        if cfg.env not in REGISTRY:
            raise ConfigError(
                "env",
                cfg.env,
                f"has no JAX port for env_backend 'jax'; available: {', '.join(REGISTRY)}"
                f"{closest(str(cfg.env), REGISTRY)}",
            )
        if cfg.num_seeds != 1:
            raise ConfigError("num_seeds", cfg.num_seeds, "env_backend 'jax' trains one seed per run (num_seeds=1)")
        if cfg.env_kwargs:
            raise ConfigError("env_kwargs", cfg.env_kwargs, "is not supported with env_backend 'jax'")
        if cfg.env_processes not in (1, "auto"):
            raise ConfigError(
                "env_processes", cfg.env_processes, "env_backend 'jax' steps the envs on the device: use 1"
            )
        one_process(self, cfg)

    def processes(self, cfg: Any) -> tuple[int, str]:
        return 1, "the envs are stepped on the device"

    def make(self, env_id: str, num_envs: int, processes: int = 1, env_kwargs: dict[str, Any] | None = None) -> Any:
        """The JAX port of ``env_id`` (one env; the trainer vmaps it over ``num_envs``)."""
        from proxrl.jax_envs import make

        return make(env_id, **(env_kwargs or {}))


register(JaxBackend(), "JAX ports stepped on the device (Hopper-v5 on MuJoCo MJX, pip install 'proxrl[mjx]')")
