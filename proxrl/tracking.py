"""``proxrl train --track``: the run's metrics, config and versions logged to Weights & Biases.

Optional: ``pip install 'proxrl[wandb]'``. ``WANDB_MODE=offline`` logs without an account into
``./wandb/offline-run-*`` (``wandb sync`` uploads it later). The TensorBoard events and metrics.csv of
the run directory are written as without tracking.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from proxrl.config import ConfigError, TrainConfig, to_dict

__all__ = ["WandbTracker"]


class WandbTracker:
    """One W&B run for one proxrl run; :meth:`log` is a ``train`` callback."""

    def __init__(self, cfg: TrainConfig, project: str = "proxrl", entity: str | None = None) -> None:
        try:
            import wandb
        except ImportError:
            raise ConfigError("track", True, "needs Weights & Biases: pip install 'proxrl[wandb]'") from None
        name = cfg.run_dir.rstrip("/").split("/")[-1] if cfg.run_dir else None
        self._batch = cfg.batch_size
        self._run = wandb.init(
            project=project,
            entity=entity,
            name=name,
            dir=cfg.run_dir,
            config=to_dict(dataclasses.replace(cfg)),
            reinit="finish_previous",
        )

    def log(self, iteration: int, metrics: dict[str, Any]) -> None:
        """Log one iteration's metrics at its global step (per seed: ``metrics['seed']`` prefixes the keys)."""
        seed = metrics.get("seed")
        prefix = f"seed{int(seed)}/" if seed is not None else ""
        row = {f"{prefix}{k}": v for k, v in metrics.items() if k != "seed"}
        self._run.log(row | {"global_step": (iteration + 1) * self._batch}, step=(iteration + 1) * self._batch)

    def finish(self) -> None:
        """Close the W&B run (flushes its files)."""
        self._run.finish()
