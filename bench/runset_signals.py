"""Signal trials on run sets (issue 34): `proxrl sweep` and `proxrl reproduce` stopped by SIGINT/SIGTERM at random
moments, then rerun, against the promises of docs/reliability.md ("Run sets").

Each trial starts the command in a session of its own (as a terminal does), sends at a random moment (uniform
from the run set's first line, "0/3 runs already done; ...", to 90% of an uninterrupted run set's time) either a
terminal's Ctrl-C (SIGINT to the process group) or `kill PID` (SIGTERM to the command alone), in some trials a
second signal 0-1.5 s later, and checks:

* exit status 130, no traceback, and the last line of stdout "interrupted: N of M trials done, K checkpointed;
  rerun the same command to resume" true of the disk (N run directories whose newest checkpoint is the last
  iteration, K with an earlier one, counted from the checkpoint files);
* nothing launched after the signal (a watcher thread lists the command's unit processes every 20 ms from /proc);
* every unit running at the signal ended with a checkpoint of its last iteration, or had not started training
  (no metrics row): it had nothing to keep;
* the same command run again exits 0 and every run's metrics.csv equals that of an uninterrupted run set, row
  for row (all columns but the wall-time ones, sps and time).

    .venv/bin/python bench/runset_signals.py --trials 10 --out results/bench/runset_signals.json
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
TIME_COLUMNS = {"sps", "time"}
ITERATIONS = 8
SPEC = f"""name = "signals"
seeds = [0, 1, 2]
[base]
env = "CartPole-v1"
algo = "ppo"
total_steps = {ITERATIONS * 64}
num_envs = 2
checkpoint_every = 1
"ppo.num_steps" = 32
"ppo.num_minibatches" = 2
"ppo.num_epochs" = 1
"""
"""3 trials of 8 tiny CartPole iterations (2 envs x 32 steps), a checkpoint every iteration, 2 at a time."""
REPRODUCE = ["reproduce", "discrete", "--seeds", "1", "--env", "CartPole-v1", "--total-steps", "2048", "--workers", "2"]
"""3 runs (ppo, ppo-ent0.01, pc-ppo) of 4 iterations of the discrete task's batch (4 envs x 128 steps), 2 at a time;
they checkpoint at the end and on a signal."""
LINE = re.compile(r"^interrupted: (\d+) of (\d+) trials done, (\d+) checkpointed; rerun the same command to resume$")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.pop("PROXRL_DEBUG", None)
    return env


def command(kind: str, work: Path) -> list[str]:
    """The command line of a run set of ``kind`` (sweep or reproduce) in ``work``."""
    if kind == "sweep":
        (work / "spec.toml").write_text(SPEC)
        return ["sweep", str(work / "spec.toml"), "--out", str(work / "out"), "--workers", "2"]
    return [*REPRODUCE, "--out", str(work / "report"), "--runs-dir", str(work / "out")]


def run_dirs(kind: str, work: Path) -> list[Path]:
    root = work / "out" / "trials" if kind == "sweep" else work / "out"
    return sorted(d for d in root.glob("*seed*") if d.is_dir() and ".replaced-" not in d.name) if root.exists() else []


def _iterations(kind: str) -> int:
    return ITERATIONS if kind == "sweep" else 4


def newest_checkpoint(d: Path) -> int:
    names = [p.name for p in (d / "checkpoints").glob("ckpt_*.msgpack")]
    its = [int(m.group(1)) for n in names if (m := re.match(r"ckpt_(\d+)\.msgpack$", n))]
    return max(its, default=0)


def rows(d: Path) -> list[dict[str, str]]:
    if not (d / "metrics.csv").exists():
        return []
    with open(d / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(fh)]


class UnitWatcher(threading.Thread):
    """Records when each unit process of the command (its children) first and last appears in /proc."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.seen: dict[int, list[float]] = {}
        self.parent: int | None = None
        self.halt = threading.Event()

    def run(self) -> None:
        while not self.halt.is_set():
            now = time.monotonic()
            for pid in os.listdir("/proc") if self.parent else ():
                if not pid.isdigit():
                    continue
                try:
                    stat = Path(f"/proc/{pid}/stat").read_text()
                except OSError:
                    continue
                if int(stat.rsplit(")", 1)[1].split()[1]) == self.parent:  # its parent is the command
                    self.seen.setdefault(int(pid), [now, now])[1] = now
            time.sleep(0.02)


def _as_in_a_terminal() -> None:
    """A terminal's foreground job has SIGINT at its default (a job started with & from a script ignores it,
    and Python keeps it ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(argv: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "proxrl.cli", *argv],
        cwd=cwd,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=_as_in_a_terminal,
    )


def _first_line(p: subprocess.Popen) -> tuple[str, float]:
    """The command's first line of stdout (the run set has started: "0/3 runs already done; ...") and when."""
    assert p.stdout is not None
    line = p.stdout.readline()
    return line, time.monotonic()


def reference(kind: str, work: Path) -> dict[str, Any]:
    t = time.monotonic()
    p = _start(command(kind, work), work)
    _, t_first = _first_line(p)
    out, err = p.communicate(timeout=900)
    if p.returncode != 0:
        raise SystemExit(f"the uninterrupted {kind} failed ({p.returncode}): {err[-2000:]}")
    rows_ = {d.name: rows(d) for d in run_dirs(kind, work)}
    return {"seconds": time.monotonic() - t, "startup": t_first - t, "rows": rows_}


def trial(kind: str, work: Path, ref: dict[str, Any], rng: random.Random, index: int) -> dict[str, Any]:
    sig = signal.SIGINT if index % 2 == 0 else signal.SIGTERM
    twice = index % 3 == 2
    delay = rng.uniform(0.0, 0.9 * (ref["seconds"] - ref["startup"]))
    watcher = UnitWatcher()
    watcher.start()
    p = _start(command(kind, work), work)
    watcher.parent = p.pid
    first, _ = _first_line(p)  # the random moment is counted from the run set's start (proxrl's first line)
    time.sleep(delay)
    t_signal = time.monotonic()
    before = {d.name: len(rows(d)) for d in run_dirs(kind, work)}
    if sig == signal.SIGINT:
        os.killpg(p.pid, sig)  # a terminal's Ctrl-C: the whole process group
    else:
        p.send_signal(sig)  # kill PID
    second = None
    if twice:
        time.sleep(rng.uniform(0.0, 1.5))
        second = time.monotonic() - t_signal
        os.killpg(p.pid, sig) if sig == signal.SIGINT else p.send_signal(sig)
    try:
        out, err = p.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate()
    out = first + out
    t_exit = time.monotonic() - t_signal
    watcher.halt.set()
    watcher.join()
    launched_after = sum(first > t_signal + 0.05 for first, _ in watcher.seen.values())
    last = (out.strip().splitlines() or [""])[-1]
    m = LINE.match(last)
    dirs = run_dirs(kind, work)
    n_it = _iterations(kind)
    done = sum(newest_checkpoint(d) >= n_it for d in dirs)
    partial = sum(0 < newest_checkpoint(d) < n_it for d in dirs)
    finished_before = p.returncode == 0
    rec: dict[str, Any] = {
        "kind": kind,
        "signal": sig.name + (" twice" if twice else ""),
        "to": "process group" if sig == signal.SIGINT else "the command",
        "at_s": round(delay, 2),
        "second_after_s": None if second is None else round(second, 2),
        "exit": p.returncode,
        "exit_after_s": round(t_exit, 2),
        "line": last,
        "traceback": "Traceback" in err or "Traceback" in out,
        "launched_after_signal": launched_after,
        "done": done,
        "checkpointed": partial,
        "rows_at_signal": before,
    }
    rec["line_true"] = bool(m) and (int(m[1]), int(m[2]), int(m[3])) == (done, 3, partial)
    # every unit that had trained at least one row by the signal now has a checkpoint
    trained = [n for n, r in before.items() if r]
    rec["running_checkpointed"] = all(newest_checkpoint(work / "out" / _sub(kind) / n) > 0 for n in trained)
    t = time.monotonic()
    q = _start(command(kind, work), work)
    _, err2 = q.communicate(timeout=900)
    rec["rerun_exit"] = q.returncode
    rec["rerun_s"] = round(time.monotonic() - t, 1)
    got = {d.name: rows(d) for d in run_dirs(kind, work)}
    rec["same_as_uninterrupted"] = got == ref["rows"]
    if finished_before:
        rec["ok"] = rec["rerun_exit"] == 0 and rec["same_as_uninterrupted"] and not rec["traceback"]
    else:
        rec["ok"] = (
            p.returncode == 130
            and rec["line_true"]
            and not rec["traceback"]
            and launched_after == 0
            and (rec["running_checkpointed"] or twice)  # a second signal stops at once: the last checkpoint, if any
            and rec["rerun_exit"] == 0
            and rec["same_as_uninterrupted"]
        )
    if not rec["ok"]:
        rec["stderr"] = err[-2000:]
        rec["rerun_stderr"] = err2[-2000:]
    return rec


def _sub(kind: str) -> str:
    return "trials" if kind == "sweep" else "."


def summarize(trials: list[dict[str, Any]]) -> str:
    lines = []
    for kind in ("sweep", "reproduce"):
        ts = [t for t in trials if t["kind"] == kind]
        if not ts:
            continue
        stopped = [t for t in ts if t["exit"] != 0]
        once = [t for t in stopped if "twice" not in t["signal"]]
        twice = [t for t in stopped if "twice" in t["signal"]]
        lines.append(
            f"{kind}: {len(ts)} trials ({sum('twice' in t['signal'] for t in ts)} with a second signal), "
            f"{sum(t['ok'] for t in ts)} ok; {sum(t['exit'] == 130 for t in ts)} exited 130, "
            f"{len(ts) - len(stopped)} had finished; line true {sum(t['line_true'] for t in stopped)}/{len(stopped)}, "
            f"launched after the signal {sum(t['launched_after_signal'] for t in ts)}, "
            f"tracebacks {sum(t['traceback'] for t in ts)}, units that had trained by the signal checkpointed "
            f"{sum(t['running_checkpointed'] for t in once)}/{len(once)} (one signal) and "
            f"{sum(t['running_checkpointed'] for t in twice)}/{len(twice)} (two), reruns identical to an uninterrupted "
            f"run set {sum(t['same_as_uninterrupted'] for t in ts)}/{len(ts)}; exit "
            f"{min(t['exit_after_s'] for t in ts):.1f}-{max(t['exit_after_s'] for t in ts):.1f} s after the signal"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=10, help="trials of each of sweep and reproduce")
    ap.add_argument("--kinds", nargs="+", default=["sweep", "reproduce"], choices=["sweep", "reproduce"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="JSON file of every trial")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    trials: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="proxrl-runset-signals-") as tmp:
        for kind in args.kinds:
            (Path(tmp) / f"{kind}-ref").mkdir()
            ref = reference(kind, Path(tmp) / f"{kind}-ref")
            print(f"{kind}: uninterrupted in {ref['seconds']:.0f} s", flush=True)
            for i in range(args.trials):
                work = Path(tmp) / f"{kind}-{i}"
                work.mkdir()
                rec = trial(kind, work, ref, rng, i)
                trials.append(rec)
                print(json.dumps({k: v for k, v in rec.items() if "stderr" not in k}), flush=True)
    print(summarize(trials))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"args": vars(args), "trials": trials}, indent=1) + "\n")
    return trials


if __name__ == "__main__":
    main()
