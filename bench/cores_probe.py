"""Probe: does this machine's second core run a second job as fast as the first? (docs/performance.md)

    .venv/bin/python bench/cores_probe.py --rounds 3 --out results/bench/cores.md

For three kinds of single-threaded work it times one process alone, then two identical processes
started together, and reports the ratio of wall times (1.00: the second core is a full core; 2.00:
the two processes share one). The work:

* **python**: a fixed pure-Python integer loop (the interpreter, no floating point);
* **mujoco**: ``mj_step`` of Gymnasium's Hopper-v5 model with random controls (what env stepping is);
* **matmul**: float32 64x64 matrix products in NumPy at one BLAS thread (what a small MLP's
  forward and backward pass are).

On a virtual machine whose two cores are two hyperthreads of one physical core, integer work can
scale while floating-point work does not; that decides whether ``env_processes=2`` or two
single-core runs side by side can gain anything. Run it alone on the machine.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

WORK = {
    "python": "s = 0\nfor i in range(20_000_000):\n    s += i\n",
    "mujoco": (
        "import mujoco, numpy as np, gymnasium as gym\n"
        "env = gym.make('Hopper-v5').unwrapped\n"
        "m, d = env.model, env.data\n"
        "rng = np.random.default_rng(0)\n"
        "ctrl = rng.uniform(-1, 1, (2000, m.nu))\n"
        "for i in range(60_000):\n"
        "    d.ctrl[:] = ctrl[i % 2000]\n"
        "    mujoco.mj_step(m, d)\n"
        "    if i % 1000 == 999:\n"
        "        mujoco.mj_resetData(m, d)\n"
    ),
    "matmul": (
        "import numpy as np\n"
        "a = np.random.default_rng(0).standard_normal((64, 64)).astype(np.float32)\n"
        "b = a.copy()\n"
        "for _ in range(150_000):\n"
        "    b = np.tanh(a @ b)\n"
    ),
}


def timed(code: str, copies: int) -> float:
    """Wall seconds for ``copies`` processes running ``code``, started together, to all finish."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    t = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env) for _ in range(copies)]
    codes = [p.wait() for p in procs]
    if any(codes):
        raise SystemExit(f"a probe process failed: exit codes {codes}")
    return time.perf_counter() - t


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--kinds", nargs="+", choices=list(WORK), default=list(WORK))
    p.add_argument("--out", type=Path, default=None, help="also write the table to this markdown file")
    args = p.parse_args()
    started = dt.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
    load = os.getloadavg()[0]
    rows = []
    for kind in args.kinds:
        alone, two = [], []
        for r in range(args.rounds):
            alone.append(timed(WORK[kind], 1))
            two.append(timed(WORK[kind], 2))
            print(f"{kind} round {r + 1}: alone {alone[-1]:.2f} s, two at once {two[-1]:.2f} s", flush=True)
        ratios = [b / a for a, b in zip(alone, two, strict=True)]
        rows.append((kind, statistics.median(alone), statistics.median(two), ratios))
    lines = [
        "# Does the second core run a second job as fast? (bench/cores_probe.py)",
        "",
        f"Command: `.venv/bin/python bench/cores_probe.py --rounds {args.rounds}"
        + (f" --out {args.out}`" if args.out else "`")
        + f". Started {started} (machine clock); 1-minute load average before: {load:.2f}; "
        f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, Python {platform.python_version()}.",
        "",
        "Wall seconds of one process alone and of two identical ones started together (medians over rounds);",
        "the ratio is two-at-once over alone per round, then median (min-max): 1.00 means the second core",
        "is a full core, 2.00 that the two processes share one.",
        "",
        "| work | alone s | two at once s | ratio |",
        "|---|---|---|---|",
    ]
    for kind, a, b, ratios in rows:
        lines.append(
            f"| {kind} | {a:.2f} | {b:.2f} | {statistics.median(ratios):.2f} ({min(ratios):.2f}-{max(ratios):.2f}) |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
