"""Algorithms as a loss, each one a ``registry("algorithm")`` entry; the on-policy loop
(:mod:`proxrl.onpolicy`) is shared.

``loss(model, params, batch, settings) -> (loss, metrics)`` with ``settings`` the algorithm's settings
class (:class:`proxrl.config.OnPolicyConfig` or a subclass). ``pc-<name>`` is the algorithm with the
proximity constraint(s), added by the update (:mod:`proxrl.updates`) through :mod:`proxrl.proximity`.
Adding an algorithm: its file (loss, settings, :func:`register_algorithm`) and its line below; a
plugin module registers one the same way and is loaded with ``--import``.
"""

from __future__ import annotations

from proxrl.algos import a2c, ppo  # noqa: F401  (the built-in algorithms: each module registers its own)
from proxrl.algos.base import Algorithm, register_algorithm
from proxrl.registry import registry

__all__ = ["Algorithm", "algorithm", "register_algorithm"]


def algorithm(algo: str) -> Algorithm:
    """The registered algorithm of ``algo`` ('pc-ppo' -> PPO)."""
    return registry("algorithm").lookup(algo.removeprefix("pc-"), "algo").build()
