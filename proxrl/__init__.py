"""proxrl: proximity-constrained reinforcement learning in JAX.

``import proxrl`` has no side effects: the trainer and its config classes load on first use
(``proxrl.train(cfg)``, ``proxrl.TrainConfig``), and JAX's settings are changed only by the trainer
and the command line (:func:`proxrl._jax_setup.configure_jax`). The proximity core for your own
training loop is :mod:`proxrl.proximity`.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "A2CConfig": "proxrl.config",
    "ConfigError": "proxrl.config",
    "ConstraintConfig": "proxrl.config",
    "ExactConfig": "proxrl.config",
    "OnPolicyConfig": "proxrl.config",
    "PolicyConfig": "proxrl.config",
    "PPOConfig": "proxrl.config",
    "ProxrlError": "proxrl.errors",
    "TrainConfig": "proxrl.config",
    "Result": "proxrl.train",
    "Policy": "proxrl.policy",
    "load": "proxrl.policy",
}

__all__ = [
    "A2CConfig",
    "ConfigError",
    "ConstraintConfig",
    "ExactConfig",
    "OnPolicyConfig",
    "PPOConfig",
    "PolicyConfig",
    "ProxrlError",
    "Result",
    "TrainConfig",
    "__version__",
    "train",
    "Policy",
    "load",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    if name == "train":  # the module proxrl.train, which is callable: proxrl.train(cfg)
        return importlib.import_module("proxrl.train")
    raise AttributeError(f"module 'proxrl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
