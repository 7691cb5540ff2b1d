"""A set of training runs executed as resumable units, in parallel worker processes.

Each unit is one :class:`~proxrl.config.TrainConfig` with its own run directory. A unit whose
directory holds a final checkpoint of the same configuration is skipped; one with an earlier
checkpoint is resumed from it; any other is started afresh (a directory holding something else is
renamed ``<name>.replaced-<time>``, never deleted). Killed and restarted, a run set
therefore does no run twice and loses at most the work since each run's last checkpoint.

Each unit trains in a child process that dies with the process that started it (Linux: the
parent-death signal), and holds a lock on its run directory while it trains, so a unit restarted
elsewhere (a Ray trial retried after its node was lost) never trains the same directory at the same
time as a leftover process: it waits for the lock.

**SIGINT / SIGTERM.** The first signal (Ctrl-C, which a terminal sends to the whole process group, or a
SIGTERM to this process) launches nothing more and passes the signal on to each running unit once (the units
train in sessions of their own, so that a terminal's Ctrl-C reaches each exactly once): each finishes its
iteration and writes its checkpoint. When they have exited, :func:`run_units` raises
:class:`RunSetInterrupted`, whose ``line`` says what is on disk ("interrupted: 3 of 8 trials done, 2
checkpointed; rerun the same command to resume"); the command prints it and exits 130. A second signal
passes on a second one (each unit stops at once, keeping its last checkpoint), a third kills the units
(checkpoints are written atomically, so each keeps its last one too).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from proxrl.checkpoint import CheckpointError, scan_checkpoints
from proxrl.config import TrainConfig, from_dict, to_dict
from proxrl.env_workers import AUTO_ENV
from proxrl.errors import ProxrlError

__all__ = ["Unit", "unit_status", "run_units", "RunSetInterrupted", "RunSetError", "interrupted_line"]

INTERRUPTED = 130  # exit status of a unit stopped by SIGINT/SIGTERM after writing its checkpoint

# fields that do not change what a run computes
_NEUTRAL = (
    "run_dir",
    "progress",
    "tensorboard",
    "checkpoint_every",
    "checkpoint_seconds",
    "keep_checkpoints",
    "env_processes",  # the same outputs for every value (config.json records the number used)
)


@dataclass(frozen=True)
class Unit:
    """One run of a run set: a label (method), a seed and its config (with run_dir set)."""

    method: str
    seed: int
    config: TrainConfig

    @property
    def run_dir(self) -> Path:
        return Path(self.config.run_dir)


def _same_run(saved: dict, config: TrainConfig) -> bool:
    """Same computation? Both sides go through from_dict/to_dict, so fields added to proxrl since
    the run was saved compare at their defaults (new fields keep the old behaviour by default)."""
    normal = lambda d: {k: v for k, v in json.loads(json.dumps(d)).items() if k not in _NEUTRAL}  # noqa: E731
    return normal(to_dict(from_dict(saved))) == normal(to_dict(config))


def unit_status(unit: Unit) -> str:
    """'done', 'partial' (resumable checkpoint) or 'new'."""
    try:
        intact, _ = scan_checkpoints(unit.run_dir / "checkpoints")  # damaged newer files: resume falls back
    except CheckpointError:
        return "new"
    if not intact:
        return "new"
    meta = intact[0][1]["meta"]
    if not _same_run(meta["config"], unit.config):
        return "new"
    return "done" if meta["iteration"] >= unit.config.num_iterations else "partial"


class RunSetInterrupted(KeyboardInterrupt):  # noqa: N818 - a KeyboardInterrupt, named for what it says
    """A run set stopped by SIGINT/SIGTERM after its running units checkpointed (or stopped at once, on a
    second signal); ``line`` says what is on disk and how to continue. A ``KeyboardInterrupt``."""

    def __init__(self, line: str) -> None:
        super().__init__(line)
        self.line = line


class RunSetError(ProxrlError):
    """Units of a run set failed (the others ran to their end); the message names each and its last error line."""


def interrupted_line(units: Sequence[Unit], noun: str = "trials") -> str:
    """'interrupted: N of M trials done, K checkpointed; rerun the same command to resume', read from disk."""
    status = [unit_status(u) for u in units]
    return (
        f"interrupted: {status.count('done')} of {len(units)} {noun} done, {status.count('partial')} checkpointed; "
        "rerun the same command to resume"
    )


def _prepare(unit: Unit) -> tuple[str, str]:
    """(what the unit does, the path of its spec file); a directory of something else is renamed aside."""
    status = unit_status(unit)
    if status == "done":
        return "skipped (done)", ""
    if status == "new" and unit.run_dir.exists():
        # a directory holding something else (another config, an unreadable checkpoint) is kept aside
        aside = unit.run_dir.with_name(f"{unit.run_dir.name}.replaced-{time.strftime('%Y%m%d-%H%M%S')}")
        unit.run_dir.rename(aside)
    unit.run_dir.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as fh:
        json.dump({"config": to_dict(unit.config), "resume": status == "partial", "parent": os.getpid()}, fh)
    return ("resumed" if status == "partial" else "trained"), fh.name


def _popen(spec: str) -> subprocess.Popen:
    # the run set already trains one run per core: env_processes="auto" means 1 in its runs
    env = os.environ | {AUTO_ENV: os.environ.get(AUTO_ENV) or "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "proxrl.runsets.runset", spec],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,  # a terminal's Ctrl-C reaches the unit once, through run_units
    )


def _outcome(unit: Unit, what: str, code: int, stderr: str, secs: float) -> tuple[Unit, str, float]:
    if code == INTERRUPTED:
        return unit, "interrupted (checkpoint written; rerun to resume)", secs
    if code != 0:
        last = next((ln for ln in reversed(stderr.splitlines()) if ln.strip()), f"exit status {code}")
        raise RunSetError(f"run {unit.run_dir} failed (exit status {code}): {last.strip()}")
    return unit, what, secs


def _run_one(unit: Unit) -> tuple[Unit, str, float]:
    """Run one unit to its end in a child process (no signal handling of the run set's: Ray's trials)."""
    what, spec = _prepare(unit)
    if not spec:
        return unit, what, 0.0
    t = time.time()
    proc = _popen(spec)
    try:
        _, err = proc.communicate()
    finally:
        Path(spec).unlink(missing_ok=True)
    return _outcome(unit, what, proc.returncode, err, time.time() - t)


class _Signals:
    """Counts SIGINT/SIGTERM while installed (in the main thread; elsewhere it sees none)."""

    def __init__(self) -> None:
        self.received: list[int] = []
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, lambda signum, frame: self.received.append(signum))
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _say(text: str) -> None:
    print(f"proxrl: {text}", file=sys.stderr, flush=True)


def _die_with_parent(parent: int | None) -> None:
    """SIGKILL this process when its parent dies (a lost node, a killed worker); Linux only."""
    if parent is None or sys.platform != "linux":
        return
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, 9)  # PR_SET_PDEATHSIG, SIGKILL
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(137)


LOCK_WAIT = 300.0  # seconds a unit waits for a leftover process of the same run to exit


@contextlib.contextmanager
def run_dir_lock(run_dir: Path, wait: float = LOCK_WAIT) -> Iterator[None]:
    """Hold an exclusive lock on ``run_dir`` (``run_dir.parent/.<name>.lock``), waiting up to ``wait`` s."""
    import fcntl

    run_dir.parent.mkdir(parents=True, exist_ok=True)
    with open(run_dir.parent / f".{run_dir.name}.lock", "a+") as fh:
        deadline = time.monotonic() + wait
        while True:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise RuntimeError(
                        f"{run_dir} is still being trained by another process after {wait:.0f} s; "
                        "stop it before restarting this run"
                    ) from None
                time.sleep(0.5)
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def run_units(units: Sequence[Unit], workers: int, log: Callable[[str], Any] = print, noun: str = "trials") -> None:
    """Run every unit not yet done, ``workers`` at a time, printing runs done / total and an ETA.

    SIGINT/SIGTERM stop the set (see the module's docstring): :class:`RunSetInterrupted` once the running
    units have exited. Units that fail do not stop the others: :class:`RunSetError` names them at the end."""
    total = len(units)
    todo = [u for u in units if unit_status(u) != "done"]
    done = total - len(todo)
    start = time.time()
    finished = 0
    lock = threading.Lock()
    running: dict[str, subprocess.Popen] = {}
    failures: list[str] = []
    with _Signals() as signals:
        log(f"{done}/{total} runs already done; {len(todo)} to run with {workers} worker(s)")

        def launch(unit: Unit) -> tuple[Unit, str, float] | None:
            with lock:  # a unit is launched only while no signal has come (checked under the lock)
                if signals.received:
                    return None
                what, spec = _prepare(unit)
                if not spec:
                    return unit, what, 0.0
                t = time.time()
                running[str(unit.run_dir)] = proc = _popen(spec)
            try:
                _, err = proc.communicate()
            finally:
                Path(spec).unlink(missing_ok=True)
                with lock:
                    running.pop(str(unit.run_dir), None)
            return _outcome(unit, what, proc.returncode, err, time.time() - t)

        if not todo:
            return
        passed = 0  # signals passed on to the running units
        with ThreadPoolExecutor(max(1, workers)) as pool:
            pending = {pool.submit(launch, u) for u in todo}
            while pending:
                finished_now, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                while passed < len(signals.received):
                    passed += 1
                    _pass_on(signals.received[passed - 1], passed, running, lock)
                for fut in finished_now:
                    try:
                        got = fut.result()
                    except RunSetError as e:
                        failures.append(str(e))
                        continue
                    if got is None:
                        continue
                    unit, what, secs = got
                    finished += 1
                    eta = (time.time() - start) / finished * (len(todo) - finished)
                    log(
                        f"[{done + finished}/{total}] {unit.method} seed {unit.seed}: {what} in {secs:.0f} s; "
                        + ("stopping" if signals.received else f"about {eta / 60:.1f} min left")
                    )
        if signals.received:
            raise RunSetInterrupted(interrupted_line(units, noun))
    if failures:
        raise RunSetError(f"{len(failures)} of {len(todo)} run(s) failed: " + "; ".join(failures))


def _pass_on(signum: int, n: int, running: dict[str, subprocess.Popen], lock: threading.Lock) -> None:
    """The ``n``-th signal of the run set: say what it does and pass it on to the running units (the third
    and later kill them)."""
    name = signal.Signals(signum).name
    with lock:
        procs = list(running.values())
    if n == 1:
        _say(
            f"{name}: launching no more runs; the {len(procs)} running finish their iteration and write a "
            f"checkpoint ({name} again stops them at once, each keeping its last checkpoint)"
        )
    elif n == 2:
        _say(f"second {name}: stopping the {len(procs)} running run(s) at once, each keeping its last checkpoint")
    else:
        _say(f"{name} again: killing the {len(procs)} running run(s) (each keeps its last checkpoint on disk)")
    for proc in procs:
        with contextlib.suppress(ProcessLookupError):
            if n <= 2:
                proc.send_signal(signum)
            else:
                proc.kill()


_EARLY: list[int] = []
"""Signals a unit's process received before its training loop took over SIGINT/SIGTERM."""


def _relay_early_signals(stop_cls: type) -> type:
    """A subclass of :class:`proxrl.loop.StopOnSignal` that, once installed, delivers again the signals
    the process received before (so that a signal while the unit starts up still stops it with a
    checkpoint, and a second one at once)."""

    class Relay(stop_cls):  # type: ignore[misc, valid-type]
        def __enter__(self):  # noqa: ANN204
            entered = super().__enter__()
            while _EARLY:
                os.kill(os.getpid(), _EARLY.pop(0))
            return entered

    return Relay


def _main(spec_path: str) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):  # until the training loop takes them over: kept, then relayed
        signal.signal(sig, lambda signum, frame: _EARLY.append(signum))
    import proxrl.train
    from proxrl.loop import StopNow

    spec = json.loads(Path(spec_path).read_text())
    _die_with_parent(spec.get("parent"))
    cfg = from_dict(spec["config"])
    relay = _relay_early_signals(proxrl.train.StopOnSignal)
    proxrl.train.StopOnSignal = relay
    if cfg.env_backend == "jax":
        import proxrl.ondevice

        proxrl.ondevice.StopOnSignal = relay
    try:
        with run_dir_lock(Path(cfg.run_dir)):
            if _EARLY:  # stopped before it started to train: nothing to checkpoint, nothing changed
                os._exit(INTERRUPTED)
            result = proxrl.train.train(cfg, resume=spec["resume"])
    except StopNow as e:  # a second signal: stopped at once, the last checkpoint kept
        print(f"proxrl: {e}", file=sys.stderr)
        os._exit(INTERRUPTED)
    if result.interrupted:
        sys.exit(INTERRUPTED)


if __name__ == "__main__":
    _main(sys.argv[1])
