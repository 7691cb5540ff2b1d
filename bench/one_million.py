"""1M Hopper-v5 steps by default, end to end: the wall time of the command a user runs.

    .venv/bin/python bench/one_million.py            # -> results/bench/one_million.md

Runs ``proxrl train --env Hopper-v5 --algo ALGO --run-dir TMP --no-progress`` (everything else at its
default: 1M steps, ``env_processes="auto"``, a run directory with metrics, TensorBoard and checkpoints)
for PPO and then PC-PPO (the README's main job), each in a fresh process, one at a time, and reports
the process's wall seconds (imports, env creation and compilation included), the training loop's
seconds (``time`` of the last metrics row), the steady steps/s of the loop and the 1-minute load
average before. The run directories are removed afterwards. Run it alone on the machine.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def one(algo: str, proxrl_bin: Path, total_steps: int | None = None) -> dict[str, float | str]:
    """Train ``algo`` with the defaults (``total_steps`` if given) in a temporary run dir; return its timings."""
    tmp = Path(tempfile.mkdtemp(prefix=f"one_million_{algo}_"))
    try:
        cmd = [str(proxrl_bin), "train", "--env", "Hopper-v5", "--algo", algo, "--run-dir", str(tmp / "run")]
        cmd += ["--no-progress"] + ([] if total_steps is None else ["--total-steps", str(total_steps)])
        load = os.getloadavg()[0]
        t = time.perf_counter()
        subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t
        with (tmp / "run" / "metrics.csv").open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        steps, loop = int(float(rows[-1]["global_step"])), float(rows[-1]["time"])
        first_steps, first_time = int(float(rows[0]["global_step"])), float(rows[0]["time"])
        steady = (steps - first_steps) / (loop - first_time)
        return {"algo": algo, "steps": steps, "wall_s": wall, "loop_s": loop, "steady_sps": steady, "load1": load}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algos", nargs="+", default=["ppo", "pc-ppo"], choices=["ppo", "pc-ppo"])
    p.add_argument("--out", type=Path, default=ROOT / "results" / "bench" / "one_million.md")
    p.add_argument("--total-steps", type=int, default=None, help="for a quick check only (default: proxrl's 1M)")
    args = p.parse_args()
    proxrl_bin = Path(sys.executable).with_name("proxrl")
    started = dt.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
    results = []
    for algo in args.algos:
        r = one(algo, proxrl_bin, args.total_steps)
        print(f"{algo}: {r['steps']:,} steps, process {r['wall_s']:.0f} s, loop {r['loop_s']:.0f} s", flush=True)
        results.append(r)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    lines = [
        "# 1M Hopper-v5 steps by default, end to end",
        "",
        f"Command: `.venv/bin/python bench/one_million.py` (commit {commit.stdout.strip() or '?'}), started {started}"
        f" (machine clock); {os.cpu_count()} cores. Each row is `proxrl train --env Hopper-v5 --algo ALGO --run-dir"
        ' TMP --no-progress` with every other setting at its default (1M steps, `env_processes="auto"`, a run'
        " directory with metrics, TensorBoard and checkpoints), one at a time in a fresh process.",
        "",
        "| algo | env steps | process wall s (imports, setup, compile included) | training loop s | "
        "steady steps/s (after iteration 1) | load before |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['algo']} | {r['steps']:,} | {r['wall_s']:.1f} | {r['loop_s']:.1f} | {r['steady_sps']:,.0f} | "
            f"{r['load1']:.2f} |"
        )
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
