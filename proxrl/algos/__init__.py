"""Algorithms as a loss and an update schedule; the on-policy loop is shared.

``loss(model, params, batch, cfg) -> (loss, metrics)``; ``schedule(cfg) -> (epochs, minibatches)``
per rollout. ``pc-<name>`` is the algorithm with the proximity constraint(s).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from proxrl.algos.a2c import a2c_loss
from proxrl.algos.ppo import ppo_loss
from proxrl.config import PPOConfig

__all__ = ["Algorithm", "ALGORITHMS", "algorithm"]


@dataclass(frozen=True)
class Algorithm:
    """An on-policy algorithm: its loss and how many epochs x minibatches it takes per rollout."""

    name: str
    loss: Callable
    schedule: Callable[[PPOConfig], tuple[int, int]]


ALGORITHMS = {
    "ppo": Algorithm("ppo", ppo_loss, lambda c: (c.num_epochs, c.num_minibatches)),
    "a2c": Algorithm("a2c", a2c_loss, lambda c: (1, 1)),
}


def algorithm(algo: str) -> Algorithm:
    """The base algorithm of ``algo`` ('pc-ppo' -> PPO)."""
    return ALGORITHMS[algo.removeprefix("pc-")]
