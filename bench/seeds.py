"""Many seeds: N seeds in one process (``num_seeds``, vmapped) vs N sequential runs vs one process per core.

    .venv/bin/python bench/seeds.py --rounds 3          # ~10 min on the 2-core machine

What a user who wants N seeds of PPO on Hopper-v5 (8 envs x 256 steps each) can do:

* **sequential**: N single-seed runs one after the other. Its throughput is that of one single-seed
  process, start-up and compilation included: N x steps / (N x process wall) = steps / wall.
* **process per core**: two single-seed processes at once (this machine has 2 cores).
* **N seeds in one process**: ``TrainConfig(num_seeds=N)``: N x 8 envs stepped by one SyncVectorEnv,
  one batched policy call per vector step and one vmapped update per iteration for all N seeds.
* **2 processes x N/2 seeds**: both.

For R rounds each contender runs once (fresh subprocesses of ``bench/proxrl_run.py``, interleaved,
persistent XLA cache off so every process compiles cold). Reported: aggregate env steps per second
over the whole wall time of the contender (start-up and compile included: what N seeds cost), the
steady-state aggregate (iteration 1 left out), and the ratio to *sequential* in the same round.
Writes ``results/bench/seeds.csv`` and ``results/bench/seeds.md``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run import BENCH, PROXRL_PY, ROOT, busy_processes, git, machine_info, mmm, source_hash  # noqa: E402

FIELDS = ["round", "contender", "processes", "seeds", "steps", "wall_s", "agg_sps", "steady_sps", "x_seq", "load1"]


def plan(steps: int, envpool: bool) -> list[tuple[str, int, int, str, int]]:
    """(name, processes, seeds per process, env backend, env processes per run)."""
    out = [
        ("sequential (1 process x 1 seed)", 1, 1, "gymnasium", 1),
        ("process per core (2 x 1 seed)", 2, 1, "gymnasium", 1),
        ("1 process x 4 seeds", 1, 4, "gymnasium", 1),
        ("1 process x 8 seeds", 1, 8, "gymnasium", 1),
        ("1 process x 8 seeds, 2 env processes", 1, 8, "gymnasium", 2),
        ("2 processes x 4 seeds", 2, 4, "gymnasium", 1),
    ]
    if envpool:
        out += [
            ("sequential envpool (1 x 1 seed)", 1, 1, "envpool", 1),
            ("1 process x 8 seeds envpool", 1, 8, "envpool", 1),
        ]
    return out


def run_group(
    processes: int, seeds: int, backend: str, steps: int, env: dict[str, str], env_processes: int = 1
) -> dict[str, Any]:
    """Start ``processes`` copies of proxrl_run.py at once; aggregate their records."""
    t0 = time.perf_counter()
    procs = []
    for i in range(processes):
        cmd = [str(PROXRL_PY), str(BENCH / "proxrl_run.py"), "--algo", "ppo", "--steps", str(steps)]
        cmd += ["--num-seeds", str(seeds), "--seed", str(100 * i), "--env-backend", backend, "--no-phases"]
        cmd += ["--env-processes", str(env_processes)]
        pipe = subprocess.PIPE
        procs.append(subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=pipe, stderr=pipe, text=True))
    recs = []
    for p in procs:
        out, err = p.communicate()
        lines = [ln for ln in out.splitlines() if ln.startswith("{")]
        if p.returncode != 0 or not lines:
            raise RuntimeError(f"proxrl_run failed ({p.returncode}): {err.strip().splitlines()[-3:]}")
        recs.append(json.loads(lines[-1]))
    wall = time.perf_counter() - t0
    total = sum(r["steps"] for r in recs)
    return {"steps": total, "wall_s": wall, "agg_sps": total / wall, "steady_sps": sum(r["sps"] for r in recs)}


def write_md(path: Path, ctx: dict[str, Any], names: list[str], rows: list[dict[str, Any]]) -> None:
    by = {n: [r for r in rows if r["contender"] == n] for n in names}
    lines = [
        "# Many seeds: one process (vmapped) vs sequential vs one process per core (Hopper-v5, PPO 8x256)",
        "",
        f"Command: `{ctx['command']}`. Date: {ctx['started']} – {ctx['finished']}. "
        f"{ctx['rounds']} round(s); every seed runs {ctx['steps']:,} env steps ({ctx['steps'] // 2048} iterations); "
        "fresh subprocesses, persistent XLA cache off (cold compile in every process).",
        "",
        f"Machine: {ctx['machine']['nproc']} cores ({ctx['machine']['cpu']}), {ctx['machine']['memory']}, no GPU. "
        f"proxrl commit `{ctx['commit']}` (source hash `{ctx['hash']}`, frozen copy). 1-minute load average "
        f"before the contenders: {mmm([r['load1'] for r in rows], 2)}.",
        "",
        "- **aggregate steps/s**: env steps of all seeds / wall time of the contender, start-up and compile "
        "included (what N seeds cost). *sequential* is one single-seed process; N of them in a row have the "
        "same rate.",
        "- **steady**: sum over processes of the steps/s after iteration 1 (no start-up, no compile).",
        "- **x sequential**: aggregate / the aggregate of *sequential* (gymnasium) in the same round, "
        "median (min–max).",
        "",
        "| contender | processes x seeds | aggregate steps/s | steady steps/s | x sequential | wall s |",
        "|---|---|---|---|---|---|",
    ]
    for n in names:
        rs = by[n]
        if not rs:
            continue
        lines.append(
            f"| {n} | {rs[0]['processes']} x {rs[0]['seeds']} | {mmm([r['agg_sps'] for r in rs])} | "
            f"{mmm([r['steady_sps'] for r in rs])} | {mmm([r['x_seq'] for r in rs], 2, '×')} | "
            f"{mmm([r['wall_s'] for r in rs], 1)} |"
        )
    lines += ["", "Raw rows: `seeds.csv`.", ""]
    path.write_text("\n".join(lines))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=40960, help="env steps per seed (multiple of 2048)")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "bench")
    p.add_argument("--envpool", action="store_true", help="add EnvPool contenders (needs proxrl[envpool])")
    args = p.parse_args()
    env = dict(os.environ, PROXRL_JAX_CACHE="")
    snap = Path(tempfile.mkdtemp(prefix="proxrl-seeds-"))
    shutil.copytree(ROOT / "proxrl", snap / "proxrl", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    env["PYTHONPATH"] = str(snap)
    argv = getattr(sys, "orig_argv", [sys.executable, *sys.argv])
    ctx = {
        "command": shlex.join([os.path.relpath(a, ROOT) if a.startswith(str(ROOT) + "/") else a for a in argv]),
        "started": dt.datetime.now().strftime("%Y-%m-%d %H:%M:%S"),
        "finished": "(running)",
        "rounds": args.rounds,
        "steps": args.steps,
        "machine": machine_info(),
        "commit": git("rev-parse", "--short", "HEAD") or "unknown",
        "hash": source_hash(snap / "proxrl"),
        "busy_start": busy_processes(),
    }
    contenders = plan(args.steps, args.envpool)
    names = [c[0] for c in contenders]
    args.out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    try:
        for rd in range(1, args.rounds + 1):
            seq = None
            for name, procs, seeds, backend, env_procs in contenders:
                load1 = os.getloadavg()[0]
                rec = run_group(procs, seeds, backend, args.steps, env, env_procs)
                seq = seq or rec["agg_sps"]  # the first contender: sequential gymnasium runs
                row = {"round": rd, "contender": name, "processes": procs, "seeds": seeds, "load1": round(load1, 2)}
                row |= rec | {"x_seq": rec["agg_sps"] / seq if seq else float("nan")}
                rows.append(row)
                print(f"[round {rd}] {name:<34} {rec['agg_sps']:8.0f} agg steps/s  x{row['x_seq']:.2f}", flush=True)
                with (args.out / "seeds.csv").open("w") as fh:
                    fh.write(",".join(FIELDS) + "\n")
                    for r in rows:
                        fh.write(",".join(str(round(r[k], 3) if isinstance(r[k], float) else r[k]) for k in FIELDS))
                        fh.write("\n")
            ctx["finished"] = dt.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
            write_md(args.out / "seeds.md", ctx, names, rows)
    finally:
        shutil.rmtree(snap, ignore_errors=True)
    print(f"wrote {args.out / 'seeds.md'}; median x sequential:")
    for n in names:
        xs = [r["x_seq"] for r in rows if r["contender"] == n]
        print(f"  {n:<34} {statistics.median(xs):.2f}")


if __name__ == "__main__":
    main()
