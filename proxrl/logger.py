"""Run logging: ``metrics.csv`` always, TensorBoard event files (tensorboardX) optionally."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

__all__ = ["RunLogger", "csv_name", "metric_key"]

CHART_KEYS = frozenset({"episodic_return", "episodic_length", "episodes", "sps", "time", "learning_rate", "log_std"})
PLAIN_KEYS = frozenset({"global_step", "iteration"})


def csv_name(key: str) -> str:
    """'charts/episodic_return' -> 'episodic_return'; proximity keys keep their namespace."""
    for prefix in ("charts/", "losses/"):
        if key.startswith(prefix):
            return key[len(prefix) :]
    return key


def metric_key(column: str) -> str:
    """The inverse of :func:`csv_name`: a metrics.csv column back to its namespaced key."""
    if "/" in column or column in PLAIN_KEYS:
        return column
    return ("charts/" if column in CHART_KEYS else "losses/") + column


class RunLogger:
    """Appends one row per iteration to ``metrics.csv`` and writes scalars to TensorBoard."""

    def __init__(self, run_dir: Path, tensorboard: bool = True, purge_step: int | None = None) -> None:
        self.path = Path(run_dir) / "metrics.csv"
        self.columns: list[str] | None = None
        if self.path.exists() and self.path.stat().st_size > 0:
            with open(self.path, newline="") as fh:
                self.columns = next(csv.reader(fh), None)
        self._fh = open(self.path, "a", newline="")  # noqa: SIM115
        self._writer = csv.writer(self._fh)
        self._tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(str(Path(run_dir) / "tb"), flush_secs=30, purge_step=purge_step)

    def log(self, step: int, metrics: dict[str, Any]) -> None:
        row = {"global_step": step} | {csv_name(k): v for k, v in metrics.items()}
        if self.columns is None:
            self.columns = list(row)
            self._writer.writerow(self.columns)
        self._writer.writerow([_fmt(row.get(c, "")) for c in self.columns])
        self._fh.flush()
        if self._tb is not None:
            for k, v in metrics.items():
                if isinstance(v, (int, float)) and math.isfinite(v):
                    self._tb.add_scalar(k, v, step)

    def close(self) -> None:
        self._fh.close()
        if self._tb is not None:
            self._tb.close()


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else str(v))
    return v
