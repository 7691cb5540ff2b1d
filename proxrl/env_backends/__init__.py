"""Environment backends: who steps the envs of a run (``TrainConfig.env_backend``).

A backend is one module of this package (or of a plugin loaded with ``--import``) that registers an
:class:`EnvBackend` in ``registry("env_backend")``. It answers three questions, each in one place:

* ``check(cfg)``: a :class:`~proxrl.errors.ConfigError` for what it cannot run (an env id it does not
  know, env kwargs, several seeds, ...), asked once, when the run's plan is resolved
  (:func:`proxrl.plan.resolve`);
* ``processes(cfg)``: ``(processes, why)``, the processes that step the envs, this one included, with
  ``env_processes="auto"`` resolved (a number of the config is kept: ``check`` has vouched for it);
* ``make(env_id, num_envs, processes, env_kwargs)``: the envs, unchecked (:func:`proxrl.envs.make_vec_env`
  probes them): a Gymnasium vector env with SAME_STEP autoreset, or, for a backend whose ``on_device``
  is true, one JAX env that the on-device trainer vmaps (:mod:`proxrl.ondevice`).

``host`` names the backend that gives a run's envs on the host for evaluation and :func:`proxrl.load`
(itself, or Gymnasium's for a JAX port). The built-in backends: gymnasium, gymnasium-sync
(:mod:`.gymnasium`), envpool (:mod:`.envpool`), jax (:mod:`.jax`). Every module of this package is
imported by :func:`env_backend`, so adding a backend is adding its file.
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import Any, Protocol

from proxrl.errors import ConfigError
from proxrl.registry import registry

__all__ = ["EnvBackend", "env_backend", "one_process", "register"]


class EnvBackend(Protocol):
    """What a backend answers (module docstring)."""

    name: str
    on_device: bool
    host: str

    def check(self, cfg: Any) -> None: ...

    def processes(self, cfg: Any) -> tuple[int, str]: ...

    def make(self, env_id: str, num_envs: int, processes: int = 1, env_kwargs: dict[str, Any] | None = None) -> Any: ...


def register(backend: EnvBackend, doc: str) -> EnvBackend:
    """Register ``backend`` under its name (``registry("env_backend")``); ``doc`` is its one-line description."""

    def build() -> EnvBackend:
        return backend

    build.__doc__ = doc
    registry("env_backend").register(backend.name, on_device=backend.on_device)(build)
    return backend


_loaded = False


def _load_builtins() -> None:
    """Import every module of this package once: each registers its backends."""
    global _loaded
    if not _loaded:
        for m in pkgutil.iter_modules(__path__):
            importlib.import_module(f"{__name__}.{m.name}")
        _loaded = True


def env_backend(name: str, field_name: str = "env_backend") -> EnvBackend:
    """The registered backend ``name``; a :class:`ConfigError` on ``field_name`` listing them otherwise."""
    _load_builtins()
    if not isinstance(name, str):
        raise ConfigError(field_name, name, f"must be the name of an env backend: {', '.join(registry('env_backend'))}")
    return registry("env_backend").lookup(name, field_name).build()


def one_process(backend: EnvBackend, cfg: Any) -> None:
    """The ``env_processes`` check of a backend that steps its envs in one process (or on the device)."""
    if cfg.env_processes in (1, "auto"):
        return
    from proxrl.fast_mujoco import TASKS

    raise ConfigError(
        "env_processes",
        cfg.env_processes,
        f"above 1 needs env_backend 'gymnasium' and one of {sorted(TASKS)} "
        f"(got env_backend '{backend.name}', env '{cfg.env}')",
    )
