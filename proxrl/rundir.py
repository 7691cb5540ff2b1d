"""A run directory's identity and the choice of the checkpoint a resume starts from.

``config.json`` is written once, when a run is created, with a fresh ``run_id``; every checkpoint
of the run carries the same id in its metadata. Resume:

- refuses a checkpoint of another run (a different ``run_id``), naming both runs;
- falls back from an empty, truncated, corrupted or unreadable newer file to the newest intact
  checkpoint, says which one it uses and which it skipped (and why), and renames the skipped
  files aside (``<name>.corrupt-<time>``), never deleting them;
- with an explicit checkpoint (``proxrl resume RUN_DIR --checkpoint PATH``) uses that one, and
  renames the newer checkpoints of the run aside (``<name>.superseded-<time>``);
- refuses a run directory without ``config.json`` unless a checkpoint is named explicitly (then
  ``config.json`` is rewritten from it), and otherwise says what the directory holds and how to
  start again;
- starts a run that has ``config.json`` but no checkpoint file at all over from iteration 0
  (:func:`starts_over`, :func:`start_over`);
- rewrites the checkpointed iteration's own metrics row from the checkpoint when it is torn or lost
  (:func:`truncate_metrics`).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import os
import uuid
import warnings
from pathlib import Path
from typing import Any

from proxrl.checkpoint import (
    CheckpointError,
    Skipped,
    atomic_write_bytes,
    checkpoint_files,
    checkpoint_iteration,
    latest_checkpoint,
    load_checkpoint,
    scan_checkpoints,
    set_aside,
)
from proxrl.config import ConfigError, TrainConfig, from_dict
from proxrl.logger import metric_key

__all__ = [
    "CONFIG_FILE",
    "CheckpointFallback",
    "new_run_id",
    "read_run_config",
    "run_id_of",
    "choose_checkpoints",
    "describe_run_dir",
    "GROUP_FILE",
    "check_spaces_match",
    "check_creatable",
    "check_run_dir",
    "holds_run",
    "resume_checkpoints",
    "resume_config",
    "seed_configs",
    "start_over",
    "starts_over",
    "checkpoint_times",
    "truncate_metrics",
]

CONFIG_FILE = "config.json"

_META_KEYS = ("config", "versions", "machine", "obs_space", "act_space", "run_id")


class CheckpointFallback(UserWarning):
    """Resume skipped newer checkpoint files (they were renamed aside) and used an older intact one."""


def new_run_id() -> str:
    """A fresh run id (32 hex digits)."""
    return uuid.uuid4().hex


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path} is unreadable ({e}); restore it from a copy of the run", "corrupted") from None
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
        raise CheckpointError(f"{path} holds no run config; restore it from a copy of the run", "corrupted")
    return data


def run_id_of(run_dir: Path) -> str | None:
    """The run id in ``run_dir/config.json`` (``None`` for runs of a proxrl without run ids)."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.exists():
        return None
    rid = _read_json(path).get("run_id")
    return rid if isinstance(rid, str) else None


def read_run_config(run_dir: Path, explicit: Path | None = None) -> dict[str, Any]:
    """The config dict of the run in ``run_dir`` (from ``config.json``).

    Without ``config.json``, an explicit checkpoint supplies it (and ``config.json`` is rewritten from
    that checkpoint's metadata); else :class:`CheckpointError` says what the directory holds."""
    run_dir = Path(run_dir)
    path = run_dir / CONFIG_FILE
    if path.exists():
        return _read_json(path)["config"]
    if explicit is not None:
        meta = load_checkpoint(explicit)["meta"]
        if not isinstance(meta.get("config"), dict):
            raise CheckpointError(f"{explicit} holds no run config; it cannot recreate {path}", "corrupted")
        run_dir.mkdir(parents=True, exist_ok=True)
        saved = {k: meta[k] for k in _META_KEYS if k in meta}
        atomic_write_bytes(path, (json.dumps(saved, indent=2) + "\n").encode())
        warnings.warn(f"{path} was missing; rewritten from {explicit}", CheckpointFallback, stacklevel=3)
        return meta["config"]
    if not run_dir.is_dir():
        raise CheckpointError(f"{run_dir} does not exist; start a run there with `proxrl train --run-dir DIR`", "none")
    intact, _ = scan_checkpoints(run_dir / "checkpoints")
    if intact:
        raise CheckpointError(
            f"{path} is missing (it names the run: its config and run id); restore it, or resume from a "
            f"checkpoint you trust with --checkpoint {intact[0][0]} (config.json is then rewritten from it)",
            "none",
        )
    raise CheckpointError(describe_run_dir(run_dir, "there is nothing to resume"), "none")


def _env_of(meta: dict[str, Any]) -> str:
    cfg = meta.get("config")
    return str(cfg.get("env")) if isinstance(cfg, dict) else "unknown env"


def _refuse_foreign(run_dir: Path, run_id: str | None, env: str) -> Any:
    def check(path: Path, ck: dict[str, Any]) -> None:
        theirs = ck["meta"].get("run_id")
        if run_id is not None and theirs != run_id:
            raise CheckpointError(
                f"{path} belongs to run {theirs or '(none: an older proxrl)'} ({_env_of(ck['meta'])}), not to the "
                f"run of {Path(run_dir) / CONFIG_FILE}, run {run_id} ({env}); move that file out of the run "
                "directory (resume never uses another run's checkpoint)",
                "foreign",
            )

    return check


def _metrics_rows(path: Path) -> int:
    try:
        with open(path, newline="") as fh:
            return sum(1 for _ in csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error):
        return 0


def describe_run_dir(run_dir: Path, why: str, skipped: list[Skipped] | None = None, every: str = "") -> str:
    """One line: ``why``, what ``run_dir`` holds, and how to start again."""
    run_dir = Path(run_dir)
    held = []
    cfg_path = run_dir / CONFIG_FILE
    if cfg_path.exists():
        try:
            cfg = _read_json(cfg_path)["config"]
            held.append(f"config.json ({cfg.get('env')}, {cfg.get('algo')})")
        except CheckpointError:
            held.append("an unreadable config.json")
    else:
        held.append("no config.json")
    metrics = run_dir / "metrics.csv"
    held.append(f"metrics.csv with {_metrics_rows(metrics)} row(s)" if metrics.exists() else "no metrics.csv")
    if skipped:
        held.append("unusable checkpoints: " + "; ".join(f"{s.path.name} ({_short(s)})" for s in skipped))
    else:
        held.append("no checkpoint")
    aside = sorted(p.name for p in (run_dir / "checkpoints").glob("ckpt_*.msgpack.*")) if run_dir.is_dir() else []
    if aside:
        held.append(f"files set aside earlier: {', '.join(aside)}")
    when = f" (checkpoints are written {every})" if every else ""
    return (
        f"no checkpoint to resume in {run_dir}: {why}{when}. It holds {', '.join(held)}. "
        f"Start the run again with the same `proxrl train` command and a new --run-dir (or move {run_dir} aside)"
    )


def choose_checkpoints(run_dirs: list[Path], explicit: Path | str | None = None, every: str = "") -> list[Path]:
    """The checkpoint each run of ``run_dirs`` resumes from (one run, or the seeds of a group).

    One run: its newest intact checkpoint, or ``explicit``. A group: each seed's checkpoint of the
    latest iteration every seed has intact. Skipped (damaged) files newer than the one chosen are
    renamed aside and named in one :class:`CheckpointFallback` warning; another run's checkpoint is
    refused (:class:`CheckpointError`, kind ``"foreign"``). ``every`` says when checkpoints are written,
    for the message of a directory with none."""
    run_dirs = [Path(d) for d in run_dirs]
    ids = [run_id_of(d) for d in run_dirs]
    envs = [_env_of(_read_json(d / CONFIG_FILE)) if (d / CONFIG_FILE).exists() else "unknown env" for d in run_dirs]
    checks = [_refuse_foreign(d, i, e) for d, i, e in zip(run_dirs, ids, envs, strict=True)]
    if explicit is not None:
        if len(run_dirs) != 1:
            raise CheckpointError(
                "--checkpoint picks one run's checkpoint; a group of seeds resumes from the latest iteration all "
                "its seeds have (resume a seed's own directory to pick one)",
                "none",
            )
        return [_use_explicit(run_dirs[0], Path(explicit), checks[0])]
    if len(run_dirs) == 1:
        d = run_dirs[0]
        intact, skipped = scan_checkpoints(d / "checkpoints", checks[0])
        if not intact:
            why = "no checkpoint is intact" if skipped else "the run stopped before its first checkpoint"
            raise CheckpointError(describe_run_dir(d, why, skipped, every), "none")
        chosen = intact[0][0]
        _set_aside_and_warn(chosen, skipped)
        return [chosen]
    scans = [scan_checkpoints(d / "checkpoints", c, first=False) for d, c in zip(run_dirs, checks, strict=True)]
    sets = [{checkpoint_iteration(p) for p, _ in intact} for intact, _ in scans]
    common = set.intersection(*sets)
    if not common:
        raise CheckpointError(
            f"the seeds in {run_dirs[0].parent} have no intact checkpoint iteration in common"
            + "".join(f"; skipped {s.path} ({s.reason})" for _, sk in scans for s in sk),
            "none",
        )
    it = max(common)
    chosen = [d / "checkpoints" / f"ckpt_{it:08d}.msgpack" for d in run_dirs]
    for path, (_, skipped) in zip(chosen, scans, strict=True):
        _set_aside_and_warn(path, [s for s in skipped if checkpoint_iteration(s.path) > it])
    return chosen


def _short(s: Skipped) -> str:
    return s.reason.replace(f"checkpoint {s.path} ", "").replace(f"{s.path} ", "")


def _set_aside_and_warn(chosen: Path, skipped: list[Skipped]) -> None:
    if not skipped:
        return
    parts = [f"{s.path.name} ({_short(s)}), renamed to {set_aside(s.path, 'corrupt').name}" for s in skipped]
    warnings.warn(
        f"resuming from {chosen} (iteration {checkpoint_iteration(chosen)}), the newest intact checkpoint; "
        f"skipped {'; '.join(parts)}",
        CheckpointFallback,
        stacklevel=4,
    )


def _use_explicit(run_dir: Path, path: Path, check: Any) -> Path:
    ck = load_checkpoint(path)  # a damaged explicit checkpoint is an error, not a fallback
    check(path, ck)
    directory = run_dir / "checkpoints"
    try:
        iteration = int(ck["meta"]["iteration"])
    except (KeyError, TypeError, ValueError):
        raise CheckpointError(f"{path} records no iteration", "corrupted") from None
    newer = [p for p in checkpoint_files(directory) if checkpoint_iteration(p) > iteration]
    if newer:
        moved = [f"{p.name} -> {set_aside(p, 'superseded').name}" for p in newer]
        warnings.warn(
            f"resuming from {path} (iteration {iteration}) as asked; the newer checkpoints were renamed aside: "
            + ", ".join(moved),
            CheckpointFallback,
            stacklevel=4,
        )
    return path


# --- the layout of a run or of a group of seeds (``run_dir/seed<s>``) and what resume reads from it

GROUP_FILE = "group.json"


def seed_configs(cfg: TrainConfig) -> list[TrainConfig]:
    """The single-seed run of each seed of ``cfg`` (``cfg`` itself when ``num_seeds`` is 1): seed
    ``cfg.seed + i`` writes to ``run_dir/seed<seed>``."""
    if cfg.num_seeds == 1:
        return [cfg]
    out = []
    for i in range(cfg.num_seeds):
        seed = cfg.seed + i
        run_dir = str(Path(cfg.run_dir) / f"seed{seed}") if cfg.run_dir else None
        out.append(dataclasses.replace(cfg, seed=seed, num_seeds=1, run_dir=run_dir))
    return out


def check_run_dir(cfg: TrainConfig, resume: bool) -> None:
    """ConfigError unless ``cfg.run_dir`` fits: resume needs one; a new run needs one that can be created
    (:func:`check_creatable`) and holds no run."""
    run_dir = Path(cfg.run_dir) if cfg.run_dir else None
    if resume and run_dir is None:
        raise ConfigError("run_dir", None, "resume needs the run directory of the run to continue")
    if resume or run_dir is None:
        return
    check_creatable(run_dir)
    if holds_run(run_dir):
        raise ConfigError(
            "run_dir",
            str(run_dir),
            "already holds a run; continue it with `proxrl resume DIR` or choose a new directory",
        )


def check_creatable(run_dir: Path, field: str = "run_dir", flag: str = "--run-dir") -> None:
    """ConfigError naming ``run_dir`` and the reason unless it is a writable directory or can be created:
    it is a file, a folder above it is a file, or the system refuses (a read-only or virtual file system
    such as /proc, no permission). Tried by creating it; the folders made are removed again. ``field`` and
    ``flag`` name the setting in the message (``out`` / ``--out`` for a sweep's or a reproduction's folder)."""
    run_dir = Path(run_dir)
    if run_dir.is_dir():
        if not os.access(run_dir, os.W_OK | os.X_OK):
            raise ConfigError(field, str(run_dir), "is a directory this user cannot write to")
        return
    if run_dir.exists():
        raise ConfigError(field, str(run_dir), f"is a file, not a directory; choose another {flag}")
    missing = [d for d in (run_dir, *run_dir.parents) if not d.exists()]
    try:
        run_dir.mkdir(parents=True)
    except OSError as e:
        raise ConfigError(field, str(run_dir), _why_not_created(run_dir, e)) from None
    for d in missing:  # innermost first; one that another process filled meanwhile stays
        with contextlib.suppress(OSError):
            d.rmdir()


def _why_not_created(run_dir: Path, error: OSError) -> str:
    """Why ``run_dir`` could not be created, from the OSError of its mkdir."""
    blocking = next((d for d in run_dir.parents if d.exists() and not d.is_dir()), None)
    if blocking is not None:
        return f"cannot be created: {blocking} is a file, not a directory"
    return f"cannot be created: mkdir {error.filename or run_dir} failed ({error.strerror or error})"


def holds_run(run_dir: Path) -> bool:
    if (run_dir / GROUP_FILE).exists():
        return True
    metrics = run_dir / "metrics.csv"
    return latest_checkpoint(run_dir / "checkpoints") is not None or (metrics.exists() and metrics.stat().st_size > 0)


def resume_checkpoints(members: list[TrainConfig], explicit: Path | str | None = None) -> list[Path]:
    """One run's newest intact checkpoint (or ``explicit``); for a group, each seed's checkpoint of the
    latest iteration every seed has intact (:func:`proxrl.rundir.choose_checkpoints`)."""
    every = checkpoint_times(members[0])
    return choose_checkpoints([Path(m.run_dir) for m in members], explicit, every)


def checkpoint_times(cfg: TrainConfig) -> str:
    """When ``cfg``'s checkpoints are written, in words: 'every 50 iterations and every 120 s'."""
    n = cfg.checkpoint_every
    every = f"every {n} iteration{'s' if n > 1 else ''}" if n else "at the end"
    if cfg.checkpoint_seconds:
        every += f" and every {cfg.checkpoint_seconds:g} s"
    return every


def resume_config(run_dir: Path | str, checkpoint: Path | str | None = None) -> TrainConfig:
    """The config of the run (or group of seeds) in ``run_dir`` that a resume continues, with ``run_dir``
    set; ``checkpoint`` names one checkpoint file of a single run."""
    if not str(run_dir):
        raise ConfigError("run_dir", str(run_dir), "must name the run directory to resume")
    group = Path(run_dir) / GROUP_FILE
    if group.exists():
        if checkpoint is not None:
            raise ConfigError("checkpoint", str(checkpoint), "applies to one run; a group of seeds resumes together")
        cfg = from_dict(json.loads(group.read_text())["config"])
    else:
        cfg = from_dict(read_run_config(Path(run_dir), Path(checkpoint) if checkpoint is not None else None))
    return dataclasses.replace(cfg, run_dir=str(run_dir))


def check_spaces_match(path: Path, saved: dict[str, Any], now: dict[str, Any]) -> None:
    if (saved["obs_space"], saved["act_space"]) != (now["obs_space"], now["act_space"]):
        raise CheckpointError(
            f"{path} was written for observation space {saved['obs_space']} and action space {saved['act_space']}, "
            f"but the environment has {now['obs_space']} and {now['act_space']}"
        )


def _read_metrics(path: Path) -> tuple[list[str] | None, list[dict[str, Any]], bool]:
    """``metrics.csv``'s header, its rows, and whether its last line is cut (no line end: a kill mid-write)."""
    text = ""
    if path.exists():
        with open(path, newline="") as fh:
            text = fh.read()
    header = next(csv.reader(io.StringIO(text)), None)
    rows = list(csv.DictReader(io.StringIO(text)))
    return header, rows, bool(rows) and not text.endswith("\n")


def truncate_metrics(path: Path, iteration: int, checkpointed: dict[str, str] | None = None) -> list[dict[str, float]]:
    """Drop the rows of ``metrics.csv`` after ``iteration`` (written after the checkpoint resumed from) and
    any row torn by a kill mid-write; return the rest.

    ``checkpointed`` is the row of ``iteration`` itself as the checkpoint holds it (its cells): when
    that row is torn or missing (a power loss), it is rewritten from the checkpoint."""
    if not path.exists():
        return []
    header, rows, cut = _read_metrics(path)
    # a row torn by a kill mid-write has missing fields (None) or lacks its line end
    complete = [r for r in rows[: len(rows) - cut] if None not in r.values() and None not in r and r.get("iteration")]
    kept = [r for r in complete if int(r["iteration"]) <= iteration]
    notes = []
    if len(complete) > len(kept):
        after = len(complete) - len(kept)
        notes.append(f"dropped {after} row(s) written after the checkpoint of iteration {iteration}")
    if len(rows) > len(complete):
        notes.append(f"dropped {len(rows) - len(complete)} row(s) torn by a kill mid-write")
    own = str(iteration)
    if checkpointed and checkpointed.get("iteration") == own and own not in {r["iteration"] for r in kept}:
        header = header or list(checkpointed)
        kept.append({c: checkpointed.get(c, "") for c in header})
        notes.append(f"rewrote the row of iteration {iteration} from its checkpoint")
    if notes:
        warnings.warn(f"{path}: " + "; ".join(notes), stacklevel=3)
    if header is not None:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(header)
        for r in kept:
            w.writerow([r[c] for c in header])
        atomic_write_bytes(path, buf.getvalue().encode())
    return [{metric_key(k): float(v) for k, v in r.items() if v != ""} for r in kept]


def starts_over(members: list[TrainConfig], explicit: Path | str | None = None) -> bool:
    """Whether resuming ``members`` (one run, or the seeds of a group) starts the run over from iteration 0:
    its ``config.json`` is there but no checkpoint was ever written (the run stopped before its first one:
    no file named like a checkpoint in ``checkpoints/``, not even a damaged one)."""
    if explicit is not None:
        return False
    dirs = [Path(m.run_dir) for m in members if m.run_dir]
    return len(dirs) == len(members) and all(
        (d / CONFIG_FILE).exists() and not checkpoint_files(d / "checkpoints") for d in dirs
    )


def start_over(run_dir: Path, every: str) -> None:
    """Prepare ``run_dir`` (see :func:`starts_over`) to train again from iteration 0: its ``metrics.csv`` is
    renamed aside (``metrics.csv.replaced-<time>``), ``config.json`` and its run id are kept; says so."""
    metrics = Path(run_dir) / "metrics.csv"
    aside = ""
    if metrics.exists():
        rows = _metrics_rows(metrics)
        aside = f"; its metrics.csv ({rows} row(s)) was renamed to {set_aside(metrics, 'replaced').name}"
    warnings.warn(
        f"{run_dir} has no checkpoint (the run stopped before its first one; checkpoints are written {every}): "
        f"starting it over from iteration 0 with its config.json{aside}",
        stacklevel=4,
    )
