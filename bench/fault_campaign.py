"""Fault-injection campaign of issue 21: N trials of each fault, the figures of docs/reliability.md.

    .venv/bin/python bench/fault_campaign.py --trials 10 --out results/bench/faults.json

Every trial trains CartPole-v1 (PPO, 2 envs x 32 steps, 6 iterations, a checkpoint every iteration
unless said otherwise), injects one fault at a random moment, then checks the promise of
docs/reliability.md for it; a run that continues is compared with an uninterrupted one (every
metrics row but the wall-time columns, and the learner and normaliser bytes of the last checkpoint).
Disk faults are injected by replacing ``open`` in :mod:`proxrl.checkpoint` / :mod:`proxrl.logger`
(no disk is filled); kills and signals are real, in a training subprocess.

* ``kill mid checkpoint``: SIGKILL while a checkpoint's temporary file is half written (the write is
  slowed down to make the moment hittable); ``proxrl resume`` must remove the file and continue.
* ``live temp kept``: resume beside a temporary file of a live process and one of a dead process.
* ``full disk``: ENOSPC at a random write (a checkpoint, a metrics row or a TensorBoard event) of a
  random iteration: one line naming the last good checkpoint, no temporary file, the previous
  checkpoints all there; then, space freed, resume in place.
* ``read-only resume``: resume on a read-only disk: one line, exit 2, nothing changed.
* ``stop without checkpoint``: a stop before the first checkpoint (a second signal in iteration 1, or
  ``--no-save``): the CLI's line is true; ``proxrl resume`` starts the run over.
* ``second signal in a long call``: SIGTERM twice while the process is inside a long compiled
  update (``--ppo.num-epochs`` large): it must exit 130 within seconds, keeping the last checkpoint.
* ``tensorboard after SIGKILL``: SIGKILL at a random moment of a run with TensorBoard, resume; the
  event files, read by TensorBoard's own EventAccumulator, must hold every row of metrics.csv.
* ``torn checkpointed row``: the last row (the checkpointed iteration's) cut at a random byte, or
  lost; resume must give metrics.csv back byte for byte.
* ``hostile env``: an observation of another shape, or a 4-tuple step, at a random step of a random
  env: an EnvError naming the env, its index, the step and what it returned.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import errno
import hashlib
import io
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

TIME_COLUMNS = {"sps", "time"}
ITERATIONS = 6


def config(run_dir: Path | None, **kw: Any) -> Any:
    """The run of every trial (a :class:`proxrl.TrainConfig`)."""
    from proxrl import PPOConfig, TrainConfig

    base = dict(
        env="CartPole-v1",
        algo="ppo",
        total_steps=ITERATIONS * 2 * 32,
        num_envs=2,
        ppo=PPOConfig(num_steps=32, num_minibatches=2, num_epochs=1),
        run_dir=str(run_dir) if run_dir else None,
        progress=False,
        tensorboard=False,
        checkpoint_every=1,
    )
    return TrainConfig(**(base | kw))


def _env() -> dict[str, str]:
    return os.environ | {"PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}


def _python(code: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(code)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "proxrl.cli", *args], capture_output=True, text=True, env=_env(), check=False
    )


def rows(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(fh)]


def state(run_dir: Path) -> tuple[bytes, bytes]:
    import flax.serialization as fser

    from proxrl.checkpoint import scan_checkpoints

    (_, ck), *_ = scan_checkpoints(run_dir / "checkpoints")[0]
    return fser.msgpack_serialize(ck["learner"]), fser.msgpack_serialize(ck["normalizer"])


def same_as(run_dir: Path, ref: dict[str, Any]) -> bool:
    """Bit-identical to the uninterrupted run (rows and the last checkpoint's state)."""
    return rows(run_dir) == ref["rows"] and state(run_dir) == ref["state"]


def digest(run_dir: Path) -> str:
    """One hash of every file in ``run_dir`` (names and bytes)."""
    h = hashlib.sha256()
    for p in sorted(run_dir.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(run_dir)).encode() + p.read_bytes())
    return h.hexdigest()


def temps(run_dir: Path) -> list[str]:
    return sorted(p.name for p in run_dir.rglob(".*.tmp-*"))


def quiet_resume(run_dir: Path) -> Any:
    from proxrl.train import resume

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return resume(run_dir)


def _one_line(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.startswith("proxrl: error:")]


# --- the faults; each trial returns a record with "ok"


def kill_mid_checkpoint(work: Path, i: int, rng: random.Random, ref: dict[str, Any]) -> dict[str, Any]:
    from proxrl.config import to_dict

    d = work / f"kill{i}"
    k = rng.randrange(1, ITERATIONS)
    proc = _python(
        f"""
        import time
        import proxrl.checkpoint as ck
        from proxrl.config import from_dict
        from proxrl.train import train

        class Slow:  # half the bytes, then a pause: a write long enough to be killed in
            def __init__(self, fh):
                self.fh = fh
            def write(self, data):
                half = len(data) // 2
                self.fh.write(data[:half])
                self.fh.flush()
                time.sleep(0.3)
                self.fh.write(data[half:])
            def __getattr__(self, name):
                return getattr(self.fh, name)
            def __enter__(self):
                return self
            def __exit__(self, *exc):
                self.fh.close()

        def slow_open(path, mode="r", *a, **kw):
            fh = open(path, mode, *a, **kw)
            return Slow(fh) if "tmp-" in str(path) else fh

        ck.open = slow_open
        train(from_dict({to_dict(config(d))!r}))
        """
    )
    target = f".ckpt_{k:08d}.msgpack.tmp-{proc.pid}"
    t = time.monotonic()
    while not (d / "checkpoints" / target).exists() and proc.poll() is None and time.monotonic() - t < 120:
        time.sleep(0.002)
    time.sleep(rng.uniform(0.0, 0.25))
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    left = temps(d)
    done = _cli("resume", str(d))
    rec = {"trial": i, "checkpoint": k, "temp_after_kill": left, "resume_exit": done.returncode}
    rec["temp_after_resume"] = temps(d)
    rec["warned"] = "temporary file(s) left by a killed process" in done.stderr
    rec["ok"] = bool(left) and not rec["temp_after_resume"] and done.returncode == 0 and same_as(d, ref)
    return rec


def live_temp_kept(work: Path, i: int, rng: random.Random, ref: dict[str, Any]) -> dict[str, Any]:
    from proxrl.train import train

    d = work / f"live{i}"
    k = rng.randrange(1, ITERATIONS - 1)
    train(config(d), callback=lambda it, row: os.kill(os.getpid(), signal.SIGTERM) if it == k else None)
    live = subprocess.Popen(["sleep", "60"])
    dead = subprocess.Popen(["true"])
    dead.wait()
    mine = [d / "checkpoints" / f".ckpt_{k + 2:08d}.msgpack.tmp-{p.pid}" for p in (live, dead)]
    for p in mine:
        p.write_bytes(os.urandom(rng.randrange(100, 100000)))
    quiet_resume(d)
    live.kill()
    live.wait()
    ok = mine[0].exists() and not mine[1].exists() and same_as(d, ref)
    return {"trial": i, "live_kept": mine[0].exists(), "dead_removed": not mine[1].exists(), "ok": ok}


class _Full:
    """A file that raises ENOSPC at its next write or flush once ``flag[0]`` is set (half of that write lands)."""

    def __init__(self, fh: Any, flag: list[bool]) -> None:
        self.fh, self.flag = fh, flag

    def _check(self, data: bytes | str = b"") -> None:
        if self.flag[0]:
            self.fh.write(data[: len(data) // 2])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def write(self, data: Any) -> Any:
        self._check(data)
        return self.fh.write(data)

    def flush(self) -> None:
        self._check()
        self.fh.flush()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.fh, name)

    def __enter__(self) -> _Full:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.fh.close()


def _patched_open(what: str, flag: list[bool]) -> Callable[..., Any]:
    def opener(path: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        fh = open(path, mode, *args, **kwargs)  # noqa: SIM115
        return _Full(fh, flag) if what in os.path.basename(str(path)) and "r" not in mode else fh

    return opener


def full_disk(work: Path, i: int, rng: random.Random, ref: dict[str, Any]) -> dict[str, Any]:
    import proxrl.checkpoint
    import proxrl.logger
    from proxrl.checkpoint import StorageError, checkpoint_files
    from proxrl.train import train

    d = work / f"full{i}"
    what = rng.choice([".ckpt_", "metrics.csv", "tfevents"])
    k = rng.randrange(1, ITERATIONS - 1)  # the disk is full from iteration k + 1 on; checkpoint k is the last
    flag = [False]
    rec: dict[str, Any] = {"trial": i, "file": what, "full_from_iteration": k + 1}
    saved = proxrl.checkpoint.__dict__.get("open"), proxrl.logger.__dict__.get("open")
    proxrl.checkpoint.open = proxrl.logger.open = _patched_open(what, flag)  # type: ignore[attr-defined]
    try:
        train(
            config(d, tensorboard=True, keep_checkpoints=2), callback=lambda it, row: flag.__setitem__(0, it >= k - 1)
        )
        rec["error"] = "none raised"
    except StorageError as e:
        rec["error"] = str(e)
    finally:
        for mod, old in zip((proxrl.checkpoint, proxrl.logger), saved, strict=True):
            if old is None:
                del mod.open
            else:
                mod.open = old
    kept = [p.name for p in checkpoint_files(d / "checkpoints")]
    rec |= {"checkpoints": kept, "temps": temps(d)}
    named = f"ckpt_{k:08d}.msgpack (iteration {k}), is intact" in rec["error"] and "\n" not in rec["error"]
    quiet_resume(d)
    rec["resumed_identical"] = same_as(d, ref)
    rec["ok"] = named and not rec["temps"] and kept[-1] == f"ckpt_{k:08d}.msgpack" and rec["resumed_identical"]
    return rec


def read_only_resume(work: Path, i: int, rng: random.Random, ref: dict[str, Any]) -> dict[str, Any]:
    import proxrl.checkpoint
    import proxrl.logger
    from proxrl.cli import main
    from proxrl.train import train

    d = work / f"ro{i}"
    k = rng.randrange(0, ITERATIONS - 1)
    train(config(d), callback=lambda it, row: os.kill(os.getpid(), signal.SIGTERM) if it == k else None)
    before = digest(d)

    def read_only(path: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        if any(c in mode for c in "wax+"):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return open(path, mode, *args, **kwargs)  # noqa: SIM115

    err = io.StringIO()
    proxrl.checkpoint.open = proxrl.logger.open = read_only  # type: ignore[attr-defined]
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(["resume", str(d)])
    finally:
        del proxrl.checkpoint.open, proxrl.logger.open
    lines = _one_line(err.getvalue())
    rec = {"trial": i, "exit": code, "message": lines[0] if lines else err.getvalue()[-300:]}
    rec["unchanged"] = digest(d) == before
    quiet_resume(d)
    ok = code == 2 and len(lines) == 1 and "Traceback" not in err.getvalue() and "(EROFS)" in lines[0]
    rec["ok"] = ok and f"(iteration {k + 1}), is intact" in lines[0] and rec["unchanged"] and same_as(d, ref)
    return rec


def stop_without_checkpoint(work: Path, i: int, rng: random.Random, ref: dict[str, Any]) -> dict[str, Any]:
    from proxrl.cli import main
    from proxrl.loop import StopNow
    from proxrl.train import train

    d = work / f"nock{i}"
    if i % 2:  # --no-save: the CLI's line must not promise a checkpoint
        real = sys.modules["proxrl.train"].train
        sys.modules["proxrl.train"].train = lambda cfg, cb=None, **kw: real(  # type: ignore[attr-defined]
            cfg, lambda it, row: os.kill(os.getpid(), signal.SIGTERM), **kw
        )
        out = io.StringIO()
        try:
            args = ["train", "--no-save", "--env", "CartPole-v1", "--total-steps", "256", "--num-envs", "2"]
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
                code = main([*args, "--ppo.num-steps", "32", "--no-progress", "--no-tensorboard"])
        finally:
            sys.modules["proxrl.train"].train = real  # type: ignore[attr-defined]
        said = [ln for ln in out.getvalue().splitlines() if ln.startswith("interrupted")]
        ok = code == 130 and said == ["interrupted at 64 steps; nothing was saved (--no-save)"]
        return {"trial": i, "case": "--no-save", "exit": code, "message": said, "ok": ok}
    k = rng.randrange(0, 3)  # a second signal in iteration k + 1, before the first checkpoint (iteration 50)

    def twice(it: int, row: dict[str, float]) -> None:
        if it == k:
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGTERM)

    stopped = ""
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            train(config(d, checkpoint_every=50, checkpoint_seconds=0.0), callback=twice)
    except StopNow as e:
        stopped = str(e)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["resume", str(d)])
    rec = {"trial": i, "case": f"second SIGTERM in iteration {k + 1}", "stopped": stopped, "resume_exit": code}
    rec["resume_said"] = out.getvalue().splitlines()[0] if out.getvalue() else ""
    good = "no checkpoint has been written yet" in stopped and "starting the run over" in rec["resume_said"]
    rec["ok"] = good and code == 0 and rows(d) == ref["rows_every_50"][0] and state(d) == ref["rows_every_50"][1]
    return rec


def second_signal_in_long_call(work: Path, i: int, rng: random.Random, ref: dict[str, Any]) -> dict[str, Any]:
    d = work / f"long{i}"
    epochs = 20000
    args = ["train", "--run-dir", str(d), "--env", "CartPole-v1", "--total-steps", str(3 * 2 * 32)]
    args += ["--num-envs", "2", "--ppo.num-steps", "32", "--ppo.num-minibatches", "2"]
    args += ["--ppo.num-epochs", str(epochs), "--checkpoint-every", "1", "--no-progress", "--no-tensorboard"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "proxrl.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    t = time.monotonic()
    first = d / "checkpoints" / "ckpt_00000001.msgpack"
    while not first.exists() and proc.poll() is None and time.monotonic() - t < 300:
        time.sleep(0.01)
    iteration_s = time.monotonic() - t
    time.sleep(rng.uniform(0.2, 1.0))  # inside the update of iteration 2
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    t2 = time.monotonic()
    _, err = proc.communicate()
    latency = time.monotonic() - t2
    from proxrl.checkpoint import checkpoint_files

    kept = [p.name for p in checkpoint_files(d / "checkpoints")]
    rec = {"trial": i, "epochs": epochs, "first_iteration_s": round(iteration_s, 1), "exit": proc.returncode}
    rec |= {"exit_after_s": round(latency, 2), "checkpoints": kept, "stderr": err.strip().splitlines()[-3:]}
    rec["ok"] = proc.returncode == 130 and latency < 5 and kept == ["ckpt_00000001.msgpack"] and "Traceback" not in err
    return rec


def tensorboard_after_sigkill(work: Path, i: int, rng: random.Random, ref: dict[str, Any]) -> dict[str, Any]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from proxrl.config import to_dict
    from proxrl.logger import metric_key

    d = work / f"tb{i}"
    proc = _python(
        f"""
        from proxrl.config import from_dict
        from proxrl.train import train
        train(from_dict({to_dict(config(d, tensorboard=True, checkpoint_every=2))!r}))
        """
    )
    t = time.monotonic()
    while not (d / "metrics.csv").exists() and proc.poll() is None and time.monotonic() - t < 120:
        time.sleep(0.005)
    time.sleep(rng.uniform(0.0, ref["duration"]))
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    quiet_resume(d)  # from its last checkpoint, or over from iteration 0 when it had none
    acc = EventAccumulator(str(d / "tb"))
    acc.Reload()
    tb = {tag: {e.step: e.value for e in acc.Scalars(tag)} for tag in acc.Tags()["scalars"]}
    with open(d / "metrics.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    import numpy as np

    missing = [
        (r["iteration"], col)
        for r in table
        for col, cell in r.items()
        if col != "global_step" and cell and np.isfinite(float(cell))
        if np.float32(tb.get(metric_key(col), {}).get(int(r["global_step"]), np.nan)) != np.float32(cell)
    ]
    steps = sorted(tb.get("iteration", {}))
    rec = {"trial": i, "killed": proc.returncode == -9, "rows": len(table), "tensorboard_steps": len(steps)}
    rec["missing_values"] = len(missing)
    rec["ok"] = not missing and steps == [int(r["global_step"]) for r in table] and len(table) == ITERATIONS
    return rec


def torn_checkpointed_row(work: Path, i: int, rng: random.Random, ref: dict[str, Any]) -> dict[str, Any]:
    d = work / f"torn{i}"
    shutil.copytree(ref["finished"], d)
    path = d / "metrics.csv"
    data = path.read_bytes()
    start = data.rstrip(b"\r\n").rfind(b"\n") + 1
    cut = rng.randrange(start, len(data) - 2) if i % 4 else start  # every fourth: the whole row lost
    path.write_bytes(data[:cut])
    quiet_resume(d)
    return {"trial": i, "cut_at": cut - start, "row_bytes": len(data) - start, "ok": path.read_bytes() == data}


def hostile_env(work: Path, i: int, rng: random.Random, ref: dict[str, Any]) -> dict[str, Any]:
    import re

    import gymnasium as gym
    import numpy as np

    from proxrl.envs import EnvError
    from proxrl.train import train

    how = ("shape", "4-tuple")[i % 2]
    at, n = rng.randrange(1, 30), rng.randrange(1, 4)
    bad = rng.randrange(n)
    made: list[Any] = []  # the vector's n envs are the last n made

    class Hostile(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        action_space = gym.spaces.Discrete(2)

        def __init__(self) -> None:
            self.t = 0
            made.append(self)

        def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
            super().reset(seed=seed)
            self.t = 0
            return np.zeros(4, np.float32), {}

        def step(self, action: Any) -> Any:
            self.t += 1
            wrong = self.t >= at and self is made[len(made) - n + bad]
            if how == "4-tuple" and wrong:
                return np.zeros(4, np.float32), 1.0, False, {}
            return np.zeros(5 if wrong else 4, np.float32), 1.0, False, False, {}

    env_id = f"proxrl-campaign/Hostile{i}-v0"
    gym.register(env_id, entry_point=Hostile, max_episode_steps=100)
    try:
        train(config(None, env=env_id, num_envs=n))
        message = "none raised"
    except EnvError as e:
        message = str(e)
    expect = rf"^environment {re.escape(env_id)} \(env {bad}, step {at} of its episode\): step returned " + (
        r"an observation of shape \(5,\)" if how == "shape" else r"4 values \(ndarray, float, bool, dict\)"
    )
    return {
        "trial": i,
        "how": how,
        "num_envs": n,
        "env": bad,
        "at": at,
        "message": message,
        "ok": bool(re.match(expect, message)),
    }


FAULTS: dict[str, Callable[..., dict[str, Any]]] = {
    "kill mid checkpoint": kill_mid_checkpoint,
    "live temp kept": live_temp_kept,
    "full disk": full_disk,
    "read-only resume": read_only_resume,
    "stop without checkpoint": stop_without_checkpoint,
    "second signal in a long call": second_signal_in_long_call,
    "tensorboard after SIGKILL": tensorboard_after_sigkill,
    "torn checkpointed row": torn_checkpointed_row,
    "hostile env": hostile_env,
}


def reference(work: Path) -> dict[str, Any]:
    """The uninterrupted runs the trials are compared with (checkpoints every iteration, and every 50)."""
    from proxrl.train import train

    d = work / "reference"
    t = time.monotonic()
    train(config(d))
    duration = time.monotonic() - t
    e = work / "reference50"
    train(config(e, checkpoint_every=50, checkpoint_seconds=0.0))
    f = work / "finished"
    train(config(f, checkpoint_every=ITERATIONS))
    return {
        "rows": rows(d),
        "state": state(d),
        "duration": duration,
        "rows_every_50": (rows(e), state(e)),
        "finished": f,
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=10, help="trials of each fault")
    ap.add_argument("--long-trials", type=int, default=3, help="trials of 'second signal in a long call' (slow)")
    ap.add_argument("--only", nargs="*", default=None, help="these faults only")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="JSON file of every trial")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    results: dict[str, Any] = {"args": vars(args), "faults": {}}
    with tempfile.TemporaryDirectory(prefix="proxrl-faults-") as tmp:
        work = Path(tmp)
        ref = reference(work)
        for name, trial in FAULTS.items():
            if args.only and name not in args.only:
                continue
            n = args.long_trials if name == "second signal in a long call" else args.trials
            t = time.monotonic()
            recs = []
            for i in range(n):
                (work / name.replace(" ", "_")).mkdir(exist_ok=True)
                try:
                    rec = trial(work / name.replace(" ", "_"), i, rng, ref)
                except Exception as e:  # noqa: BLE001 - an unexpected error fails the trial, not the campaign
                    rec = {"trial": i, "ok": False, "error": f"{type(e).__name__}: {e}"[:500]}
                print(f"  {name} {i}: {json.dumps(rec, default=str)[:400]}", flush=True)
                recs.append(rec)
            results["faults"][name] = {"trials": n, "passed": sum(r["ok"] for r in recs), "records": recs}
            results["faults"][name]["seconds"] = round(time.monotonic() - t, 1)
    print("| fault | trials | passed |\n| --- | --- | --- |")
    for name, r in results["faults"].items():
        print(f"| {name} | {r['trials']} | {r['passed']} |")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(results, indent=2, default=str) + "\n")
    return results


if __name__ == "__main__":
    main()
