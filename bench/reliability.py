"""Reliability trials against the promises of docs/reliability.md: kills, signals, damaged run dirs, CLI fuzz.

    .venv/bin/python bench/reliability.py --out results/bench/reliability.json   # all (~20 min on 2 busy cores)
    .venv/bin/python bench/reliability.py --kills 2 --signals 2 --no-corruption  # a quick look

* **SIGKILL** (``--kills N``): a fresh ``train`` process (Hopper-v5, 2 envs x 128 steps, 20
  iterations, a checkpoint every 3 iterations) is SIGKILLed at a random moment of its run: once
  ``metrics.csv`` holds k rows (k uniform in 0..19; k = 0 is during start-up and compilation),
  plus a uniform fraction of one iteration's time; then ``proxrl resume`` finishes it. Counted:
  resumed, metrics.csv clean (consecutive complete rows) and every row, the parameters, the
  optimizer state and the normaliser bit-identical to an uninterrupted run; a kill before the
  first checkpoint is counted apart (``resume`` starts such a run over from iteration 0).
* **SIGINT/SIGTERM** (``--signals N``, alternating): a third are sent from the training callback
  (the window after the checkpoint decision of an iteration, at a random iteration), the rest from
  outside at a random moment (as for SIGKILL). Counted: the process ends interrupted (exit 130)
  without a traceback, the newest intact checkpoint is of the last finished iteration (the number
  of metrics rows), and the resumed run is bit-identical to an uninterrupted one.
* **Damaged run directories**: truncated, bit-flipped, empty, garbage, pickle, foreign (another
  run's checkpoint), stray newer file, missing config.json, torn metrics row, and no intact
  checkpoint at all: ``proxrl resume`` either falls back (exit 0, with the warning) or refuses
  (exit 2, one line); the first line of what it printed is reported.
* **CLI fuzz**: invalid values for ``proxrl train``/``resume``/``eval``/``sweep``: each must be
  refused (non-zero exit) with a message and without a traceback.

Prints one summary block and writes it (with every trial) as JSON to ``--out``.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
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
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

TIME_COLUMNS = {"sps", "time"}


def run_config(run_dir: Path, iterations: int = 20) -> dict[str, Any]:
    """The config of every kill/signal trial (a dict for ``from_dict``)."""
    from proxrl import ConstraintConfig, PPOConfig, TrainConfig
    from proxrl.config import to_dict

    cfg = TrainConfig(
        env="Hopper-v5",
        algo="pc-ppo",
        total_steps=iterations * 2 * 128,
        num_envs=2,
        ppo=PPOConfig(num_steps=128, num_minibatches=4, num_epochs=2),
        proximity=ConstraintConfig(anchor="ema", decay=0.9, k=0.5),
        run_dir=str(run_dir),
        progress=False,
        tensorboard=False,
        checkpoint_every=3,
    )
    return to_dict(cfg)


def _env() -> dict[str, str]:
    return os.environ | {"PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}


def _train_proc(cfg: dict[str, Any], callback: str = "None") -> subprocess.Popen:
    code = textwrap.dedent(
        f"""
        import os, signal, sys
        from proxrl.config import from_dict
        from proxrl.train import train
        cfg = from_dict({cfg!r})
        result = train(cfg, callback={callback})
        sys.exit(130 if result.interrupted else 0)
        """
    )
    return subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(), text=True
    )


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "proxrl.cli", *args], capture_output=True, text=True, env=_env(), check=False
    )


def rows(run_dir: Path) -> list[dict[str, str]]:
    """metrics.csv without its wall-time columns."""
    with open(run_dir / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(fh)]


def clean_metrics(run_dir: Path) -> bool:
    """Consecutive iterations from 1, every row complete."""
    path = run_dir / "metrics.csv"
    if not path.exists():
        return True
    with open(path, newline="") as fh:
        got = list(csv.DictReader(fh))
    its = [r.get("iteration") for r in got]
    complete = all(None not in r.values() and None not in r for r in got)
    return complete and its == [str(i) for i in range(1, len(its) + 1)]


def state_digest(run_dir: Path) -> tuple[bytes, bytes]:
    """Bytes of the learner (parameters, optimizer, constraints, RNG) and normaliser of the last checkpoint."""
    import flax.serialization as fser

    from proxrl.checkpoint import scan_checkpoints

    (_, ck), *_ = scan_checkpoints(run_dir / "checkpoints")[0]
    return fser.msgpack_serialize(ck["learner"]), fser.msgpack_serialize(ck["normalizer"])


def _n_rows(run_dir: Path) -> int:
    try:
        return max(0, (run_dir / "metrics.csv").read_bytes().count(b"\n") - 1)
    except OSError:
        return 0


def _random_moment(d: Path, proc: subprocess.Popen, ref: dict[str, Any], rng: random.Random) -> str:
    """Wait until ``metrics.csv`` holds k random rows, then a random fraction of one iteration."""
    k = rng.randrange(0, len(ref["rows"]))
    wait = rng.uniform(0.0, ref["iteration_s"])
    _wait_for(d / "config.json", proc)
    t = time.monotonic()
    while _n_rows(d) < k and proc.poll() is None and time.monotonic() - t < 300:
        time.sleep(0.005)
    time.sleep(wait)
    return f"{k} rows + {wait:.3f} s"


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 300.0) -> float:
    t = time.monotonic()
    while not path.exists() and proc.poll() is None and time.monotonic() - t < timeout:
        time.sleep(0.02)
    return time.monotonic()


def _newest_intact(run_dir: Path) -> int | None:
    from proxrl.checkpoint import scan_checkpoints

    intact, _ = scan_checkpoints(run_dir / "checkpoints")
    return int(intact[0][1]["meta"]["iteration"]) if intact else None


def reference(work: Path, iterations: int) -> dict[str, Any]:
    """An uninterrupted run: its rows, final state and duration (from config.json to the end)."""
    d = work / "reference"
    proc = _train_proc(run_config(d, iterations))
    t0 = _wait_for(d / "config.json", proc)
    _, err = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"the reference run failed:\n{err[-2000:]}")
    with open(d / "metrics.csv", newline="") as fh:
        times = [float(r["time"]) for r in csv.DictReader(fh)]
    steps = sorted(b - a for a, b in zip(times[1:], times[2:], strict=False))
    duration = time.monotonic() - t0
    return {"rows": rows(d), "state": state_digest(d), "duration": duration, "iteration_s": steps[len(steps) // 2]}


def _resume_and_compare(d: Path, ref: dict[str, Any]) -> tuple[bool, str]:
    done = _cli("resume", str(d))
    if done.returncode != 0:
        return False, f"resume exit {done.returncode}: {done.stderr.strip().splitlines()[-1:]}"
    same = rows(d) == ref["rows"] and state_digest(d) == ref["state"]
    return same, "bit-identical" if same else "differs from the uninterrupted run"


def kill_trials(work: Path, n: int, ref: dict[str, Any], iterations: int, rng: random.Random) -> list[dict]:
    """SIGKILL at a random moment, then resume; see the module docstring."""
    out = []
    for i in range(n):
        d = work / f"kill{i}"
        proc = _train_proc(run_config(d, iterations))
        when = _random_moment(d, proc, ref, rng)
        proc.send_signal(signal.SIGKILL)
        proc.communicate()
        trial = {"trial": i, "killed_at": when, "exit": proc.returncode}
        trial["metrics_clean_after_kill"] = clean_metrics(d)  # a torn last row is allowed: resume drops it
        trial["checkpoint"] = _newest_intact(d)
        trial["rows_on_disk"] = len(rows(d)) if (d / "metrics.csv").exists() else 0
        if proc.returncode == 0:
            trial |= {"outcome": "finished before the kill", "ok": True}
        elif trial["checkpoint"] is None:  # resume starts the run over from iteration 0
            ok, what = _resume_and_compare(d, ref)
            trial |= {"outcome": "killed before the first checkpoint, started over, " + what, "ok": ok}
        else:
            ok, what = _resume_and_compare(d, ref)
            trial |= {"outcome": "resumed, " + what, "ok": ok and clean_metrics(d)}
        out.append(trial)
        print(f"  kill {i}: {trial}", flush=True)
        shutil.rmtree(d, ignore_errors=True)
    return out


def signal_trials(work: Path, n: int, ref: dict[str, Any], iterations: int, rng: random.Random) -> list[dict]:
    """SIGINT/SIGTERM at a random moment or from the callback; see the module docstring."""
    out = []
    for i in range(n):
        sig = (signal.SIGTERM, signal.SIGINT)[i % 2]
        d = work / f"signal{i}"
        from_callback = i % 3 == 0
        if from_callback:
            at = rng.randrange(0, iterations - 1)
            proc = _train_proc(
                run_config(d, iterations), f"lambda it, row: os.kill(os.getpid(), {int(sig)}) if it == {at} else None"
            )
            where = f"callback after iteration {at + 1}"
        else:
            proc = _train_proc(run_config(d, iterations))
            where = _random_moment(d, proc, ref, rng)
            proc.send_signal(sig)
        _, err = proc.communicate()
        n_rows = len(rows(d)) if (d / "metrics.csv").exists() else 0
        ck = _newest_intact(d)
        trial = {"trial": i, "signal": signal.Signals(sig).name, "when": where, "exit": proc.returncode}
        trial |= {"rows": n_rows, "checkpoint": ck, "traceback": "Traceback" in err}
        finished = proc.returncode == 0 and n_rows == iterations
        trial["checkpointed"] = ck == n_rows and proc.returncode in (0, 130) and not trial["traceback"]
        if trial["checkpointed"] and not finished:
            ok, what = _resume_and_compare(d, ref)
            trial |= {"resumed": what, "ok": ok}
        else:
            trial |= {"resumed": "finished before the signal" if finished else "-", "ok": trial["checkpointed"]}
        out.append(trial)
        print(f"  signal {i}: {trial}", flush=True)
        shutil.rmtree(d, ignore_errors=True)
    return out


def _flip(path: Path, bits: int, seed: int) -> None:
    data = bytearray(path.read_bytes())
    for pos in random.Random(seed).sample(range(len(data) * 8), bits):
        data[pos // 8] ^= 1 << (pos % 8)
    path.write_bytes(bytes(data))


def _ck(d: Path, it: int) -> Path:
    return d / "checkpoints" / f"ckpt_{it:08d}.msgpack"


def corruption_cases(work: Path) -> list[dict]:
    """Each damage applied to a copy of an interrupted run (checkpoints 2, 3, 4 of 6), then `proxrl resume`."""
    from proxrl.config import from_dict

    base = work / "base"
    cfg = run_config(base, 6)
    cfg |= {"checkpoint_every": 1, "ppo": cfg["ppo"] | {"num_steps": 64}, "total_steps": 6 * 2 * 64}
    proc = _train_proc(cfg, "lambda it, row: os.kill(os.getpid(), signal.SIGTERM) if it == 3 else None")
    _, err = proc.communicate()
    if proc.returncode != 130:
        raise RuntimeError(f"the base run failed:\n{err[-2000:]}")
    other = work / "other"
    ocfg = run_config(other, 1) | {"env": "InvertedPendulum-v5", "total_steps": 256}
    proc = _train_proc(ocfg)
    proc.communicate()
    from_dict(cfg)  # checked

    def torn(d: Path) -> None:
        with open(d / "metrics.csv", "a") as fh:
            fh.write("1280,5,0.1")  # a row cut by a kill mid-write (5 written after checkpoint 4)

    cases = {
        "truncated": lambda d: _ck(d, 4).write_bytes(_ck(d, 4).read_bytes()[:5000]),
        "bit-flipped (8 bits)": lambda d: _flip(_ck(d, 4), 8, 0),
        "empty": lambda d: _ck(d, 4).write_bytes(b""),
        "garbage": lambda d: _ck(d, 4).write_bytes(random.Random(1).randbytes(20000)),
        "pickle": lambda d: _ck(d, 4).write_bytes(b"\x80\x04\x95\x0b\x00\x00\x00\x00\x00\x00\x00}\x94K\x01K\x02s."),
        "foreign (another run's checkpoint)": lambda d: shutil.copy(_ck(other, 1), _ck(d, 5)),
        "stray newer file": lambda d: _ck(d, 9999).write_text("stray\n"),
        "missing config.json": lambda d: (d / "config.json").unlink(),
        "torn metrics row": torn,
        "no intact checkpoint": lambda d: [_ck(d, i).write_bytes(b"\x00" * 100) for i in (2, 3, 4)],
    }
    out = []
    for name, damage in cases.items():
        d = work / "case"
        shutil.rmtree(d, ignore_errors=True)
        shutil.copytree(base, d)
        damage(d)
        got = _cli("resume", str(d))
        lines = [ln for ln in got.stderr.splitlines() if ln.startswith("proxrl:")]
        outcome = {0: "fell back / resumed", 2: "refused"}.get(got.returncode, f"exit {got.returncode}")
        rec = {"case": name, "exit": got.returncode, "outcome": outcome, "message": lines[0] if lines else ""}
        rec["traceback"] = "Traceback" in got.stderr
        rec["metrics_clean"] = clean_metrics(d)
        rec["files_kept"] = sorted(p.name for p in (d / "checkpoints").iterdir() if ".corrupt-" in p.name)
        rec["ok"] = (got.returncode == 2 or (got.returncode == 0 and bool(lines) or name == "torn metrics row")) and (
            not rec["traceback"]
        )
        out.append(rec)
        print(f"  {name}: {outcome}: {rec['message'][:200]}", flush=True)
    return out


FUZZ: list[list[str]] = [
    *[["train", "--total-steps", v] for v in ("0", "-1", "abc", "1.5", "nan", "", "10")],
    *[["train", "--num-envs", v] for v in ("0", "-3", "x", "2.5", "")],
    *[["train", "--seed", v] for v in ("-1", "2147483648", "seed", "1e-3")],
    *[["train", "--num-seeds", v] for v in ("0", "-2", "two")],
    *[["train", "--env", v] for v in ("", "NoSuchEnv-v0", "hopper", "Hopper-v99")],
    *[["train", "--algo", v] for v in ("sac", "PPO", "")],
    *[["train", "--env-backend", v] for v in ("mjx", "")],
    *[["train", "--env-processes", v] for v in ("0", "-1", "3")],
    *[["train", "--ppo.learning-rate", v] for v in ("0", "-1e-3", "nan", "inf", "fast")],
    *[["train", "--ppo.num-steps", v] for v in ("0", "-64")],
    *[["train", "--ppo.num-minibatches", v] for v in ("0", "7", "1024")],
    *[["train", "--ppo.num-epochs", v] for v in ("0", "-1")],
    *[["train", "--ppo.gamma", v] for v in ("1.5", "-0.1", "nan")],
    *[["train", "--ppo.gae-lambda", v] for v in ("2", "-1")],
    *[["train", "--ppo.clip-coef", v] for v in ("0", "-0.2")],
    *[["train", "--ppo.max-grad-norm", v] for v in ("0", "inf")],
    *[["train", "--ppo.ent-coef", v] for v in ("nan", "inf")],
    *[["train", "--ppo.optimizer", v] for v in ("adamw",)],
    *[["train", "--policy.hidden-sizes", v] for v in ("0", "-64", "a")],
    *[["train", "--policy.activation", v] for v in ("gelu",)],
    *[["train", "--policy.log-std-init", v] for v in ("nan", "inf")],
    *[["train", "--clip-obs", v] for v in ("0", "-10", "nan")],
    *[["train", "--checkpoint-every", v] for v in ("-1", "1.5")],
    *[["train", "--checkpoint-seconds", v] for v in ("-1", "nan", "inf", "soon")],
    *[["train", "--keep-checkpoints", v] for v in ("0", "-1")],
    *[["train", "--nonfinite", v] for v in ("ignore",)],
    *[["train", "--proximity.statistic", v] for v in ("entropyy", "")],
    *[["train", "--proximity.distance", v] for v in ("l3",)],
    *[["train", "--proximity.anchor", v] for v in ("none",)],
    *[["train", "--proximity.decay", v] for v in ("1.5", "-0.5")],
    *[["train", "--proximity.k", v] for v in ("-1", "nan")],
    *[["train", "--proximity.magnitude", v] for v in ("huge",)],
    *[["train", "--no-such-flag", "1"]],
    *[["resume", v] for v in ("/nonexistent/run", "")],
    ["resume", "{tmp}/run", "--checkpoint", "/nonexistent/ckpt_00000001.msgpack"],
    ["resume", "{tmp}/run", "--checkpoint", "{tmp}/garbage.msgpack"],
    *[["eval", v] for v in ("/nonexistent/run",)],
    ["eval", "{tmp}/run", "--episodes", "0"],
    ["eval", "{tmp}/run", "--episodes", "-3"],
    ["sweep", "/nonexistent/spec.toml"],
    ["sweep", "{tmp}/bad.toml"],
    ["sweep", "{tmp}/spec.toml", "--backend", "slurm"],
    ["sweep", "{tmp}/spec.toml", "--workers", "0"],
]
BASE = ["--env", "CartPole-v1", "--total-steps", "128", "--num-envs", "2", "--ppo.num-steps", "64"]
BASE += ["--ppo.num-minibatches", "2", "--ppo.num-epochs", "1", "--no-progress", "--no-tensorboard"]


def _message(text: str) -> str:
    """The error line of proxrl's output, or tyro's error box as ``title: first sentence``."""
    for line in text.splitlines():
        if line.startswith("proxrl: error:"):
            return line
    parts: list[str] = []
    for line in text.splitlines():
        inner = line.strip().strip("│╭╮╰╯").strip(" ─")
        if not inner or set(inner) <= set("-─ "):  # a rule: the title and the first sentence are done
            if len(parts) > 1:
                break
            continue
        parts.append(inner)
    return f"{parts[0]}: {' '.join(parts[1:])}" if parts else ""


def cli_fuzz(work: Path) -> list[dict]:
    """Each invalid command line in-process through ``proxrl.cli.main``: refused, one message, no traceback."""
    from proxrl.cli import main

    with contextlib.redirect_stdout(io.StringIO()):
        main(["train", *BASE, "--run-dir", str(work / "run")])  # a real run for resume/eval
    (work / "garbage.msgpack").write_bytes(b"garbage")
    (work / "bad.toml").write_text("[grid\nalgo = ")
    (work / "spec.toml").write_text('[base]\nenv = "CartPole-v1"\ntotal_steps = 128\nnum_envs = 2\n')
    out = []
    for argv in FUZZ:
        argv = [a.replace("{tmp}", str(work)) for a in argv]
        full = [argv[0], *BASE, *argv[1:]] if argv[0] == "train" else argv
        if argv[0] == "train":
            full += ["--run-dir", str(work / f"fuzz{len(out)}")]
        err, std = io.StringIO(), io.StringIO()
        traceback = None
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
            try:
                code = main(full)
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else 1
            except BaseException as e:  # noqa: BLE001 - a traceback is what the fuzz counts
                code, traceback = 1, f"{type(e).__name__}: {e}"
        text = err.getvalue() + std.getvalue()
        rec = {"argv": " ".join(argv), "exit": code, "traceback": traceback or ("Traceback" in text)}
        rec["message"] = _message(text)
        rec["silently_accepted"] = code == 0
        out.append(rec)
    return out


def summarize(results: dict[str, Any]) -> str:
    """The figures for docs/reliability.md."""
    lines = []
    if results.get("kills"):
        k = results["kills"]
        resumed = [t for t in k if t["checkpoint"] is not None and t["exit"] != 0]
        lines.append(
            f"SIGKILL: {len(k)} trials; {len(resumed)} resumed, {sum(t['ok'] for t in resumed)} of them with clean "
            f"metrics and bit-identical to the uninterrupted run; "
            f"{sum(t['checkpoint'] is None for t in k)} killed before the first checkpoint; "
            f"{sum(t['exit'] == 0 for t in k)} finished before the kill; metrics.csv clean right after the kill "
            f"in {sum(t['metrics_clean_after_kill'] for t in k)}/{len(k)} (a torn last row is dropped on resume)"
        )
        before = [t for t in k if t["checkpoint"] is None and t["exit"] != 0]
        if before:
            lines.append(f"  killed before the first checkpoint and started over: {sum(t['ok'] for t in before)} ok")
    if results.get("signals"):
        s = results["signals"]
        cb = [t for t in s if t["when"].startswith("callback")]
        lines.append(
            f"SIGINT/SIGTERM: {len(s)} trials ({len(cb)} from the callback, after the checkpoint decision); "
            f"{sum(t['checkpointed'] for t in s)} ended with a checkpoint of the last finished iteration, "
            f"{sum(t['ok'] for t in s)} ok (resumed bit-identically or finished), "
            f"{sum(t['traceback'] for t in s)} tracebacks"
        )
    if results.get("corruption"):
        c = results["corruption"]
        lines.append(f"damaged run dirs: {len(c)} cases, {sum(t['ok'] for t in c)} refused or fallen back from:")
        lines += [f"  {t['case']}: {t['outcome']} (exit {t['exit']}): {t['message']}" for t in c]
    if results.get("fuzz"):
        f = results["fuzz"]
        lines.append(
            f"CLI fuzz: {len(f)} invalid command lines; {sum(bool(t['traceback']) for t in f)} tracebacks, "
            f"{sum(t['silently_accepted'] for t in f)} silent acceptances, "
            f"{sum(not t['message'] for t in f)} without a message"
        )
        lines += [f"  ACCEPTED: {t['argv']}" for t in f if t["silently_accepted"]]
        lines += [f"  TRACEBACK: {t['argv']}: {t['traceback']}" for t in f if t["traceback"]]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kills", type=int, default=20, help="SIGKILL trials")
    ap.add_argument("--signals", type=int, default=20, help="SIGINT/SIGTERM trials")
    ap.add_argument("--iterations", type=int, default=20, help="iterations of each kill/signal trial run")
    ap.add_argument("--no-corruption", action="store_true")
    ap.add_argument("--no-fuzz", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="JSON file of every trial")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    results: dict[str, Any] = {"args": vars(args)}
    with tempfile.TemporaryDirectory(prefix="proxrl-reliability-") as tmp:
        work = Path(tmp)
        if not args.no_fuzz:
            (work / "fuzz").mkdir()
            results["fuzz"] = cli_fuzz(work / "fuzz")
        if not args.no_corruption:
            (work / "corrupt").mkdir()
            results["corruption"] = corruption_cases(work / "corrupt")
        if args.kills or args.signals:
            ref = reference(work, args.iterations)
            results["reference_duration_s"] = ref["duration"]
            results["kills"] = kill_trials(work, args.kills, ref, args.iterations, rng)
            results["signals"] = signal_trials(work, args.signals, ref, args.iterations, rng)
    results["summary"] = summarize(results)
    print(results["summary"])
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(results, indent=2, default=str) + "\n")
    return results


if __name__ == "__main__":
    main()
