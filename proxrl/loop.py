"""The training loop, the one for every rollout source.

:func:`run_loop` alternates ``source.run`` (one call: ``count`` iterations of rollout + update) with
everything around it: one metrics row per iteration and seed (:func:`proxrl.rows.iteration_row`), the
loss check, ``metrics.csv``/TensorBoard, checkpoints on their schedule, exact resume, the progress
display, the callback and a clean stop on SIGINT/SIGTERM. Two sources exist:

* :class:`proxrl.train.HostRollouts`: a Gymnasium vector env stepped on the host, one jitted policy
  call per vector step, one jitted update per iteration (one iteration per call);
* :class:`proxrl.ondevice.DeviceRollouts`: a JAX env, the rollout and the update in one compiled
  ``lax.scan`` of ``iterations_per_call`` iterations.

A source is anything with the attributes and methods of :class:`RolloutSource`.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sys
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from proxrl import __version__
from proxrl.checkpoint import (
    CheckpointError,
    CheckpointSchedule,
    atomic_write_bytes,
    is_storage_error,
    load_checkpoint,
    remove_stale_temp_files,
    restore_learner,
    save_checkpoint,
    storage_error,
)
from proxrl.config import TrainConfig, to_dict
from proxrl.errors import StopNow
from proxrl.logger import RunLogger
from proxrl.progress import Progress
from proxrl.provenance import machine
from proxrl.result import DeviceTiming, Result
from proxrl.rows import check_update, iteration_row
from proxrl.rundir import (
    GROUP_FILE,
    check_spaces_match,
    checkpoint_times,
    new_run_id,
    resume_checkpoints,
    run_id_of,
    start_over,
    starts_over,
    truncate_metrics,
)

HINT = "; the last checkpoint on disk is the last good state"

__all__ = ["Iteration", "RolloutSource", "StopNow", "StopOnSignal", "run_loop", "stack", "unstack"]


@dataclass
class Iteration:
    """What one iteration of a source produced: the update's metrics (arrays with a leading seed axis
    when several seeds train together), per seed the episodes that ended in its rollout as
    ``(mean return, mean length, count)`` (NaN means when none did), the returns the progress display
    averages, and the env steps of each seed after it."""

    metrics: dict[str, Any]
    episodes: list[tuple[float, float, int]]
    returns: list[float]
    global_step: int


class RolloutSource(Protocol):
    """Where the rollouts come from (the envs, their normalisers and the rollout state)."""

    name: str  # "host" or "device": a checkpoint resumes with the source that wrote it
    iterations_per_call: int
    global_step: int  # env steps of each seed so far

    def run(self, learner: Any, first: int, count: int) -> tuple[Any, list[Iteration]]:
        """Iterations ``first .. first + count - 1`` (0-based): rollout and update each."""
        ...

    def checkpoint_state(self, s: int) -> dict[str, Any]:
        """Seed ``s``'s ``{"normalizer": state dict, "loop": arrays, "meta": JSON extras}`` for a checkpoint."""
        ...

    def load_checkpoints(self, checkpoints: list[dict[str, Any]]) -> bool:
        """Restore the normalisers and rollout state from each seed's loaded checkpoint; False when the
        envs' own state was not captured (they then stay reset: not bit-identical)."""
        ...

    def normalizer(self, s: int) -> Any:
        """Seed ``s``'s observation/reward normaliser as a :class:`proxrl.envs.Normalizer`."""
        ...

    def timing(self) -> DeviceTiming | None:
        """How the compiled calls spent their time (on-device sources), else None."""
        ...


class StopOnSignal:
    """SIGINT/SIGTERM ask the run to stop after the iteration in progress, with a checkpoint of it; a
    second one stops it at once, keeping the last checkpoint.

    The first signal sets ``requested`` (the loop checks it after each call); the second raises
    :class:`StopNow` in the main thread. A watcher thread sees every signal the moment it arrives
    (``signal.set_wakeup_fd``), even while the main thread is inside a long compiled call that runs no
    Python handler (an update of 100000 epochs): it says on stderr what the signal does, and when the
    main thread has not left the ``with`` block ``grace`` seconds after the second signal, it ends the
    process with exit status 130 (``exit``, :func:`os._exit`: like a SIGKILL, which checkpoints,
    ``metrics.csv`` and TensorBoard survive). The loop says what it is doing, what is kept and whether a
    stop writes a checkpoint through ``doing``, ``kept`` and ``saving``."""

    def __init__(self, grace: float = 1.0, exit: Callable[[int], Any] = os._exit) -> None:
        self.requested = False
        self.doing = "the start-up and the first iteration"
        self.kept = "no checkpoint has been written yet"
        self.saving = True  # whether the stop writes a checkpoint (not without a run directory)
        self.grace, self._exit = grace, exit
        self._old: dict[int, Any] = {}
        self._signals = 0
        self._left = threading.Event()
        self._pipe: tuple[int, int] | None = None
        self._old_fd = -1
        self._watcher: threading.Thread | None = None

    def _handler(self, signum: int, frame: Any) -> None:
        self._signals += 1
        self.requested = True
        if self._signals >= 2:
            raise StopNow(
                f"second {signal.Signals(signum).name}: stopped at once, without finishing {self.doing}; {self.kept}"
            )

    def _say(self, text: str) -> None:
        with contextlib.suppress(OSError):
            os.write(2, f"proxrl: {text}\n".encode())

    def _watch(self, fd: int) -> None:
        """The watcher thread: one byte per signal arrives on ``fd`` (0 when the block is left)."""
        seen = 0
        while True:
            data = os.read(fd, 64)
            if not data:
                return
            for signum in data:
                if signum == 0:
                    return
                if signum not in (signal.SIGINT, signal.SIGTERM):
                    continue
                seen += 1
                name = signal.Signals(signum).name
                if seen == 1:
                    then = ", then a checkpoint" if self.saving else ""
                    self._say(f"{name}: finishing {self.doing}{then}; {name} again stops at once ({self.kept})")
                elif seen == 2:
                    self._say(f"second {name}: stopping at once, without finishing {self.doing} ({self.kept})")
                    if not self._left.wait(self.grace):
                        late = f"not stopped {self.grace:g} s later (inside a compiled call?)"
                        self._say(f"{late}: exiting now (status 130)")
                        self._exit(130)
                    return

    def __enter__(self) -> StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
            self._start_watcher()
        return self

    def _start_watcher(self) -> None:
        """The pipe the signals are written to and the thread that reads it (none where the platform
        cannot: then a second signal acts only when the main thread runs Python)."""
        r, w = os.pipe()
        try:
            os.set_blocking(w, False)
            self._old_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        except (OSError, ValueError):  # e.g. Windows wants a socket
            os.close(r)
            os.close(w)
            return
        self._pipe = (r, w)
        self._watcher = threading.Thread(target=self._watch, args=(r,), name="proxrl-signals", daemon=True)
        self._watcher.start()

    def __exit__(self, *exc: Any) -> None:
        self._left.set()
        for sig, old in self._old.items():
            signal.signal(sig, old)
        if self._pipe is not None:
            signal.set_wakeup_fd(self._old_fd)
            r, w = self._pipe
            with contextlib.suppress(OSError):
                os.write(w, b"\0")
            if self._watcher is not None:
                self._watcher.join(timeout=5)
            os.close(w)
            os.close(r)


def stack(trees: list[Any]) -> Any:
    """One pytree with a leading seed axis (the tree itself for one seed)."""
    return trees[0] if len(trees) == 1 else jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def unstack(tree: Any, s: int, num_seeds: int) -> Any:
    """Seed ``s``'s slice of a :func:`stack`-ed pytree."""
    return tree if num_seeds == 1 else jax.tree.map(lambda x: x[s], tree)


RESUME_WITH = {"host": "`proxrl resume DIR` (proxrl.train.resume)", "device": "proxrl.ondevice.resume_on_device"}


def check_source(path: Path, meta: dict[str, Any], name: str) -> None:
    """CheckpointError when the checkpoint at ``path`` was written by another rollout source."""
    wrote = meta.get("rollout_source", "host")  # checkpoints of proxrl <= 0.2 are the host loop's
    if wrote != name:
        raise CheckpointError(
            f"{path} was written by the {wrote} training loop, not the {name} one: resume it with {RESUME_WITH[wrote]}"
        )


VERSIONED = ("jax", "jaxlib", "flax", "optax", "gymnasium", "mujoco", "numpy")
"""The packages whose releases a run's numbers depend on (pyproject pins the minor releases of all but NumPy)."""


def versions() -> dict[str, str]:
    """proxrl's version and those of :data:`VERSIONED`, as installed ("not installed" when missing), for the
    run's ``config.json`` and checkpoints: bit-for-bit reproduction needs the same releases."""
    from importlib import metadata

    out = {"proxrl": __version__}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def run_loop(
    cfg: TrainConfig,
    members: list[TrainConfig],
    model: Any,
    templates: list[Any],
    source: RolloutSource,
    spaces: dict[str, str],
    callback: Callable[[int, dict[str, float]], None] | None,
    resume: bool,
    stop: StopOnSignal,
    explicit: Path | str | None = None,
) -> Result:
    """Train ``members`` (one config per seed, :func:`proxrl.rundir.seed_configs`) from the learner
    states ``templates`` with the rollouts of ``source``; returns the :class:`Result` (one per seed in
    ``members`` of the result when there are several).

    A run directory that cannot be written (a full disk, a read-only one) raises
    :class:`proxrl.checkpoint.StorageError`, saying what was kept; a second signal raises
    :class:`StopNow` (see :class:`StopOnSignal`)."""
    dirs = [Path(m.run_dir) for m in members if m.run_dir] + ([Path(cfg.run_dir)] if cfg.run_dir else [])
    try:
        return _run_loop(cfg, members, model, templates, source, spaces, callback, resume, stop, explicit)
    except OSError as e:
        if not is_storage_error(e, dirs):
            raise
        where = [d for d in dirs[:-1] if is_storage_error(e, [d])] or dirs
        raise storage_error(e, where[0]) from e


def remove_stale_temps(run_dirs: list[Path]) -> None:
    """Remove the temporary files that killed processes left in ``run_dirs`` (and their checkpoints/),
    with one warning naming them (:func:`proxrl.checkpoint.remove_stale_temp_files`)."""
    removed = [p for d in run_dirs for sub in (d, d / "checkpoints") for p in remove_stale_temp_files(sub)]
    if removed:
        warnings.warn(
            f"removed {len(removed)} temporary file(s) left by a killed process: " + ", ".join(map(str, removed)),
            stacklevel=4,
        )


def close_loggers(loggers: list[RunLogger], quiet: bool) -> None:
    """Close every logger; with ``quiet`` (the loop is already failing: a full disk, a signal) a logger's
    own error on closing is dropped, so that the first error is the one reported."""
    for lg in loggers:
        try:
            lg.close()
        except OSError:
            if not quiet:
                raise


def kept_note(run_dir: Path | None, iteration: int) -> str:
    """What a run stopped now leaves on disk, in words, for the messages of :class:`StopOnSignal`."""
    if run_dir is None:
        return "nothing is saved: the run has no run directory"
    if iteration == 0:
        return f"no checkpoint has been written yet: `proxrl resume {run_dir}` would start it over"
    return f"the checkpoint of iteration {iteration} is kept: `proxrl resume {run_dir}`"


def _run_loop(
    cfg: TrainConfig,
    members: list[TrainConfig],
    model: Any,
    templates: list[Any],
    source: RolloutSource,
    spaces: dict[str, str],
    callback: Callable[[int, dict[str, float]], None] | None,
    resume: bool,
    stop: StopOnSignal,
    explicit: Path | str | None = None,
) -> Result:
    S = len(members)
    learner = stack(templates)
    run_dirs = [Path(m.run_dir) if m.run_dir else None for m in members]
    vers, cpu = versions(), machine()
    run_ids = [run_id_of(d) if resume else new_run_id() for d in run_dirs] if run_dirs[0] else [None] * S
    metas = [
        {"config": to_dict(m), "versions": vers, "machine": cpu} | spaces | {"run_id": i}
        for m, i in zip(members, run_ids, strict=True)
    ]
    recent: deque[float] = deque(maxlen=20)
    histories: list[list[dict[str, float]]] = [[] for _ in members]
    start_iteration, elapsed_before = 0, 0.0
    note_dir = Path(cfg.run_dir) if cfg.run_dir else None
    if run_dirs[0] is not None:
        remove_stale_temps([d for d in run_dirs if d is not None] + ([note_dir] if S > 1 and note_dir else []))

    fresh = resume and starts_over(members, explicit)
    if fresh:
        for d in run_dirs:
            start_over(d, checkpoint_times(cfg))
    elif resume:
        paths = resume_checkpoints(members, explicit)
        cks = [load_checkpoint(p) for p in paths]
        learners = []
        for s, (path, ck) in enumerate(zip(paths, cks, strict=True)):
            check_source(path, ck["meta"], source.name)
            check_spaces_match(path, ck["meta"], metas[s])
            if ck["loop"] is None:
                raise CheckpointError(f"{path} holds no rollout state (written by an older proxrl); it cannot resume")
            learners.append(restore_learner(templates[s], ck["learner"], path))
        learner = stack(learners)
        start_iteration, elapsed_before = int(cks[0]["loop"]["iteration"]), float(cks[0]["loop"]["elapsed"])
        if not source.load_checkpoints(cks):
            warnings.warn(
                f"the state of {cfg.env} could not be captured: resumed training starts from reset environments "
                "and will not be bit-identical to an uninterrupted run",
                stacklevel=5,
            )
        histories = [
            truncate_metrics(d / "metrics.csv", start_iteration, ck["meta"].get("metrics_row"))
            for d, ck in zip(run_dirs, cks, strict=True)
        ]
    loggers: list[RunLogger] = []
    if run_dirs[0] is not None:
        if S > 1:
            Path(cfg.run_dir).mkdir(parents=True, exist_ok=True)
            group = {"config": to_dict(cfg), "seeds": [m.seed for m in members], "versions": vers, "machine": cpu}
            atomic_write_bytes(Path(cfg.run_dir) / GROUP_FILE, (json.dumps(group, indent=2) + "\n").encode())
        for d, meta in zip(run_dirs, metas, strict=True):
            d.mkdir(parents=True, exist_ok=True)
            if not resume:
                atomic_write_bytes(d / "config.json", (json.dumps(meta, indent=2) + "\n").encode())
            purge = source.global_step + 1 if resume else None
            loggers.append(RunLogger(d, cfg.tensorboard, purge_step=purge))

    def checkpoint(iteration: int) -> None:
        for lg in loggers:  # the rows up to this checkpoint are on disk before it is
            lg.sync()
        for s, (m, meta) in enumerate(zip(members, metas, strict=True)):
            state = source.checkpoint_state(s)
            loop = state["loop"] | {"iteration": iteration, "elapsed": time.perf_counter() - start}
            save_checkpoint(
                run_dirs[s] / "checkpoints",
                iteration,
                unstack(learner, s, S),
                state["normalizer"],
                meta
                | {"global_step": source.global_step, "iteration": iteration, "rollout_source": source.name}
                | {"metrics_row": loggers[s].last_row}
                | state["meta"],
                m.keep_checkpoints,
                loop,
            )
        stop.kept = kept_note(note_dir, iteration)

    def maybe_checkpoint(iteration: int, span: int, last: bool) -> None:
        if loggers and schedule.due(iteration, last, stop.requested, span):
            checkpoint(iteration)
            schedule.done(iteration)

    start = time.perf_counter() - elapsed_before
    schedule = CheckpointSchedule(cfg.checkpoint_every, cfg.checkpoint_seconds, start_iteration)
    stop.kept, stop.saving = kept_note(note_dir if loggers else None, start_iteration), bool(loggers)
    # the bar's total is the steps the iterations make (total_steps rounded down to whole batches)
    progress = Progress(cfg.num_iterations * cfg.batch_size, cfg.progress, source.global_step, seeds=S)
    interrupted = False
    n_iter, K = cfg.num_iterations, source.iterations_per_call
    try:
        for first in range(start_iteration, n_iter, K):
            count = min(K, n_iter - first)
            stop.doing = f"iteration {first + 1}" if count == 1 else f"iterations {first + 1}-{first + count}"
            learner, outs = source.run(learner, first, count)
            elapsed = time.perf_counter() - start
            end = first + count
            stop.doing = f"the end of iteration {end}"  # its rows, checkpoint, progress line and callback
            last = end == n_iter
            rows = []
            for j, out in enumerate(outs):
                it = first + j
                for s in range(S):
                    m = {k: float(v if S == 1 else v[s]) for k, v in out.metrics.items()}
                    where = f" (seed {members[s].seed})" if S > 1 else ""
                    check_update(m, it + 1, cfg.nonfinite, where, HINT)
                    row = iteration_row(it + 1, m, *out.episodes[s], source.global_step, elapsed)
                    histories[s].append({"global_step": out.global_step} | row)
                    if loggers:
                        loggers[s].log(out.global_step, row)
                    rows.append((it, row if S == 1 else row | {"seed": members[s].seed}))
                recent.extend(out.returns)
            maybe_checkpoint(end, count, last)
            progress.update(source.global_step, float(np.mean(recent)) if recent else math.nan)
            for it, row in rows if callback is not None else ():
                callback(it, row)
            if stop.requested and not last:
                # a signal that came after the decision above (progress update, callback) still checkpoints
                maybe_checkpoint(end, count, last)
                interrupted = True
                break
    finally:
        progress.close()
        close_loggers(loggers, quiet=sys.exc_info()[0] is not None)
    timing = source.timing()
    results = [
        Result(
            m,
            model,
            unstack(learner, s, S),
            source.normalizer(s),
            histories[s],
            run_dirs[s],
            interrupted,
            timing=timing,
        )
        for s, m in enumerate(members)
    ]
    if S == 1:
        return results[0]
    group_dir = Path(cfg.run_dir) if cfg.run_dir else None
    return Result(cfg, model, learner, source.normalizer(0), [], group_dir, interrupted, members=results)
