"""Bare simulator throughput: proxrl's own vector env stepped with pre-sampled random actions.

    .venv/bin/python bench/sim.py --env Hopper-v5 --num-envs 8 --steps 40960

Uses ``proxrl.envs.make_vec_env`` (gymnasium SyncVectorEnv, SAME_STEP autoreset), so this is the
ceiling for proxrl's rollout: no policy, no normalisation, no buffers. Prints one JSON line; steps
count every env in the vector (``num_envs`` per ``step`` call), as the trainers do.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import emit, loadavg, peak_rss_mib, rates  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--steps", type=int, default=40960, help="total env steps (all envs together)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--env-backend", default="gymnasium", choices=("gymnasium", "gymnasium-sync", "envpool"))
    p.add_argument("--processes", type=int, default=1, help="processes that step the envs")
    args = p.parse_args()

    import numpy as np

    import proxrl
    from proxrl.envs import make_vec_env

    load_before = loadavg()
    envs = make_vec_env(args.env, args.num_envs, args.env_backend, args.processes)
    space = envs.single_action_space
    n_calls = max(1, args.steps // args.num_envs)
    rng = np.random.default_rng(args.seed)
    actions = rng.uniform(space.low, space.high, size=(n_calls, args.num_envs) + space.shape).astype(space.dtype)
    envs.reset(seed=args.seed)
    episodes = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(n_calls):
        _, _, term, trunc, _ = envs.step(actions[i])
        episodes += int(np.count_nonzero(term | trunc))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    envs.close()
    steps = n_calls * args.num_envs
    emit(
        {
            "contender": f"sim {args.num_envs} envs"
            + ("" if args.env_backend == "gymnasium" else f" {args.env_backend}")
            + (f" {args.processes} env processes" if args.processes > 1 else ""),
            "kind": "sim",
            "env": args.env,
            "num_envs": args.num_envs,
            "processes": args.processes,
            **rates(steps, wall, cpu),
            "episodes": episodes,
            "mean_episode_len": steps / max(episodes, 1),
            "peak_rss_mib": peak_rss_mib(),
            "loadavg_before": load_before,
            "proxrl_file": proxrl.__file__,
        }
    )


if __name__ == "__main__":
    main()
