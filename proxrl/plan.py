"""``resolve(config) -> Plan``: a run's settings parsed once, at its entry point.

The command line, :func:`proxrl.train` (a config or a plan), a sweep's or a run set's trial and
:func:`proxrl.ondevice.train_on_device` resolve their config here, once: :func:`proxrl.config.validate`
checks every field (importing ``cfg.imports``, querying Gymnasium's registry, reading the machine's
memory: the costly part), the env backend is looked up and ``env_processes="auto"`` becomes the
number used. What runs afterwards takes the :class:`Plan` and checks nothing again.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from proxrl.config import TrainConfig, validate
from proxrl.env_backends import EnvBackend, env_backend

__all__ = ["Plan", "resolve"]


@dataclass(frozen=True)
class Plan:
    """A validated run: its ``config`` (``env_processes`` resolved: what ``config.json`` records), its
    env ``backend``, the ``processes`` that step the envs and why that many."""

    config: TrainConfig
    backend: EnvBackend
    processes: int
    processes_why: str

    @property
    def on_device(self) -> bool:
        """Whether the envs are stepped on the device (:mod:`proxrl.ondevice`)."""
        return self.backend.on_device


def resolve(cfg: TrainConfig | Plan) -> Plan:
    """The :class:`Plan` of ``cfg``, validated once (a plan is returned as it is)."""
    if isinstance(cfg, Plan):
        return cfg
    validate(cfg)
    backend = env_backend(cfg.env_backend)
    processes, why = backend.processes(cfg)
    if cfg.env_processes != processes:
        cfg = dataclasses.replace(cfg, env_processes=processes)
    return Plan(cfg, backend, processes, why)


def config_of(cfg: Any) -> TrainConfig:
    """The config of a :class:`Plan` or a config."""
    return cfg.config if isinstance(cfg, Plan) else cfg
