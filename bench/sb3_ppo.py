"""Stable-Baselines3 PPO throughput on Hopper-v5 (run with bench/.venv-sb3, see bench/setup_sb3.sh).

    bench/.venv-sb3/bin/python bench/sb3_ppo.py --steps 40960                      # 1 env x 2048
    bench/.venv-sb3/bin/python bench/sb3_ppo.py --steps 40960 --num-envs 8 --num-steps 256

Settings follow shared/research/peers-throughput.md: ``torch.set_num_threads(1)`` (the default two
OpenMP threads collapse on this 2-core shared machine), n_steps=2048, batch_size=64, n_epochs=10,
device cpu, DummyVecEnv + Monitor, SB3's defaults otherwise (no VecNormalize unless
``--vecnormalize``). The clock starts at ``learn()``. Prints one JSON line with steps/s, wall time,
the rollout/update split (rollout callbacks) and peak RSS.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

T_PROCESS = time.perf_counter()
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import emit, loadavg, peak_rss_mib, rates  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--steps", type=int, default=40960, help="total env steps")
    p.add_argument("--num-envs", type=int, default=1)
    p.add_argument("--num-steps", type=int, default=2048, help="n_steps per env per rollout")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (0 keeps torch's default)")
    p.add_argument("--vecnormalize", action="store_true", help="wrap in VecNormalize (obs and reward)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    load_before = loadavg()
    import gymnasium
    import mujoco
    import stable_baselines3
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    if args.threads > 0:
        torch.set_num_threads(args.threads)
    t_imports = time.perf_counter() - T_PROCESS

    class Phases(BaseCallback):
        """Timestamps of rollout start/end: rollout = start->end, update = end->next start (or learn end)."""

        def __init__(self) -> None:
            super().__init__()
            self.marks: list[tuple[str, float]] = []

        def _on_rollout_start(self) -> None:
            self.marks.append(("start", time.perf_counter()))

        def _on_rollout_end(self) -> None:
            self.marks.append(("end", time.perf_counter()))

        def _on_step(self) -> bool:
            return True

    env = make_vec_env(args.env, n_envs=args.num_envs, seed=args.seed, vec_env_cls=DummyVecEnv)
    if args.vecnormalize:
        env = VecNormalize(env)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=args.num_steps,
        batch_size=64,
        n_epochs=10,
        device="cpu",
        seed=args.seed,
        verbose=0,
    )
    cb = Phases()
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=args.steps, callback=cb)
    t1, cpu = time.perf_counter(), time.process_time() - c0
    env.close()

    rollout_s = update_s = 0.0
    marks = cb.marks + [("start", t1)]
    for (kind_a, ta), (kind_b, tb) in zip(marks, marks[1:], strict=False):
        if kind_a == "start" and kind_b == "end":
            rollout_s += tb - ta
        elif kind_a == "end" and kind_b == "start":
            update_s += tb - ta
    steps = int(model.num_timesteps)
    wall = t1 - t0
    emit(
        {
            "contender": f"SB3 PPO {args.num_envs}x{args.num_steps}",
            "kind": "sb3",
            "env": args.env,
            "num_envs": args.num_envs,
            "num_steps": args.num_steps,
            "threads": torch.get_num_threads(),
            "vecnormalize": args.vecnormalize,
            **rates(steps, wall, cpu),
            "rollout_s": rollout_s,
            "update_s": update_s,
            "import_s": t_imports,
            "process_s": t1 - T_PROCESS,
            "peak_rss_mib": peak_rss_mib(),
            "loadavg_before": load_before,
            "versions": {
                "torch": torch.__version__,
                "stable_baselines3": stable_baselines3.__version__,
                "gymnasium": gymnasium.__version__,
                "mujoco": mujoco.__version__,
            },
        }
    )


if __name__ == "__main__":
    main()
