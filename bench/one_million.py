"""1M Hopper-v5 steps by default, end to end: the wall time of the command a user runs.

    .venv/bin/python bench/one_million.py            # -> results/bench/one_million.md

Runs ``proxrl train --env Hopper-v5 --algo ALGO --run-dir TMP --no-progress`` (everything else at its
default: 1M steps, ``env_processes="auto"``, a run directory with metrics, TensorBoard and checkpoints)
for PPO and then PC-PPO (the README's main job), each in a fresh process, one at a time, and reports
the process's wall seconds (imports, env creation and compilation included), the training loop's
seconds (``time`` of the last metrics row), the steady steps/s of the loop and the 1-minute load
average before, and whether the run kept its env worker process (``env_processes="auto"`` gives a lone run 2
here; the trainer moves the worker's envs into its own process when two windows of 256 steps in a row
waited longer for the worker than they stepped their own envs, and gives them back after 16 windows or
more: proxrl.env_workers; until 2026-12-21 it kept them for good, the rows "given up" of that time).
The run directories are removed afterwards. Run it alone on the machine.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import datetime as dt
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


SPIN = "import sys, time\nend = time.perf_counter() + float(sys.argv[1])\nwhile time.perf_counter() < end:\n    pass"


def one(
    algo: str, proxrl_bin: Path, total_steps: int | None = None, spell: tuple[float, float] | None = None
) -> dict[str, float | str]:
    """Train ``algo`` with the defaults (``total_steps`` if given) in a temporary run dir; return its timings.
    ``spell=(at, seconds)``: ``at`` seconds after the start, another process spins a core for ``seconds``
    (a short spell of a busy machine, to see what it costs the run)."""
    tmp = Path(tempfile.mkdtemp(prefix=f"one_million_{algo}_"))
    try:
        cmd = [str(proxrl_bin), "train", "--env", "Hopper-v5", "--algo", algo, "--run-dir", str(tmp / "run")]
        cmd += ["--no-progress"] + ([] if total_steps is None else ["--total-steps", str(total_steps)])
        load = os.getloadavg()[0]
        t = time.perf_counter()
        train = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if spell is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                train.wait(timeout=spell[0])
            if train.poll() is None:
                subprocess.run([sys.executable, "-c", SPIN, str(spell[1])], check=True)
        stderr = train.communicate()[1]
        wall = time.perf_counter() - t
        if train.returncode != 0:
            sys.stderr.write(stderr)
            raise subprocess.CalledProcessError(train.returncode, cmd)
        sys.stderr.write(stderr)
        # the starved-worker check (proxrl.env_workers) moved the worker's envs into the trainer's process
        moved = "got no core of its own" in stderr
        with (tmp / "run" / "metrics.csv").open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        steps, loop = int(float(rows[-1]["global_step"])), float(rows[-1]["time"])
        first_steps, first_time = int(float(rows[0]["global_step"])), float(rows[0]["time"])
        steady = (steps - first_steps) / (loop - first_time)
        return {
            "algo": algo,
            "steps": steps,
            "wall_s": wall,
            "loop_s": loop,
            "steady_sps": steady,
            "load1": load,
            # proxrl before 4ea6fc0 closed the worker for good at the first move ("... from now on")
            "worker": ("given up (no core)" if "from now on" in stderr else "relieved for a while (no core)")
            if moved
            else "kept",
            "spell": "" if spell is None else f"{spell[1]:g} s at {spell[0]:g} s",
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


FIELDS = ["started", "commit", "algo", "steps", "wall_s", "loop_s", "steady_sps", "worker", "load1", "spell"]


def report(rows: list[dict]) -> str:
    """The markdown table of every run in ``rows`` (one_million.csv: each invocation adds its runs)."""
    lines = [
        "# 1M Hopper-v5 steps by default, end to end",
        "",
        "Command: `.venv/bin/python bench/one_million.py` (each invocation adds its runs to one_million.csv and"
        " rewrites this table from it). Each row is `proxrl train --env Hopper-v5 --algo ALGO --run-dir TMP"
        ' --no-progress` with every other setting at its default (1M steps, `env_processes="auto"`, a run'
        " directory with metrics, TensorBoard and checkpoints), one at a time in a fresh process, on this"
        f" {os.cpu_count()}-core machine.",
        "",
        "| started | commit | algo | env steps | process wall s (imports, setup, compile included) | "
        "training loop s | steady steps/s (after iteration 1) | env worker process | load before | "
        "a core taken for |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['started']} | {r['commit']} | {r['algo']} | {int(r['steps']):,} | {float(r['wall_s']):.1f} | "
            f"{float(r['loop_s']):.1f} | {float(r['steady_sps']):,.0f} | {r['worker']} | {float(r['load1']):.2f} | "
            f"{r.get('spell') or '-'} |"
        )
    lines += [
        "",
        "Env worker process: *kept*, the worker stepped its envs the whole run; *relieved for a while*, the"
        " starved check (proxrl.env_workers) moved its envs into the trainer at least once (each time"
        " they go back to the worker after a wait); *given up*, the rows of proxrl before 2026-12-21 14:40"
        " UTC, whose first move closed the worker for good. The same numbers in every case. *A core taken"
        " for*: `--spell AT SECONDS`, another process spun a core for SECONDS from AT seconds after the start"
        " (a short spell of a busy machine). *commit*: that of the proxrl package the run imported.",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algos", nargs="+", default=["ppo", "pc-ppo"], choices=["ppo", "pc-ppo"])
    p.add_argument("--out", type=Path, default=ROOT / "results" / "bench" / "one_million.md")
    p.add_argument("--total-steps", type=int, default=None, help="for a quick check only (default: proxrl's 1M)")
    p.add_argument(
        "--spell",
        nargs=2,
        type=float,
        metavar=("AT", "SECONDS"),
        default=None,
        help="another process spins a core for SECONDS, AT seconds after each run starts",
    )
    args = p.parse_args()
    proxrl_bin = Path(sys.executable).with_name("proxrl")
    started = dt.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
    results: list[dict] = []
    for algo in args.algos:
        r = one(algo, proxrl_bin, args.total_steps, None if args.spell is None else tuple(args.spell))
        print(f"{algo}: {r['steps']:,} steps, process {r['wall_s']:.0f} s, loop {r['loop_s']:.0f} s", flush=True)
        results.append(r)
    # the proxrl the runs imported (PYTHONPATH may point at another checkout)
    spec = importlib.util.find_spec("proxrl")
    where = Path(spec.origin).parent if spec and spec.origin else ROOT
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=where, capture_output=True, text=True)
    history = args.out.with_suffix(".csv")
    old = list(csv.DictReader(history.open(newline=""))) if history.exists() else []
    new = [{"started": started, "commit": commit.stdout.strip() or "?"} | r for r in results]
    with history.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(old + new)
    args.out.write_text(report(old + new))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
