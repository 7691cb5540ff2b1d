"""Checkpoints: msgpack (no pickle), checksummed, written atomically (temporary file, fsync, rename).

A checkpoint file is a 48-byte header (``MAGIC``, the payload's length as 8 little-endian bytes and
its SHA-256 digest) followed by the payload, a msgpack map ``{"format", "version", "meta", "learner",
"normalizer", "loop"}``. The digest is checked before anything is decoded, so a truncated or
bit-flipped file is named as such; the learner is restored into a template of the right structure
with ``flax.serialization``, so a foreign file is rejected with :class:`CheckpointError`, never
executed. Files of version 1 (plain msgpack, no header, no checksum) are still read.

:func:`scan_checkpoints` walks a run's checkpoints newest first and reports the ones it has to skip
(and why); :func:`set_aside` renames a bad file out of the way (checkpoints are never deleted, except
by the rotation that keeps the ``keep`` newest, after the new one is in place).

:func:`atomic_write_bytes` removes its temporary file when a write fails; :func:`remove_stale_temp_files`
removes those that killed processes left. :func:`storage_error` turns a full or read-only disk into the
one-line :class:`StorageError` that says what was kept.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from proxrl.errors import ProxrlError

__all__ = [
    "CheckpointError",
    "CheckpointSchedule",
    "StorageError",
    "atomic_write_bytes",
    "is_storage_error",
    "remove_stale_temp_files",
    "storage_error",
    "Skipped",
    "save_checkpoint",
    "load_checkpoint",
    "latest_checkpoint",
    "checkpoint_files",
    "checkpoint_iteration",
    "scan_checkpoints",
    "set_aside",
    "restore_learner",
]

FORMAT = "proxrl-checkpoint"
VERSION = 2
MAGIC = b"PRXLCKP2"
_HEADER = len(MAGIC) + 8 + 32
_NAME = re.compile(r"^ckpt_(\d{8})\.msgpack$")


class CheckpointError(ProxrlError, ValueError):
    """A checkpoint file is missing, truncated, corrupted, foreign or incompatible.

    ``kind`` says which: ``"missing"``, ``"empty"``, ``"truncated"``, ``"corrupted"``, ``"foreign"``
    (another run's or not a proxrl checkpoint), ``"incompatible"`` (another version, model or env) or
    ``"none"`` (no usable checkpoint in a directory)."""

    def __init__(self, message: str, kind: str = "incompatible") -> None:
        super().__init__(message)
        self.kind = kind


def temp_path(path: Path) -> Path:
    """The temporary file :func:`atomic_write_bytes` writes ``path`` through: ``.<name>.tmp-<pid>``."""
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see either the old file or the complete new one.

    The data goes to :func:`temp_path`, is fsync'ed and renamed over ``path``. On any failure (a full
    disk, a signal) the temporary file is removed and the old ``path`` is untouched; an ``OSError``
    names ``path`` (``filename``), whichever call failed (a write to the open file names none)."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        if isinstance(e, OSError):
            e.filename, e.filename2 = str(path), None  # the file being written, not its temporary name
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


_TEMP = re.compile(r"^\..+\.tmp-(\d+)$")


def _process_alive(pid: int) -> bool:
    """Whether a process with this id exists (one of another user counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temp_files(directory: Path) -> list[Path]:
    """Remove the temporary files (``.<name>.tmp-<pid>``) that a process killed in the middle of
    :func:`atomic_write_bytes` left in ``directory``; returns the ones removed.

    A file is stale when its process no longer exists, or is this process: the training loop calls
    this before it writes anything there, and a failed write of this process removes its own file, so
    one with this process's id was left by an earlier process that had the same id (a container restarted
    with the same PID). A file of another live process is kept: it may be writing it now. A file that
    cannot be removed (a read-only disk) is left; the write that follows reports the disk."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    removed = []
    for p in sorted(directory.iterdir()):
        m = _TEMP.match(p.name)
        if m is None or not p.is_file():
            continue
        pid = int(m.group(1))
        if pid != os.getpid() and _process_alive(pid):
            continue
        with contextlib.suppress(OSError):
            p.unlink()
            removed.append(p)
    return removed


STORAGE_ERRNOS = {
    errno.ENOSPC: "free space on that disk (or move the run directory to a disk with room)",
    errno.EDQUOT: "free space in your disk quota (or move the run directory elsewhere)",
    errno.EROFS: "make the file system writable (or copy the run directory to a writable disk and resume the copy)",
    errno.EACCES: "give this user write permission on the run directory and its files (chmod -R u+w RUN_DIR), "
    "or copy the run directory to a folder you own and resume the copy",
}
"""The errors of a run directory that cannot be written, and what to do about each."""


class StorageError(CheckpointError):
    """The run directory could not be written: its disk is full (``ENOSPC``), over quota (``EDQUOT``) or
    read-only (``EROFS``). The message is one line: the file, the reason, what was kept (the last good
    checkpoint) and what to do; ``errno`` is the system's error number. A :class:`CheckpointError`
    (``kind`` ``"storage"``), so the ``proxrl`` command prints it as one line."""

    def __init__(self, message: str, errno_: int) -> None:
        super().__init__(message, "storage")
        self.errno = errno_


def is_storage_error(e: BaseException, directories: list[Path]) -> bool:
    """Whether ``e`` is an OSError of :data:`STORAGE_ERRNOS` on a file inside one of ``directories``."""
    if not isinstance(e, OSError) or e.errno not in STORAGE_ERRNOS or e.filename is None:
        return False
    target = Path(os.fsdecode(e.filename)).absolute()
    return any(target.is_relative_to(Path(d).absolute()) for d in directories)


def storage_error(e: OSError, run_dir: Path) -> StorageError:
    """The one-line :class:`StorageError` for ``e`` (see :func:`is_storage_error`) in ``run_dir``."""
    run_dir = Path(run_dir)
    reason = f"{e.strerror or os.strerror(e.errno)} ({errno.errorcode.get(e.errno, e.errno)})"
    try:
        intact, _ = scan_checkpoints(run_dir / "checkpoints")
    except (CheckpointError, OSError):
        intact = []
    if intact:
        path, ck = intact[0]
        kept = f"the last good checkpoint, {path} (iteration {ck['meta'].get('iteration')}), is intact"
        then = f"then continue with `proxrl resume {run_dir}`"
    elif (run_dir / "config.json").exists():
        kept = "no checkpoint had been written yet"
        then = f"then `proxrl resume {run_dir}` starts the run over from iteration 0"
    else:
        kept = "nothing of the run had been written yet"
        then = "then run the same `proxrl train` command again"
    return StorageError(
        f"cannot write {os.fsdecode(e.filename)}: {reason}; the run stopped and {kept}; "
        f"{STORAGE_ERRNOS[e.errno]}, {then}",
        e.errno,
    )


def save_checkpoint(
    directory: Path,
    iteration: int,
    learner: Any,
    normalizer: dict[str, np.ndarray],
    meta: dict[str, Any],
    keep: int,
    loop: dict[str, Any] | None = None,
) -> Path:
    """Write ``ckpt_<iteration>.msgpack`` in ``directory`` and keep only the ``keep`` latest."""
    import flax.serialization as fser
    import jax

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "meta": json.dumps(meta),
        "learner": fser.to_state_dict(jax.device_get(learner)),
        "normalizer": {k: np.asarray(v) for k, v in normalizer.items()},
        "loop": {k: np.asarray(v) for k, v in (loop or {}).items()},
    }
    path = directory / f"ckpt_{iteration:08d}.msgpack"
    body = fser.msgpack_serialize(payload)
    header = MAGIC + len(body).to_bytes(8, "little") + hashlib.sha256(body).digest()
    atomic_write_bytes(path, header + body)
    for old in sorted(p for p in directory.iterdir() if _NAME.match(p.name))[:-keep]:
        old.unlink(missing_ok=True)
    return path


def latest_checkpoint(directory: Path) -> Path | None:
    """The newest file named like a checkpoint in ``directory`` (or ``None``), not checked: see
    :func:`scan_checkpoints` for the newest intact one."""
    directory = Path(directory)
    if not directory.is_dir():
        return None
    found = sorted(p for p in directory.iterdir() if _NAME.match(p.name))
    return found[-1] if found else None


def checkpoint_files(directory: Path) -> list[Path]:
    """The files named like checkpoints (``ckpt_<8 digits>.msgpack``) in ``directory``, oldest first."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    return sorted(p for p in directory.iterdir() if _NAME.match(p.name))


def checkpoint_iteration(path: Path) -> int:
    """The iteration in a checkpoint's file name."""
    m = _NAME.match(Path(path).name)
    if m is None:
        raise CheckpointError(f"{path} is not named ckpt_<8 digits>.msgpack", "foreign")
    return int(m.group(1))


def _decode_payload(path: Path, data: bytes) -> Any:
    """The msgpack payload of a checkpoint file's bytes, its integrity checked first (version 2)."""
    if not data:
        raise CheckpointError(f"checkpoint {path} is empty (0 bytes)", "empty")
    head = data[: len(MAGIC)]
    if head == MAGIC:
        if len(data) < _HEADER:
            raise CheckpointError(f"checkpoint {path} is truncated or corrupted: only {len(data)} bytes", "truncated")
        size = int.from_bytes(data[len(MAGIC) : len(MAGIC) + 8], "little")
        digest, body = data[len(MAGIC) + 8 : _HEADER], data[_HEADER:]
        if len(body) < size:
            raise CheckpointError(
                f"checkpoint {path} is truncated or corrupted: it holds {len(body)} of the {size} payload bytes "
                "its header announces",
                "truncated",
            )
        if len(body) != size or hashlib.sha256(body).digest() != digest:
            raise CheckpointError(
                f"checkpoint {path} is corrupted: its SHA-256 checksum does not match its contents "
                "(the file was altered on disk)",
                "corrupted",
            )
    elif len(head) == len(MAGIC) and sum(bin(a ^ b).count("1") for a, b in zip(head, MAGIC, strict=True)) <= 8:
        raise CheckpointError(f"checkpoint {path} is corrupted: its header is damaged", "corrupted")
    elif len(data) > 1 and data[0] == 0x80 and 2 <= data[1] <= 5:  # pickle protocols 2-5
        raise CheckpointError(f"{path} is a Python pickle, not a proxrl checkpoint (proxrl never unpickles)", "foreign")
    else:
        body = data  # version 1: plain msgpack, no checksum
    import flax.serialization as fser  # here, not at the top: proxrl plot and --help read no checkpoint

    try:
        return fser.msgpack_restore(body)
    except Exception as e:  # msgpack raises several types for truncated / garbage input
        kind = "corrupted" if head == MAGIC else "foreign"
        what = "is corrupted" if head == MAGIC else "is not a proxrl checkpoint (or is truncated or corrupted)"
        raise CheckpointError(f"checkpoint {path} {what}: {type(e).__name__}: {e}", kind) from None


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read and check a checkpoint; returns ``{"meta", "learner" (raw state dict), "normalizer", "loop"}``.

    Raises :class:`CheckpointError` (with its ``kind``) for a missing, empty, truncated, corrupted
    or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist", "missing")
    payload = _decode_payload(path, path.read_bytes())
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a proxrl checkpoint", "foreign")
    if payload.get("version") not in (1, VERSION):
        raise CheckpointError(
            f"{path} has checkpoint version {payload.get('version')}, this proxrl reads 1 and {VERSION}"
        )
    try:
        meta = json.loads(payload["meta"])
    except (KeyError, TypeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path} has unreadable metadata ({e})", "corrupted") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path} has unreadable metadata (not a JSON object)", "corrupted")
    for key in ("learner", "normalizer"):
        if not isinstance(payload.get(key), dict):
            raise CheckpointError(f"{path} has no {key!r} section", "corrupted")
    # "loop" (rollout state for exact resume) is absent from checkpoints of proxrl before resume existed
    loop = payload.get("loop") if isinstance(payload.get("loop"), dict) else None
    return {"meta": meta, "learner": payload["learner"], "normalizer": payload["normalizer"], "loop": loop}


@dataclass(frozen=True)
class Skipped:
    """A checkpoint file that :func:`scan_checkpoints` could not use, and why (the one-line error)."""

    path: Path
    reason: str
    kind: str


def scan_checkpoints(
    directory: Path, check: Callable[[Path, dict[str, Any]], None] | None = None, first: bool = True
) -> tuple[list[tuple[Path, dict[str, Any]]], list[Skipped]]:
    """Load the checkpoints of ``directory`` newest first: ``(intact, skipped)``.

    ``intact`` holds ``(path, checkpoint)`` pairs (only the newest when ``first``); ``skipped`` the
    newer files that are empty, truncated, corrupted, not proxrl checkpoints, or whose content is of
    another iteration than their name. ``check(path, checkpoint)`` may raise :class:`CheckpointError`
    to refuse a checkpoint outright (a foreign run's): that error propagates. Nothing is renamed."""
    intact: list[tuple[Path, dict[str, Any]]] = []
    skipped: list[Skipped] = []
    for path in reversed(checkpoint_files(directory)):
        try:
            ck = load_checkpoint(path)
        except CheckpointError as e:
            skipped.append(Skipped(path, str(e), e.kind))
            continue
        if check is not None:
            check(path, ck)  # another run's checkpoint is refused, not skipped
        held = ck["meta"].get("iteration")
        if held != checkpoint_iteration(path):
            reason = f"{path} is named iteration {checkpoint_iteration(path)} but holds iteration {held}"
            skipped.append(Skipped(path, reason, "corrupted"))
            continue
        intact.append((path, ck))
        if first:
            break
    return intact, skipped


def set_aside(path: Path, why: str) -> Path:
    """Rename ``path`` to ``<name>.<why>-<UTC time>`` beside it (never deleting it); returns the new path."""
    path = Path(path)
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    target = path.with_name(f"{path.name}.{why}-{stamp}")
    n = 1
    while target.exists():
        target = path.with_name(f"{path.name}.{why}-{stamp}.{n}")
        n += 1
    os.replace(path, target)
    return target


class CheckpointSchedule:
    """When the training loop writes a checkpoint: every ``every`` iterations (0: never by count),
    whenever ``seconds`` of wall time have passed since the last one (0: never by time), at the last
    iteration, and when a stop was requested (SIGINT/SIGTERM) at any moment of an iteration."""

    def __init__(self, every: int, seconds: float, saved: int = 0, clock: Callable[[], float] = time.monotonic):
        self.every, self.seconds, self.clock = every, seconds, clock
        self.saved = saved
        self._since = clock()

    def due(self, iteration: int, final: bool, stopping: bool, span: int = 1) -> bool:
        """Whether ``iteration`` (1-based, just finished) should be checkpointed now; ``span`` iterations
        ended with it (a compiled call of several), and a multiple of ``every`` among them counts."""
        if iteration == self.saved:
            return False
        by_count = bool(self.every) and iteration // self.every > (iteration - span) // self.every
        by_time = bool(self.seconds) and self.clock() - self._since >= self.seconds
        return final or stopping or by_count or by_time

    def done(self, iteration: int) -> None:
        """Record that ``iteration`` was checkpointed."""
        self.saved, self._since = iteration, self.clock()


def restore_learner(template: Any, state: Any, path: Path | str = "checkpoint") -> Any:
    """Restore a learner state dict into ``template`` (same structure and shapes), or raise."""
    import flax.serialization as fser
    import jax

    try:
        restored = fser.from_state_dict(template, state)
    except (ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"{path} does not match this model/config: {e}") from None
    t_leaves = jax.tree.leaves(template)
    r_leaves = jax.tree.leaves(restored)
    for a, b in zip(t_leaves, r_leaves, strict=True):
        if np.shape(a) != np.shape(b):
            raise CheckpointError(f"{path} has an array of shape {np.shape(b)} where {np.shape(a)} is expected")
    return jax.tree.map(lambda a, b: np.asarray(b, dtype=np.asarray(a).dtype), template, restored)
