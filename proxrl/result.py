"""What a training returns: :class:`Result`, the same for the host loop and the on-device loop."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from proxrl.config import TrainConfig

__all__ = ["DeviceTiming", "Result"]


@dataclass
class DeviceTiming:
    """Where the time of an on-device run went."""

    compile_s: float = 0.0
    """XLA compile of init + run (not in any row's time)."""
    init_s: float = 0.0
    """The first reset of all envs (after its compile)."""
    call_s: list[float] = field(default_factory=list)
    """Wall time of each run call, to completion."""
    iterations_per_call: int = 1
    device: str = ""

    def steady_sps(self, cfg: TrainConfig) -> float:
        """Env steps per second of the calls after the first (NaN with a single call)."""
        calls = self.call_s[1:]
        if not calls:
            return math.nan
        steps_per_call = cfg.batch_size * self.iterations_per_call
        n_full = len(calls) - (1 if cfg.num_iterations % self.iterations_per_call else 0)
        if n_full <= 0:
            return math.nan
        return steps_per_call * n_full / sum(calls[:n_full])


@dataclass
class Result:
    """What a training returns (:func:`proxrl.train.train` and :func:`proxrl.ondevice.train_on_device`)."""

    config: TrainConfig
    model: Any
    learner: Any
    normalizer: Any
    metrics: list[dict[str, float]] = field(default_factory=list)
    run_dir: Path | None = None
    interrupted: bool = False
    members: list[Result] = field(default_factory=list)
    """One result per seed when ``num_seeds > 1`` (then ``learner`` is stacked per seed and
    ``metrics`` empty)."""
    timing: DeviceTiming | None = None
    """How the calls of an on-device run (:func:`proxrl.ondevice.train_on_device`) spent their time."""

    @property
    def params(self) -> Any:
        return self.learner.params
