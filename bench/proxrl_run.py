"""proxrl training throughput: ``proxrl.train.train(TrainConfig(...))`` for N steps.

    .venv/bin/python bench/proxrl_run.py --algo ppo --num-envs 8 --num-steps 256 --steps 40960
    .venv/bin/python bench/proxrl_run.py --algo pc-ppo --update exact

Progress bar off, no run_dir (nothing written, no TensorBoard, no checkpoints) unless ``--run-dir``
(a temporary run directory as a user's run writes it: metrics.csv and TensorBoard every iteration,
a checkpoint every ``--checkpoint-every`` iterations and at the end; removed afterwards), proxrl's
defaults otherwise (32 minibatches, so 64 samples each at a batch of 2048; 10 epochs; obs and reward
normalisation on). Per-iteration timestamps come from ``train``'s ``callback(iteration, row)``
(``row['charts/time']``, seconds since the training loop started). The first iteration includes
the XLA compilation of the policy and of the update, so steps/s is reported both without it
("steady") and with it ("incl. compile").

The update's share is measured by wrapping the jitted update that ``proxrl.train`` builds
(``proxrl.train.make_update`` is patched in this process only, to time each call to completion);
rollout = iteration time - update time. Inside the rollout, the env step (with env processes: its two
parts, stepping the trainer's own envs and then waiting for the worker), the policy call, the running
normalisation and the finite checks are timed too. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time

T_PROCESS = time.perf_counter()
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import emit, loadavg, peak_rss_mib  # noqa: E402


def children_cpu_s() -> float:
    """CPU seconds used so far by this process's live children (env worker processes), from /proc
    (0 where /proc is missing): ``time.process_time()`` counts only this process."""
    total = 0.0
    try:
        tick = os.sysconf("SC_CLK_TCK")
        for task in os.listdir(f"/proc/{os.getpid()}/task"):
            with open(f"/proc/{os.getpid()}/task/{task}/children") as fh:
                for pid in fh.read().split():
                    with open(f"/proc/{pid}/stat") as st:
                        fields = st.read().rsplit(")", 1)[1].split()
                    total += (int(fields[11]) + int(fields[12])) / tick  # utime, stime
    except OSError:
        pass
    return total


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--algo", choices=("ppo", "pc-ppo"), default="ppo")
    p.add_argument("--update", choices=("fast", "exact"), default="fast", help="PC-PPO update (ignored for ppo)")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--num-steps", type=int, default=256, help="steps per env per rollout")
    p.add_argument("--steps", type=int, default=40960, help="total env steps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-seeds", type=int, default=1, help="seeds trained together in this process")
    p.add_argument("--env-backend", default="gymnasium", choices=("gymnasium", "gymnasium-sync", "envpool"))
    p.add_argument("--env-processes", type=int, default=1, help="processes that step the envs")
    p.add_argument("--no-phases", action="store_true", help="do not time the update separately")
    p.add_argument(
        "--run-dir", action="store_true", help="write a real (temporary) run dir: CSV, TensorBoard, checkpoints"
    )
    p.add_argument("--checkpoint-every", type=int, default=50, help="iterations between checkpoints with --run-dir")
    args = p.parse_args()

    load_before = loadavg()
    import importlib

    import gymnasium
    import jax
    import mujoco

    import proxrl

    # proxrl/__init__ re-exports the function ``train``, which shadows the submodule attribute
    ptrain = importlib.import_module("proxrl.train")
    from proxrl.config import PPOConfig, TrainConfig

    made: list = []  # the vector env train() made (to report env workers relieved for lack of a core)
    update_times: list[float] = []
    # cumulative s in env.step / policy call / writes; with env processes, of env.step: stepping the trainer's
    # own envs ("local") and then waiting for the worker ("wait")
    # "norm": the running normalisation of observations and rewards; "checks": the finite checks of a step
    inner = {"env": 0.0, "policy": 0.0, "logging": 0.0, "local": 0.0, "wait": 0.0, "norm": 0.0, "checks": 0.0}
    marks: list[dict[str, float]] = []  # ``inner`` at the end of each iteration
    if not args.no_phases:
        make_update = ptrain.make_update

        def timed_make_update(*a, **k):
            update = make_update(*a, **k)

            def timed(learner, rollout):
                t = time.perf_counter()
                out = jax.block_until_ready(update(learner, rollout))
                update_times.append(time.perf_counter() - t)
                return out

            return timed

        ptrain.make_update = timed_make_update

        # inside the rollout: time env.step and the policy call (single-seed runs use rollout.act)
        import numpy as np

        import proxrl.rollout as prollout

        make_vec_env, act = ptrain.build_vec_env, prollout.act

        def timed_make_vec_env(*a, **k):
            envs = make_vec_env(*a, **k)
            step = envs.step

            def timed_step(actions):
                t = time.perf_counter()
                out = step(actions)
                inner["env"] += time.perf_counter() - t
                return out

            envs.step = timed_step
            if hasattr(envs, "_check_starved"):  # a ProcessVectorEnv: its own timers of each step's two parts
                check = envs._check_starved

                def timed_check(local_s, wait_s):
                    inner["local"] += local_s
                    inner["wait"] += wait_s
                    return check(local_s, wait_s)

                envs._check_starved = timed_check
            made.append(envs)
            return envs

        def timed_act(*a):
            t = time.perf_counter()
            out = np.asarray(act(*a))
            inner["policy"] += time.perf_counter() - t
            return out

        ptrain.build_vec_env, prollout.act = timed_make_vec_env, timed_act

        def timed_as(key, f):
            def wrapper(*a, **k):
                t = time.perf_counter()
                out = f(*a, **k)
                inner[key] += time.perf_counter() - t
                return out

            return wrapper

        C = prollout.Collector
        C._norm_obs, C._norm_reward = timed_as("norm", C._norm_obs), timed_as("norm", C._norm_reward)
        prollout.check_finite_step = timed_as("checks", prollout.check_finite_step)

        # with --run-dir: the metrics row (CSV + TensorBoard) and the checkpoint writes (of proxrl.loop)
        import proxrl.loop as ploop

        log, save = ploop.RunLogger.log, ploop.save_checkpoint

        def timed(f):
            def wrapper(*a, **k):
                t = time.perf_counter()
                out = f(*a, **k)
                inner["logging"] += time.perf_counter() - t
                return out

            return wrapper

        ploop.RunLogger.log, ploop.save_checkpoint = timed(log), timed(save)

    cfg = TrainConfig(
        env=args.env,
        algo=args.algo,
        seed=args.seed,
        num_seeds=args.num_seeds,
        env_backend=args.env_backend,
        env_processes=args.env_processes,
        total_steps=args.steps,
        num_envs=args.num_envs,
        run_dir=tempfile.mkdtemp(prefix="proxrl-bench-run-") if args.run_dir else None,
        progress=False,
        tensorboard=args.run_dir,
        checkpoint_every=args.checkpoint_every,
        ppo=PPOConfig(num_steps=args.num_steps),
        update=args.update,
    )
    t_imports = time.perf_counter() - T_PROCESS
    times: list[float] = []  # row['charts/time'] at the end of each iteration
    walls: list[float] = []  # perf_counter at the callback
    cpus: list[float] = []  # process CPU time (all threads) at the callback
    worker_cpus: list[float] = []  # the env workers' CPU time at the callback

    def callback(iteration: int, row: dict[str, float]) -> None:
        if row.get("seed", args.seed) != args.seed:  # one record per iteration, not per seed
            return
        times.append(float(row["charts/time"]))
        marks.append(dict(inner))
        walls.append(time.perf_counter())
        worker_cpus.append(children_cpu_s())
        cpus.append(time.process_time() + worker_cpus[-1])

    t0 = time.perf_counter()
    ptrain.train(cfg, callback=callback)
    t1 = time.perf_counter()
    if cfg.run_dir is not None:
        shutil.rmtree(cfg.run_dir, ignore_errors=True)

    batch = cfg.batch_size * cfg.num_seeds  # env steps per iteration, all seeds
    n_iter = len(times)
    steps = n_iter * batch
    iter_s = [times[0]] + [b - a for a, b in zip(times, times[1:], strict=False)]
    steady_iter = statistics.median(iter_s[1:]) if n_iter > 1 else float("nan")
    steady_wall = times[-1] - times[0]
    setup_s = (walls[0] - t0) - times[0]  # train() call to loop start: env creation, init, reset
    rec = {
        "contender": (
            f"proxrl {'PPO' if args.algo == 'ppo' else 'PC-PPO ' + args.update} {args.num_envs}x{args.num_steps}"
            + (f" x {args.num_seeds} seeds" if args.num_seeds > 1 else "")
            + (f" {args.env_backend}" if args.env_backend != "gymnasium" else "")
            + (f" {args.env_processes} env processes" if args.env_processes > 1 else "")
            + (f" run dir (ckpt every {args.checkpoint_every})" if args.run_dir else "")
        ),
        "kind": "proxrl",
        "env": args.env,
        "algo": args.algo,
        "update": args.update if args.algo == "pc-ppo" else None,
        "num_envs": args.num_envs,
        "num_seeds": args.num_seeds,
        "env_backend": args.env_backend,
        "env_processes": args.env_processes,
        "num_steps": args.num_steps,
        "iterations": n_iter,
        "steps": steps,
        "sps": (steps - batch) / steady_wall if n_iter > 1 else float("nan"),
        "sps_incl_compile": steps / times[-1],
        "cpu_s": cpus[-1] - cpus[0],  # CPU seconds of iterations 2..n, all threads
        "sps_cpu": (steps - batch) / (cpus[-1] - cpus[0]) if n_iter > 1 else float("nan"),
        "cores_used": (cpus[-1] - cpus[0]) / steady_wall if n_iter > 1 else float("nan"),
        "worker_cpu_s": worker_cpus[-1] - worker_cpus[0],  # iterations 2..n
        "wall_s": times[-1],
        "train_call_s": t1 - t0,
        "first_iter_s": times[0],
        "steady_iter_s": steady_iter,
        "compile_s": times[0] - steady_iter,
        "setup_s": setup_s,
        "import_s": t_imports,
        "process_s": t1 - T_PROCESS,
        "peak_rss_mib": peak_rss_mib(),
        "loadavg_before": load_before,
        "proxrl_file": proxrl.__file__,
        # the env worker was starved (no free core) and its envs moved into the trainer mid-run (and
        # back to the worker later: proxrl.env_workers.RETRY_WINDOWS), how often
        "env_moved_here": bool(made and getattr(made[0], "moved_here", False)),
        "env_moves_here": int(getattr(made[0], "moves_here", 0)) if made else 0,
        "versions": {
            "proxrl": proxrl.__version__,
            "jax": jax.__version__,
            "gymnasium": gymnasium.__version__,
            "mujoco": mujoco.__version__,
        },
    }
    if update_times and len(update_times) == n_iter:
        rollout = [it - up for it, up in zip(iter_s, update_times, strict=True)]
        rec |= {
            "first_update_s": update_times[0],
            "first_rollout_s": rollout[0],
            "steady_update_s": statistics.median(update_times[1:]) if n_iter > 1 else float("nan"),
            "steady_rollout_s": statistics.median(rollout[1:]) if n_iter > 1 else float("nan"),
            # shares of the steady-state (post-first-iteration) time
            "update_s": sum(update_times[1:]),
            "rollout_s": sum(rollout[1:]),
        }
        if inner["env"] > 0 and n_iter > 1:  # steady state: iterations 2..n
            rec |= {
                "env_s": marks[-1]["env"] - marks[0]["env"],
                "policy_s": marks[-1]["policy"] - marks[0]["policy"],
                "logging_s": marks[-1]["logging"] - marks[0]["logging"],
                "env_local_s": marks[-1]["local"] - marks[0]["local"],
                "env_wait_s": marks[-1]["wait"] - marks[0]["wait"],
                "norm_s": marks[-1]["norm"] - marks[0]["norm"],
                "checks_s": marks[-1]["checks"] - marks[0]["checks"],
            }
    emit(rec)


if __name__ == "__main__":
    main()
