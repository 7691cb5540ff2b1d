"""Run logging: ``metrics.csv`` always, TensorBoard event files optionally.

Both are written synchronously, in the training process's main thread, and flushed after every row:
a SIGKILL loses no row that either holds, TensorBoard holds every row that ``metrics.csv`` holds, and
a full or read-only disk is an ``OSError`` (naming the file) in the training loop, which reports it
(:class:`proxrl.checkpoint.StorageError`), never an exception in a writer thread. :meth:`RunLogger.sync`
makes both durable (fsync); the loop calls it before each checkpoint, so a checkpoint on disk implies
its rows on disk, even after a power loss.

The event files are TensorBoard's TFRecord format (tensorboardX's protocol buffers and checksum), one
event per row holding all its scalars; a resumed run's file starts with a ``SessionLog.START`` event
at its first step, which makes TensorBoard drop the earlier files' events from that step on (the rows
after the checkpoint, recomputed by the resumed run). :func:`read_tensorboard` reads them back the
same way.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import socket
import struct
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["RunLogger", "EventWriter", "csv_name", "csv_cells", "metric_key", "read_tensorboard"]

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


def csv_cells(step: int, metrics: dict[str, Any]) -> dict[str, str]:
    """The cells of one ``metrics.csv`` row, column -> text exactly as the file holds it."""
    row = {"global_step": step} | {csv_name(k): v for k, v in metrics.items()}
    return {k: str(_fmt(v)) for k, v in row.items()}


@contextlib.contextmanager
def naming(path: Path) -> Iterator[None]:
    """An ``OSError`` inside names ``path`` when it names no file (a write to an open file names none)."""
    try:
        yield
    except OSError as e:
        if e.filename is None:
            e.filename = str(path)
        raise


def _record(data: bytes) -> bytes:
    """One TFRecord: length, its masked CRC-32C, the data, its masked CRC-32C."""
    from tensorboardX.record_writer import masked_crc32c

    header = struct.pack("Q", len(data))
    return header + struct.pack("I", masked_crc32c(header)) + data + struct.pack("I", masked_crc32c(data))


class EventWriter:
    """A TensorBoard event file in ``logdir``, written in the caller's thread (no queue, no writer thread)."""

    def __init__(self, logdir: Path, purge_step: int | None = None, suffix: str = "") -> None:
        from tensorboardX.proto.event_pb2 import Event, SessionLog

        Path(logdir).mkdir(parents=True, exist_ok=True)
        # TensorBoard reads a directory's files in name order: the nanosecond stamp orders a resumed
        # run's file after the earlier ones, even within the same second
        stamp = f"{time.time():.0f}.{socket.gethostname()}.{time.time_ns():020d}.{os.getpid()}{suffix}"
        self.path = Path(logdir) / f"events.out.tfevents.{stamp}"
        self._fh = open(self.path, "wb")  # noqa: SIM115
        self._write(Event(wall_time=time.time(), file_version="brain.Event:2"))
        if purge_step is not None:
            self._write(Event(wall_time=time.time(), step=purge_step, session_log=SessionLog(status=SessionLog.START)))
        self.flush()

    def _write(self, event: Any) -> None:
        with naming(self.path):
            self._fh.write(_record(event.SerializeToString()))

    def add_scalars(self, step: int, scalars: dict[str, float]) -> None:
        """One event at ``step`` holding every scalar of ``scalars`` (tag -> value)."""
        from tensorboardX.proto.event_pb2 import Event
        from tensorboardX.proto.summary_pb2 import Summary

        values = [Summary.Value(tag=k, simple_value=float(v)) for k, v in scalars.items()]
        self._write(Event(wall_time=time.time(), step=int(step), summary=Summary(value=values)))

    def flush(self, sync: bool = False) -> None:
        """Hand the written events to the OS (and to the disk with ``sync``)."""
        with naming(self.path):
            self._fh.flush()
            if sync:
                os.fsync(self._fh.fileno())

    def close(self) -> None:
        try:
            self.flush()
        finally:
            self._fh.close()


class RunLogger:
    """Appends one row per iteration to ``metrics.csv`` and writes its scalars to TensorBoard.

    ``last_row`` holds the cells of the last row written (a checkpoint stores it: see
    :func:`proxrl.rundir.truncate_metrics`)."""

    def __init__(self, run_dir: Path, tensorboard: bool = True, purge_step: int | None = None) -> None:
        self.path = Path(run_dir) / "metrics.csv"
        self.columns: list[str] | None = None
        self.last_row: dict[str, str] | None = None
        if self.path.exists() and self.path.stat().st_size > 0:
            with open(self.path, newline="") as fh:
                self.columns = next(csv.reader(fh), None)
        self._fh = open(self.path, "a", newline="")  # noqa: SIM115
        self._writer = csv.writer(self._fh)
        self._tb = EventWriter(Path(run_dir) / "tb", purge_step) if tensorboard else None

    def log(self, step: int, metrics: dict[str, Any]) -> None:
        cells = csv_cells(step, metrics)
        with naming(self.path):
            if self.columns is None:
                self.columns = list(cells)
                self._writer.writerow(self.columns)
            self._writer.writerow([cells.get(c, "") for c in self.columns])
            self._fh.flush()
        self.last_row = cells
        if self._tb is not None:
            finite = {k: v for k, v in metrics.items() if isinstance(v, (int, float)) and math.isfinite(v)}
            self._tb.add_scalars(step, finite)
            self._tb.flush()

    def sync(self) -> None:
        """Make every row written so far durable (fsync ``metrics.csv`` and the event file)."""
        with naming(self.path):
            self._fh.flush()
            os.fsync(self._fh.fileno())
        if self._tb is not None:
            self._tb.flush(sync=True)

    def close(self) -> None:
        try:
            if self._tb is not None:
                self._tb.close()
        finally:
            with naming(self.path):
                self._fh.close()


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else str(v))
    return v


def _records(path: Path) -> list[bytes]:
    """The records of a TFRecord file (a torn last record, from a kill mid-write, is left out)."""
    data, out, pos = path.read_bytes(), [], 0
    while pos + 12 <= len(data):
        (n,) = struct.unpack("Q", data[pos : pos + 8])
        if pos + 12 + n + 4 > len(data):
            break
        out.append(data[pos + 12 : pos + 12 + n])
        pos += 12 + n + 4
    return out


def read_tensorboard(logdir: Path) -> dict[str, dict[int, float]]:
    """The scalars TensorBoard shows for ``logdir``: tag -> {step: value}. Files are read in name order
    and a ``SessionLog.START`` event drops what came before it from its step on, as TensorBoard does."""
    from tensorboardX.proto.event_pb2 import Event, SessionLog

    scalars: dict[str, dict[int, float]] = {}
    for path in sorted(Path(logdir).glob("events.out.tfevents.*")):
        for raw in _records(path):
            ev = Event.FromString(raw)
            if ev.HasField("session_log") and ev.session_log.status == SessionLog.START:
                for steps in scalars.values():
                    for s in [s for s in steps if s >= ev.step]:
                        del steps[s]
            for v in ev.summary.value:
                scalars.setdefault(v.tag, {})[ev.step] = v.simple_value
    return scalars
