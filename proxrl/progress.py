"""The training progress display: current steps/s (over the last iterations, not since the start), ETA and
the recent mean return.

On a terminal it is a rich progress bar; when stdout is not a terminal (``nohup``, CI, ``| tee``) it
prints one plain line at the first iteration, then at most every ``every_s`` seconds, and at the end.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from typing import TextIO

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``75`` -> ``'1m15s'``, ``4000`` -> ``'1h06m'``; ``'?'`` when unknown."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


class Progress:
    """Steps done of ``total``, the current steps/s, ETA and recent return; a no-op when not ``enabled``.

    ``seeds`` multiplies the per-seed step count for the steps/s (all seeds' env steps per second).
    ``window`` is the number of recent updates the steps/s is measured over. ``tty`` forces (True) or
    disables (False) the terminal bar; by default it follows ``stream.isatty()``."""

    def __init__(
        self,
        total: int,
        enabled: bool = True,
        completed: int = 0,
        seeds: int = 1,
        *,
        stream: TextIO | None = None,
        tty: bool | None = None,
        every_s: float = 10.0,
        window: int = 5,
    ) -> None:
        self.total, self.seeds, self.every_s = total, seeds, every_s
        self.enabled = enabled
        self._stream = stream or sys.stdout
        self._tty = self._stream.isatty() if tty is None else tty
        self._samples: deque[tuple[float, int]] = deque(maxlen=window + 1)
        self._samples.append((time.perf_counter(), completed))
        self._started_at_construction = True
        self._last_line = -math.inf
        self._step, self._sps, self._ret = completed, math.nan, math.nan
        self._bar = None
        if enabled and self._tty:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(
                TextColumn("[bold]train"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[sps]:>7} steps/s  return {task.fields[ret]:>8.1f}  ETA {task.fields[eta]}"),
                console=Console(file=self._stream),
            )
            self._task = self._bar.add_task("train", total=total, completed=completed, sps="-", ret=math.nan, eta="?")
            self._bar.start()

    @property
    def sps(self) -> float:
        """Steps/s over the last ``window`` updates (NaN before the second sample)."""
        return self._sps

    @property
    def eta(self) -> float:
        """Seconds left at the current steps/s (NaN when unknown)."""
        if not math.isfinite(self._sps) or self._sps <= 0:
            return math.nan
        return (self.total - self._step) * self.seeds / self._sps

    def update(self, step: int, ret: float) -> None:
        """Record that ``step`` (per seed) steps are done and the recent mean return is ``ret``."""
        now = time.perf_counter()
        self._samples.append((now, step))
        if self._started_at_construction and len(self._samples) == 3:
            self._samples.popleft()  # the first iteration holds the compilation: leave it out from then on
            self._started_at_construction = False
        t0, s0 = self._samples[0]
        if now > t0 and step > s0:
            self._sps = self.seeds * (step - s0) / (now - t0)
        self._step, self._ret = step, ret
        if not self.enabled:
            return
        sps = f"{self._sps:,.0f}" if math.isfinite(self._sps) else "-"
        if self._bar is not None:
            self._bar.update(self._task, completed=step, sps=sps, ret=ret, eta=format_duration(self.eta))
            return
        first = self._last_line == -math.inf
        if first or step >= self.total or now - self._last_line >= self.every_s:
            self._last_line = now
            print(self.line(), file=self._stream, flush=True)

    def line(self) -> str:
        """The plain progress line."""
        pct = 100.0 * self._step / self.total if self.total else 100.0
        sps = f"{self._sps:,.0f}" if math.isfinite(self._sps) else "-"
        ret = f"{self._ret:.1f}" if math.isfinite(self._ret) else "-"
        return (
            f"train: {self._step:,}/{self.total:,} steps ({pct:.0f}%) | {sps} steps/s | return {ret} | "
            f"ETA {format_duration(self.eta)}"
        )

    def close(self) -> None:
        """Stop the bar (a no-op in plain mode)."""
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
