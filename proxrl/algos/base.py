"""An algorithm as a ``registry("algorithm")`` entry: its name, its settings class and its loss.

``loss(model, params, batch, settings) -> (loss, metrics)``; the on-policy loop (:mod:`proxrl.onpolicy`)
and the proximity constraint(s) of ``pc-<name>`` (:mod:`proxrl.updates`) are shared by every algorithm.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from proxrl.registry import registry

__all__ = ["Algorithm", "register_algorithm"]


@dataclass(frozen=True)
class Algorithm:
    """An on-policy algorithm: its name, its loss and the class of its settings."""

    name: str
    loss: Callable
    settings: type


def register_algorithm(name: str, settings: type, loss: Callable, doc: str | None = None) -> Algorithm:
    """Register ``name`` (``--algo name`` and ``--algo pc-name``) with its settings class (a subclass of
    :class:`proxrl.config.OnPolicyConfig`: the registry entry's ``params``) and its loss. Its settings are
    read from ``TrainConfig.<name>`` where the config has that section (``ppo``, ``a2c``), else from
    ``TrainConfig.algo_params``."""
    algorithm = Algorithm(name, loss, settings)

    def build(**values: Any) -> Algorithm:
        return algorithm

    build.__doc__ = doc or (loss.__doc__ or "").strip().split("\n")[0]
    registry("algorithm").register(name, params=settings)(build)
    return algorithm
