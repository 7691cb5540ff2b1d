"""Checkpoints: msgpack (no pickle), written atomically (temporary file, fsync, rename).

A checkpoint is a msgpack map ``{"format", "version", "meta", "learner", "normalizer"}``; the
learner is restored into a template of the right structure with ``flax.serialization``, so a
foreign or corrupted file is rejected with :class:`CheckpointError`, never executed.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import flax.serialization as fser
import jax
import numpy as np

__all__ = ["CheckpointError", "save_checkpoint", "load_checkpoint", "latest_checkpoint", "restore_learner"]

FORMAT = "proxrl-checkpoint"
VERSION = 1
_NAME = re.compile(r"^ckpt_(\d{8})\.msgpack$")


class CheckpointError(ValueError):
    """A checkpoint file is missing, truncated, corrupted, foreign or incompatible."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see either the old file or the complete new one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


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
    atomic_write_bytes(path, fser.msgpack_serialize(payload))
    for old in sorted(p for p in directory.iterdir() if _NAME.match(p.name))[:-keep]:
        old.unlink(missing_ok=True)
    return path


def latest_checkpoint(directory: Path) -> Path | None:
    """The newest complete checkpoint in ``directory`` (or ``None``)."""
    directory = Path(directory)
    if not directory.is_dir():
        return None
    found = sorted(p for p in directory.iterdir() if _NAME.match(p.name))
    return found[-1] if found else None


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read and check a checkpoint; returns ``{"meta", "learner" (raw state dict), "normalizer"}``."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        payload = fser.msgpack_restore(path.read_bytes())
    except Exception as e:  # msgpack raises several types for truncated / garbage input
        raise CheckpointError(f"checkpoint {path} is truncated or corrupted ({type(e).__name__}: {e})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a proxrl checkpoint")
    if payload.get("version") != VERSION:
        raise CheckpointError(f"{path} has checkpoint version {payload.get('version')}, this proxrl reads {VERSION}")
    try:
        meta = json.loads(payload["meta"])
    except (KeyError, TypeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path} has unreadable metadata ({e})") from None
    for key in ("learner", "normalizer"):
        if not isinstance(payload.get(key), dict):
            raise CheckpointError(f"{path} has no {key!r} section")
    # "loop" (rollout state for exact resume) is absent from checkpoints of proxrl before resume existed
    loop = payload.get("loop") if isinstance(payload.get("loop"), dict) else None
    return {"meta": meta, "learner": payload["learner"], "normalizer": payload["normalizer"], "loop": loop}


def restore_learner(template: Any, state: Any, path: Path | str = "checkpoint") -> Any:
    """Restore a learner state dict into ``template`` (same structure and shapes), or raise."""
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
