"""Bare stepping speed of proxrl's fast vector step against Gymnasium's SyncVectorEnv, per task.

    .venv/bin/python bench/fast_step.py --rounds 3 --out results/bench/fast_step.md

For each task of ``proxrl.fast_mujoco.TASKS``: ``make_vec_env(id, 8)`` (the fast step) and
``make_vec_env(id, 8, "gymnasium-sync")`` (SyncVectorEnv), each reset with seed 0 and stepped with
the same pre-drawn uniform actions in [-0.3, 0.3] (``--steps`` vector steps), alternating, for
``--rounds`` rounds; reports steps/s (best of the rounds, least disturbed by neighbours) and the
ratio. Both produce the same observations and rewards (tests/test_fast_mujoco.py).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import time
from pathlib import Path

import numpy as np

from proxrl.envs import make_vec_env
from proxrl.fast_mujoco import TASKS


def steps_per_second(env_id: str, backend: str, steps: int, n: int = 8) -> float:
    envs = make_vec_env(env_id, n, backend)
    envs.reset(seed=0)
    dim = envs.single_action_space.shape[0]
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (steps, n, dim)).astype(np.float32)
    t = time.perf_counter()
    for a in actions:
        envs.step(a)
    rate = steps * n / (time.perf_counter() - t)
    envs.close()
    return rate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=500, help="vector steps per measurement")
    p.add_argument("--out", type=Path, default=None, help="write a Markdown table here")
    args = p.parse_args()
    started = dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    load = os.getloadavg()[0]
    rows = []
    for env_id in TASKS:
        best = {"gymnasium": 0.0, "gymnasium-sync": 0.0}
        for _ in range(args.rounds):
            for backend in best:
                best[backend] = max(best[backend], steps_per_second(env_id, backend, args.steps))
        ratio = best["gymnasium"] / best["gymnasium-sync"]
        rows.append(f"| {env_id} | {best['gymnasium']:,.0f} | {best['gymnasium-sync']:,.0f} | {ratio:.2f}× |")
        print(rows[-1], flush=True)
    if args.out is not None:
        lines = [
            "# proxrl's fast vector step vs Gymnasium's SyncVectorEnv (8 envs, bare stepping)",
            "",
            f"Command: `.venv/bin/python bench/fast_step.py --rounds {args.rounds} --steps {args.steps} "
            f"--out {args.out}`; {started}; {os.cpu_count()} cores; 1-minute load average at the start "
            f"{load:.2f}. Steps/s: best of {args.rounds} rounds of "
            f"{args.steps} vector steps with uniform random actions in [-0.3, 0.3].",
            "",
            "| task | fast step steps/s | SyncVectorEnv steps/s | ratio |",
            "|---|---|---|---|",
            *rows,
        ]
        args.out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
