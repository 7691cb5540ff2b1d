"""Throughput benchmark orchestrator: proxrl vs Stable-Baselines3, SBX and CleanRL PPO vs the bare
simulator, Hopper-v5.

    bash bench/setup_sb3.sh                      # once: bench/.venv-sb3 with torch (CPU) + SB3
    bash bench/setup_cleanrl.sh                  # once: CleanRL (PyPI cleanrl==1.2.0) in bench/.venv-sb3
    bash bench/setup_sbx.sh                      # once: bench/.venv-sbx with SBX (sbx-rl, JAX)
    .venv/bin/python bench/run.py --rounds 3     # ~20 min on the 2-core machine

SBX and CleanRL rows are left out, with a note, when their venv or package is missing.

For R rounds it runs every contender once, each in a fresh subprocess, interleaved in a fixed
order (sim, SB3 1x2048, SB3 8x256, proxrl PPO 8x256, proxrl PPO 1x2048, PC-PPO fast, PC-PPO exact), recording the
load average before each run. Ratios (x SB3, x sim) are taken within a round and then the median
over rounds, so a noisy neighbour slows both sides of a ratio alike. Writes
``results/bench/throughput.csv`` (every raw measurement, rewritten after each run) and
``results/bench/throughput.md`` (summary, rewritten after each round; ``--render-only`` rebuilds it from
the CSV and ``throughput.meta.json``).

Two things keep the proxrl runs comparable with each other:

* **A frozen copy of the code.** By default the working tree's ``proxrl/`` is copied once to a
  temporary folder and put first on ``PYTHONPATH`` of the proxrl subprocesses, so every round runs
  the same source even if ``proxrl/`` is edited while the benchmark runs (``--no-snapshot`` runs
  the live tree). The commit, whether ``proxrl/`` had uncommitted changes, and a hash of the copied
  sources are recorded.
* **No persistent XLA compilation cache.** ``PROXRL_JAX_CACHE`` is set empty, so each fresh process
  compiles from scratch and "compile s" means the same thing in every run (``--jax-cache`` keeps
  proxrl's default cache, and then compile time depends on what earlier processes left there).
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import hashlib
import json
import os
import platform
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
PROXRL_PY = ROOT / ".venv" / "bin" / "python"
SB3_PY = BENCH / ".venv-sb3" / "bin" / "python"
SBX_PY = BENCH / ".venv-sbx" / "bin" / "python"
SB3_NAME = "SB3 PPO 1x2048"
SBX_NAME = "SBX PPO 1x2048"  # SBX as a user runs it
SBX_TUNED = "SBX PPO 1x2048 tuned"  # with its best JAX settings on this machine (bench/sbx_ppo.py --tuned)
SBX_8 = "SBX PPO 8x256 tuned"
CLEANRL_NAME = "CleanRL PPO 1x2048"
PEERS = ("SB3 ", "SBX ", "CleanRL ")  # name prefixes of the contenders that are not proxrl
# the peers every contender is compared with, same round: (column, reference contender)
REFS = [
    ("× SB3 1x2048", SB3_NAME),
    ("× SB3 8x256", "SB3 PPO 8x256"),
    ("× SBX tuned", SBX_TUNED),
    ("× CleanRL", CLEANRL_NAME),
]
SB3_8 = "SB3 PPO 8x256"  # SB3 with the same 8 envs x 256 steps as proxrl's default
SIM_NAME = "sim 8 envs"
SIM_ENVPOOL = "sim 8 envs envpool"
SIM_SYNC = "sim 8 envs gymnasium-sync"
SIM_PROCS = "sim 8 envs 2 env processes"


def sim_for(name: str) -> str:
    """The bare simulator a contender is compared with: the same env backend."""
    if name.endswith("envpool"):
        return SIM_ENVPOOL
    if "2 env processes" in name:
        return SIM_PROCS
    return SIM_SYNC if name.endswith("gymnasium-sync") else SIM_NAME


CSV_FIELDS = [
    "round",
    "order",
    "contender",
    "ok",
    "returncode",
    "started",
    "load1_before",
    "load5_before",
    "load15_before",
    "load1_after",
    "steps",
    "sps",
    "sps_incl_compile",
    "sps_cpu",
    "cpu_s",
    "cores_used",
    "wall_s",
    "first_iter_s",
    "steady_iter_s",
    "compile_s",
    "setup_s",
    "rollout_s",
    "update_s",
    "first_update_s",
    "env_s",
    "policy_s",
    "logging_s",
    "env_local_s",
    "env_wait_s",
    "norm_s",
    "checks_s",
    "worker_cpu_s",
    "first_rollout_s",
    "import_s",
    "process_s",
    "subprocess_s",
    "peak_rss_mib",
    "episodes",
    "proxrl_src",
    "env_moved_here",
    "env_moves_here",
    "error",
]


def is_peer(name: str) -> bool:
    return name.startswith(PEERS)


def peers_available() -> dict[str, str]:
    """Which optional peers can run: name prefix -> '' (yes) or the setup command that is missing."""
    cleanrl = SB3_PY.exists() and (
        subprocess.run(
            [str(SB3_PY), "-c", "import importlib.util as u; assert u.find_spec('cleanrl.ppo_continuous_action')"],
            capture_output=True,
        ).returncode
        == 0
    )
    return {
        "SBX ": "" if SBX_PY.exists() else "bash bench/setup_sbx.sh",
        "CleanRL ": "" if cleanrl else "bash bench/setup_cleanrl.sh",
    }


def contenders(steps: int, sim_steps: int, envpool: bool = False) -> list[tuple[str, list[str]]]:
    sbx = [str(SBX_PY), str(BENCH / "sbx_ppo.py"), "--steps", str(steps)]
    px = [str(PROXRL_PY), str(BENCH / "proxrl_run.py"), "--steps", str(steps)]
    sim = [str(PROXRL_PY), str(BENCH / "sim.py"), "--num-envs", "8", "--steps", str(sim_steps)]
    ep = ["--env-backend", "envpool"]
    extra = [
        (SIM_ENVPOOL, sim + ep),
        ("proxrl PPO 8x256 envpool", px + ["--algo", "ppo", "--num-envs", "8", "--num-steps", "256"] + ep),
        ("proxrl PC-PPO fast 8x256 envpool", px + ["--algo", "pc-ppo", "--update", "fast", "--num-envs", "8"] + ep),
    ]
    sync = ["--env-backend", "gymnasium-sync"]
    procs = ["--env-processes", "2"]
    return [
        (SIM_NAME, [str(PROXRL_PY), str(BENCH / "sim.py"), "--num-envs", "8", "--steps", str(sim_steps)]),
        (SIM_SYNC, sim + sync),
        (SIM_PROCS, sim + ["--processes", "2"]),
        (SB3_NAME, [str(SB3_PY), str(BENCH / "sb3_ppo.py"), "--steps", str(steps), "--num-envs", "1"]),
        (
            SB3_8,
            [str(SB3_PY), str(BENCH / "sb3_ppo.py"), "--steps", str(steps)] + ["--num-envs", "8", "--num-steps", "256"],
        ),
        (SBX_NAME, sbx),
        (SBX_TUNED, sbx + ["--tuned"]),
        (SBX_8, sbx + ["--tuned", "--num-envs", "8", "--num-steps", "256"]),
        (CLEANRL_NAME, [str(SB3_PY), str(BENCH / "cleanrl_ppo.py"), "--steps", str(steps)]),
        ("proxrl PPO 8x256", px + ["--algo", "ppo", "--num-envs", "8", "--num-steps", "256"]),
        ("proxrl PPO 8x256 gymnasium-sync", px + ["--algo", "ppo", "--num-envs", "8", "--num-steps", "256"] + sync),
        ("proxrl PPO 8x256 2 env processes", px + ["--algo", "ppo", "--num-envs", "8", "--num-steps", "256"] + procs),
        ("proxrl PPO 8x256 run dir", px + ["--algo", "ppo", "--num-envs", "8", "--num-steps", "256", "--run-dir"]),
        ("proxrl PPO 1x2048", px + ["--algo", "ppo", "--num-envs", "1", "--num-steps", "2048"]),
        ("proxrl PC-PPO fast 8x256", px + ["--algo", "pc-ppo", "--update", "fast", "--num-envs", "8"]),
        ("proxrl PC-PPO exact 8x256", px + ["--algo", "pc-ppo", "--update", "exact", "--num-envs", "8"]),
        (
            "proxrl PC-PPO fast 8x256 2 env processes",
            px + ["--algo", "pc-ppo", "--update", "fast", "--num-envs", "8"] + procs,
        ),
    ] + (extra if envpool else [])


def source_hash(pkg: Path) -> str:
    """sha256 (12 hex digits) over the relative paths and contents of the package's .py files."""
    h = hashlib.sha256()
    for f in sorted(pkg.rglob("*.py")):
        h.update(str(f.relative_to(pkg)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=30).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def run_one(
    cmd: list[str], timeout: float, env: dict[str, str] | None = None
) -> tuple[dict[str, Any] | None, int, str, float]:
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return None, -1, f"timeout after {timeout:.0f} s", time.perf_counter() - t0
    elapsed = time.perf_counter() - t0
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        return None, proc.returncode, " | ".join(tail), elapsed
    return json.loads(lines[-1]), proc.returncode, "", elapsed


def busy_processes(limit: int = 6) -> list[str]:
    """The most CPU-hungry processes other than this one (other tenants), for the report."""
    try:
        out = subprocess.run(
            ["ps", "-eo", "pid,pcpu,etime,args", "--sort=-pcpu"], capture_output=True, text=True, timeout=10
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    rows = []
    for line in out.splitlines()[1:]:
        parts = line.split(None, 1)
        if len(parts) < 2 or "ps -eo" in line or int(parts[0]) == os.getpid():
            continue
        pcpu = float(parts[1].split(None, 1)[0])
        if pcpu < 5.0:
            break
        rows.append(parts[1].strip()[:200])
        if len(rows) == limit:
            break
    return rows


def machine_info() -> dict[str, str]:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = "unknown"
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem = f"{int(line.split()[1]) / 1024**2:.1f} GiB"
                break
    except OSError:
        pass
    return {
        "nproc": str(os.cpu_count()),
        "cpu": cpu,
        "memory": mem,
        "kernel": platform.release(),
        "python": platform.python_version(),
    }


def installed_packages(python: Path) -> list[str]:
    """``name==version`` of every package in the venv of ``python`` (``importlib.metadata``, sorted), so a
    later run can tell which release of a dependency changed; [] when that python is missing."""
    if not python.exists():
        return []
    code = (
        "import importlib.metadata as m\n"
        "print('\\n'.join(sorted({f\"{d.metadata['Name']}=={d.version}\" for d in m.distributions()})))"
    )
    out = subprocess.run([str(python), "-c", code], capture_output=True, text=True, timeout=120)
    return out.stdout.split() if out.returncode == 0 else []


def fmt(x: float | None, digits: int = 0) -> str:
    if x is None or x != x:
        return "n/a"
    return f"{x:,.{digits}f}"


def mmm(xs: list[float], digits: int = 0, suffix: str = "") -> str:
    """median (min-max)"""
    xs = [x for x in xs if x is not None and x == x]
    if not xs:
        return "n/a"
    if len(xs) == 1:
        return f"{fmt(xs[0], digits)}{suffix}"
    return f"{fmt(statistics.median(xs), digits)}{suffix} ({fmt(min(xs), digits)}–{fmt(max(xs), digits)})"


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in CSV_FIELDS})


def read_csv(path: Path) -> list[dict[str, Any]]:
    """Rows of :func:`write_csv` with numbers and booleans restored."""

    text = ("contender", "started", "error", "proxrl_src")
    ints = ("round", "order", "returncode", "steps", "episodes", "env_moves_here")

    def conv(k: str, v: str) -> Any:
        if k in text:
            return v
        if k in ("ok", "env_moved_here"):
            return v == "True"
        if v == "":
            return None
        return int(v) if k in ints else float(v)

    with path.open(newline="") as f:
        return [{k: conv(k, v) for k, v in row.items()} for row in csv.DictReader(f)]


def write_md(path: Path, ctx: dict[str, Any], names: list[str], rows: list[dict[str, Any]]) -> None:
    ok = [r for r in rows if r["ok"]]
    by: dict[str, list[dict[str, Any]]] = {n: [r for r in ok if r["contender"] == n] for n in names}
    rounds = sorted({r["round"] for r in rows})

    def same_round_ratio(name: str, ref: str, key: str = "sps") -> list[float]:
        out = []
        for rd in rounds:
            a = [r.get(key) for r in by[name] if r["round"] == rd]
            b = [r.get(key) for r in by.get(ref, []) if r["round"] == rd]
            if a and b and a[0] and b[0]:
                out.append(a[0] / b[0])
        return out

    vers = ctx["versions"]
    loads = [r["load1_before"] for r in rows]
    refs = [(col, ref) for col, ref in REFS if by.get(ref)]  # the peers' columns this run can fill
    lines = [
        "# Throughput: proxrl vs Stable-Baselines3, SBX and CleanRL PPO vs the bare simulator (Hopper-v5, CPU)",
        "",
        f"Command: `{ctx['command']}` (from the repository root; SB3 and CleanRL runs use `bench/.venv-sb3`, "
        "made by `bash bench/setup_sb3.sh` and `bash bench/setup_cleanrl.sh`; SBX runs `bench/.venv-sbx`, "
        "made by `bash bench/setup_sbx.sh`).",
        f"Date: {ctx['started']} – {ctx['finished']} (machine clock). "
        f"{len(rounds)} round(s) of {ctx['steps']:,} env steps per trainer "
        f"({ctx['steps'] // 2048} iterations of 2048), {ctx['sim_steps']:,} for the simulator; "
        "every run is a fresh subprocess, contenders interleaved round by round in the order of the table.",
        "",
        "## Machine",
        "",
        f"- {ctx['machine']['nproc']} cores ({ctx['machine']['cpu']}), {ctx['machine']['memory']} memory, "
        f"no GPU; Linux {ctx['machine']['kernel']}, Python {ctx['machine']['python']}.",
        "- **The 2 cores are shared.** Other CPU-heavy work may run beside the benchmark; the 1-minute load "
        f"average before the runs was {mmm(loads, 2)} (median (min–max)); each run's is in the CSV and the "
        "table at the end. On 2 cores a load above ~1 means a contender did not have both cores to itself, and "
        "above ~2 that it was competing for one. Absolute steps/s are therefore pessimistic and noisy; "
        "the same-round ratios are the more reliable figures.",
    ]
    if ctx.get("busy_start"):
        lines += ["- CPU-heavy processes seen when the benchmark started (`ps`, %CPU, elapsed, command):"]
        lines += [f"  - `{p}`" for p in ctx["busy_start"]]
    if ctx.get("busy_end"):
        lines += ["- ... and when it finished:"]
        lines += [f"  - `{p}`" for p in ctx["busy_end"]]
    code = ctx["code"]
    srcs = sorted({r.get("proxrl_src") for r in rows if r.get("proxrl_src")})
    lines += [
        "",
        "## Code",
        "",
        f"- proxrl at commit `{code['commit']}`"
        + (" **plus uncommitted changes to `proxrl/`**" if code["dirty"] else " (no uncommitted changes to `proxrl/`)")
        + f"; source hash of `proxrl/*.py` `{code['hash']}`.",
        (
            f"- Every proxrl run imported a frozen copy of that tree taken at {ctx['started']} "
            "(`PYTHONPATH`), so all rounds ran the same code."
            if code["snapshot"]
            else "- The live working tree was benchmarked (`--no-snapshot`)."
        ),
        (
            "- Persistent XLA compilation cache **disabled** (`PROXRL_JAX_CACHE=`): compile times are cold."
            if not ctx["jax_cache"]
            else "- proxrl's persistent XLA compilation cache was left on: compile times may be cache hits."
        ),
    ]
    if len(srcs) > 1:
        lines.append(f"- **Warning: the proxrl source changed during the benchmark** (hashes {', '.join(srcs)}).")
    lines += [
        "",
        "## Versions",
        "",
        "| package | version |",
        "|---|---|",
    ]
    for k in ("proxrl", "jax", "torch", "stable_baselines3", "sbx", "jax_sbx", "cleanrl", "gymnasium", "mujoco"):
        label = "jax (SBX venv)" if k == "jax_sbx" else k.replace("_", "-")
        lines.append(f"| {label} | {vers.get(k, 'n/a')} |")
    if ctx.get("packages"):
        lines.append("\nEvery package of each venv, with its version: `packages` in throughput.meta.json.")
    for prefix, missing in ctx.get("skipped_peers", {}).items():
        lines.append(f"\n- The {prefix.strip()} rows were left out: `{missing}` had not been run.")
    lines += [
        "",
        "## Settings",
        "",
        "- **sim**: `proxrl.envs.make_vec_env('Hopper-v5', 8)` (Gymnasium's envs stepped together by "
        "`proxrl.fast_mujoco`, bit-identical to SyncVectorEnv; SAME_STEP autoreset) "
        "stepped with pre-sampled uniform random actions; no policy. Random actions end an episode every ~23 "
        "steps, so it includes frequent resets. This is the ceiling for proxrl's 8-env rollout. "
        "*sim 8 envs gymnasium-sync*: the same with Gymnasium's own SyncVectorEnv (`env_backend='gymnasium-sync'`), "
        "the ceiling of the *gymnasium-sync* trainer. "
        "*sim 8 envs envpool*: the same with `env_backend='envpool'` (EnvPool's C++ Hopper-v5 behind proxrl's "
        "same-step-autoreset adapter, docs/envpool.md); the *envpool* trainers' *× sim* is against it. "
        "*sim 8 envs 2 env processes*: `make_vec_env('Hopper-v5', 8, processes=2)`, 4 envs here and 4 in a "
        "worker process (`proxrl.env_workers`, bit-identical); the *2 env processes* trainers' *× sim* is "
        "against it.",
        "- **SB3 PPO**: stable-baselines3 `PPO('MlpPolicy')`, 1 env x n_steps=2048 (its default n_envs=1) "
        "or 8 envs x n_steps=256 (proxrl's default layout: one batched policy "
        "call per 8 env steps), DummyVecEnv + Monitor, "
        "batch_size=64, n_epochs=10, device cpu, `torch.set_num_threads(1)` (see "
        "shared/research/peers-throughput.md: the default 2 OpenMP threads collapse on this shared machine), "
        "no VecNormalize, constant learning rate. Clock from `learn()` start.",
        "- **SBX PPO** (`bench/sbx_ppo.py`): `sbx.PPO('MlpPolicy')` (Stable-Baselines3 in JAX) with SB3's "
        "settings above (n_steps=2048, batch_size=64, n_epochs=10, DummyVecEnv + Monitor, no VecNormalize). "
        "*SBX PPO 1x2048* is SBX as a user runs it (JAX's defaults: asynchronous dispatch, XLA's CPU thread "
        'pool); *tuned* adds the settings that make it fastest here (docs/performance.md, "SBX"): '
        "`jax_cpu_enable_async_dispatch=False` and one XLA CPU thread "
        "(`XLA_FLAGS=--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1`); *8x256* uses 8 envs x "
        "256 steps like proxrl. Clock from `learn()` start; *steady* leaves out the first iteration, which "
        "holds JAX's compilation.",
        "- **CleanRL PPO** (`bench/cleanrl_ppo.py`): the PyPI package cleanrl 1.2.0's own "
        "`ppo_continuous_action` script with its defaults (1 env x 2048 steps, 32 minibatches of 64, 10 epochs, "
        "obs and reward normalisation wrappers, LR annealing), 1 torch thread, `--cuda False`; the launcher "
        "only supplies the observation space Gymnasium 1.x requires of `TransformObservation` and timestamps "
        "rollouts and iterations. *steady* leaves out the first iteration.",
        "- **proxrl**: `proxrl.train.train(TrainConfig(...))`, progress off, no run_dir (nothing written), "
        "defaults otherwise: 32 minibatches (64 samples at a 2048 batch), 10 epochs, obs + reward normalisation, "
        "LR annealing, XLA's default CPU threading. PC-PPO: the default constraint (entropy, squared, EMA anchor, "
        "k=0.01), `fast` (Algorithm 2) or `exact` (Algorithm 1, inner loop up to 20 steps); *2 env processes*: "
        "`env_processes=2` (the envs stepped in this process and one worker, same outputs; the CPU columns "
        "include the worker's CPU time, read from /proc). Clock from the "
        "training loop's start (`row['charts/time']`); *steady* leaves out iteration 1, which holds the XLA "
        "compilation; *incl. compile* counts it.",
        "- Every trainer does the same amount of gradient work per 2048 steps (320 minibatch steps of 64). "
        "proxrl and CleanRL additionally normalise observations and rewards (SB3 and SBX as configured do not).",
        '- proxrl\'s default `env_processes="auto"` resolves to 2 for a lone run on this 2-core machine, so '
        "the *2 env processes* rows are what `proxrl train` runs by default here; the other proxrl rows set "
        "`env_processes=1`.",
        "",
        "## Results",
        "",
        "Steps/s are env steps per second of training, median (min–max) over rounds. Ratios are per round "
        "(contender / SB3 and contender / sim in the same round), then median (min–max).",
        "",
        "| contender | steps/s (steady) | steps/s incl. compile | "
        + "".join(f"{col} | " for col, _ in refs)
        + "× sim | steps per CPU-s | cores used | peak RSS MiB | first iter s | compile s | setup s | update share |",
        "|---" * (11 + len(refs)) + "|",
    ]
    for n in names:
        rs = by[n]
        if not rs:
            lines.append(f"| {n} | failed |" + " |" * (9 + len(refs)))
            continue
        share = []
        for r in rs:
            ro, up = r.get("rollout_s"), r.get("update_s")
            if isinstance(ro, float) and isinstance(up, float) and ro + up > 0:
                share.append(100.0 * up / (ro + up))
        lines.append(
            "| "
            + " | ".join(
                [
                    n,
                    mmm([r["sps"] for r in rs]),
                    mmm([r.get("sps_incl_compile") or r["sps"] for r in rs]) if not n.startswith("sim ") else "–",
                    *(mmm(same_round_ratio(n, ref), 2, "×") for _, ref in refs),
                    mmm(same_round_ratio(n, sim_for(n)), 2, "×") if by.get(sim_for(n)) else "n/a",
                    mmm([r.get("sps_cpu") for r in rs]),
                    mmm([r.get("cores_used") for r in rs], 2),
                    mmm([r["peak_rss_mib"] for r in rs]),
                    mmm([r.get("first_iter_s") for r in rs], 2) if rs[0].get("first_iter_s") is not None else "–",
                    mmm([r.get("compile_s") for r in rs], 2) if rs[0].get("compile_s") is not None else "–",
                    mmm([r.get("setup_s") for r in rs], 2) if rs[0].get("setup_s") is not None else "–",
                    mmm(share, 0, "%") if share else "–",
                ]
            )
            + " |"
        )
    lines += [
        "",
        "Columns: *steps per CPU-s* = steps / CPU seconds of the process (all threads) over the same "
        "steady-state window: the least load-sensitive figure, since a neighbour steals wall time, not CPU time "
        "(though it still costs caches and, for spinning thread pools, wasted CPU); *cores used* = CPU s / wall s "
        "in that window (on 2 shared cores, below 1 means the process waited for a core); "
        "*compile s* = first iteration − median later iteration (≈ XLA compilation of the policy and "
        "update, plus first-call costs); *setup s* = from the `train()` call to the loop start (env creation, "
        "network/optimizer init, reset; eager JAX ops compile here too); *update share* = the gradient update's "
        "share of steady-state time (SB3: rollout_end→next rollout_start; proxrl: the jitted update timed to "
        "completion). Peak RSS is the whole process (imports included). Process start-up (imports) is not in "
        "any steps/s; it is `import_s` in the CSV (SB3 ≈ torch import, proxrl ≈ JAX import).",
        "",
        "### CPU-normalised ratios",
        "",
        "The same same-round ratios computed on steps per CPU-second instead of steps per wall-second. With the "
        "load this high they are the steadier comparison of how much work each contender does per step; the "
        "wall-clock ratios above also carry how many cores each process happened to get.",
        "",
        "| contender | " + "".join(f"{col} (CPU) | " for col, _ in refs) + "× sim (CPU) |",
        "|---" * (2 + len(refs)) + "|",
    ]
    for n in names:
        if by[n]:
            cells = [mmm(same_round_ratio(n, ref, "sps_cpu"), 2, "×") for _, ref in refs]
            to_sim = mmm(same_round_ratio(n, sim_for(n), "sps_cpu"), 2, "×") if by.get(sim_for(n)) else "n/a"
            lines.append(f"| {n} | " + " | ".join([*cells, to_sim]) + " |")
    odd = []
    for n in names:
        if n.startswith("sim ") or not by.get(sim_for(n)):
            continue
        for rd in rounds:
            mine = [r for r in by[n] if r["round"] == rd]
            sim = [r for r in by[sim_for(n)] if r["round"] == rd]
            if mine and sim and mine[0]["sps"] > sim[0]["sps"]:
                cores = f"{fmt(mine[0].get('cores_used'), 2)} vs {fmt(sim[0].get('cores_used'), 2)} cores"
                odd.append(f"{n} in round {rd} ({cores})")
    if odd:
        lines += [
            "",
            "Note: a trainer beat the bare simulator on wall clock in some rounds: " + "; ".join(odd) + ". "
            "The cores are the trainer's vs that round's simulator run: the load gave them different shares "
            "of the CPU. The CPU-normalised ratios do not have this problem.",
        ]
    lines += [
        "",
        "### Per-iteration phases (steady state, median over rounds)",
        "",
        "| contender | rollout s / 2048 steps | of it: env.step | policy call | other host work | logging | "
        "update s / 2048 steps | rollout steps/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for n in names:
        rs = [r for r in by[n] if isinstance(r.get("rollout_s"), float) and isinstance(r.get("update_s"), float)]
        if not rs:
            continue
        per = [2048.0 / (r["steps"] - (2048 if r.get("first_iter_s") is not None else 0)) for r in rs]
        ro = [r["rollout_s"] * p for r, p in zip(rs, per, strict=True)]
        up = [r["update_s"] * p for r, p in zip(rs, per, strict=True)]
        timed = [(r, p) for r, p in zip(rs, per, strict=True) if isinstance(r.get("env_s"), float)]
        env = [r["env_s"] * p for r, p in timed]
        pol = [r["policy_s"] * p for r, p in timed]
        logs = [(r.get("logging_s") or 0.0) * p for r, p in timed]
        other = [(r["rollout_s"] - r["env_s"] - r["policy_s"] - (r.get("logging_s") or 0.0)) * p for r, p in timed]
        parts = [mmm(x, 3) if x else "–" for x in (env, pol, other)] + [mmm(logs, 4) if any(logs) else "–"]
        lines.append(f"| {n} | {mmm(ro, 3)} | {' | '.join(parts)} | {mmm(up, 3)} | {mmm([2048.0 / x for x in ro])} |")
    split = []
    for n in names:
        rs = [r for r in by[n] if isinstance(r.get("norm_s"), float) and isinstance(r.get("rollout_s"), float)]
        if not rs:
            continue
        per = [2048.0 / (r["steps"] - 2048) for r in rs]

        def cell(key: str, rs: list[dict[str, Any]] = rs, per: list[float] = per) -> str:
            xs = [r[key] * q for r, q in zip(rs, per, strict=True) if isinstance(r.get(key), float)]
            return mmm(xs, 3) if any(xs) else "–"

        split.append(
            f"| {n} | {cell('env_s')} | {cell('env_local_s')} | {cell('env_wait_s')} | {cell('norm_s')} | "
            f"{cell('checks_s')} |"
        )
    if split:
        lines += [
            "",
            "### Inside proxrl's rollout (steady state, s per 2048 steps, median over rounds)",
            "",
            "| contender | env.step | of it: the trainer's own envs | of it: waiting for the worker | "
            "normalisation | finite checks |",
            "|---|---|---|---|---|---|",
            *split,
            "",
            "With env processes, *env.step* is the hand-off, stepping the trainer's own envs (`ProcessVectorEnv`'s "
            "own timer), waiting for the worker after that, and joining the halves. A wait near 0 means the worker "
            "finished its envs first and sat idle while the trainer ran the policy and the host work.",
        ]
    lines += [
        "",
        "SB3's phases cover all its iterations (it has no compile step); proxrl's, SBX's and CleanRL's leave "
        "out iteration 1. "
        "Inside proxrl's rollout, *env.step* and *policy call* are timed around each call (the policy "
        "call includes the transfer of the action back to NumPy); *logging* is the run directory's writes "
        "(the metrics row to CSV and TensorBoard, checkpoints: only the *run dir* contender has one; it "
        "writes the default checkpoint every 50 iterations plus the final one, which falls in its 20 "
        "iterations, so its checkpoint cost per iteration is overstated ~2.5x); *other host work* is the "
        "rest: running normalisation, buffer writes, finite checks, episode bookkeeping.",
        "",
        "## Load average (1 min) before each run",
        "",
        "| round | " + " | ".join(names) + " |",
        "|---" * (len(names) + 1) + "|",
    ]
    for rd in rounds:
        cells = []
        for n in names:
            r = [x for x in rows if x["round"] == rd and x["contender"] == n]
            cells.append(f"{r[0]['load1_before']:.2f}" + ("" if r[0]["ok"] else " (failed)") if r else "")
        lines.append(f"| {rd} | " + " | ".join(cells) + " |")
    moved = [
        f"round {r['round']} {r['contender']}" + (f" ({r['env_moves_here']}x)" if r.get("env_moves_here") else "")
        for r in ok
        if r.get("env_moved_here")
    ]
    if moved:
        lines += [
            "",
            "**Env worker relieved** (no free core: the trainer waited longer for the worker than it stepped its "
            "own envs, so every env moved into the trainer for a while, same numbers): " + "; ".join(moved) + ".",
        ]
    failed = [r for r in rows if not r["ok"]]
    if failed:
        lines += ["", "## Failed runs", ""]
        lines += [f"- round {r['round']} {r['contender']}: rc={r['returncode']} {r['error']}" for r in failed]
    lines += ["", "Raw measurements: `throughput.csv` (one row per run)."]
    path.write_text("\n".join(lines) + "\n")


def campaign(
    plan: list[tuple[str, list[str]]],
    rounds: int,
    timeout: float,
    env: dict[str, str],
    pkg: Path,
    snap_dir: Path | None,
    ctx: dict[str, Any],
    csv_path: Path,
    md_path: Path,
) -> None:
    """Run every contender once per round (fresh subprocesses), writing the CSV and the summary as it goes."""
    names = [n for n, _ in plan]
    ctx["names"] = names
    meta_path = md_path.with_suffix(".meta.json")
    rows: list[dict[str, Any]] = []
    print(f"{len(plan)} contenders x {rounds} rounds -> {md_path}", flush=True)
    for rd in range(1, rounds + 1):
        for order, (name, cmd) in enumerate(plan):
            l1, l5, l15 = os.getloadavg()
            started = dt.datetime.now().strftime("%H:%M:%S")
            is_proxrl = not is_peer(name)
            src = source_hash(pkg) if is_proxrl else ""
            rec, rc, err, elapsed = run_one(cmd, timeout, env if is_proxrl else None)
            if rec is not None and snap_dir is not None and is_proxrl:
                loaded = rec.get("proxrl_file", "")
                if not loaded.startswith(str(snap_dir)):
                    rec, err = None, f"imported proxrl from {loaded!r}, not the snapshot {snap_dir}"
            row: dict[str, Any] = {
                "round": rd,
                "order": order,
                "contender": name,
                "ok": rec is not None,
                "returncode": rc,
                "started": started,
                "load1_before": round(l1, 2),
                "load5_before": round(l5, 2),
                "load15_before": round(l15, 2),
                "load1_after": round(os.getloadavg()[0], 2),
                "subprocess_s": round(elapsed, 2),
                "proxrl_src": src,
                "error": err,
            }
            if rec is not None:
                ctx["versions"] |= rec.get("versions", {})
                row |= {k: v for k, v in rec.items() if k in CSV_FIELDS and k not in row}
            rows.append(row)
            write_csv(csv_path, rows)
            msg = f"{fmt(row['sps'])} steps/s" if rec is not None else f"FAILED rc={rc}: {err}"
            print(f"[round {rd}] {name:<28} load {l1:4.2f}  {msg}  ({elapsed:.0f} s)", flush=True)
        ctx["finished"] = dt.datetime.now().strftime("%Y-%m-%d %H:%M:%S") + ("" if rd == rounds else " (partial)")
        write_md(md_path, ctx, names, rows)
        meta_path.write_text(json.dumps(ctx, indent=1) + "\n")
    ctx["busy_end"] = busy_processes()
    ctx["finished"] = dt.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
    write_md(md_path, ctx, names, rows)
    meta_path.write_text(json.dumps(ctx, indent=1) + "\n")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--steps", type=int, default=40960, help="env steps per trainer run (multiple of 2048)")
    p.add_argument("--sim-steps", type=int, default=None, help="env steps of the bare simulator (default --steps)")
    p.add_argument("--only", nargs="*", default=None, help="substrings: run only the contenders matching one")
    p.add_argument("--envpool", action="store_true", help="add the EnvPool contenders (needs proxrl[envpool])")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "bench")
    p.add_argument("--timeout", type=float, default=900.0, help="seconds per run")
    p.add_argument("--no-snapshot", action="store_true", help="run the live proxrl/ tree, not a frozen copy")
    p.add_argument("--jax-cache", action="store_true", help="keep proxrl's persistent XLA compilation cache")
    p.add_argument(
        "--render-only",
        action="store_true",
        help="rewrite throughput.md from the CSV and meta JSON in --out; run nothing",
    )
    args = p.parse_args()
    if args.render_only:
        ctx = json.loads((args.out / "throughput.meta.json").read_text())
        rows = read_csv(args.out / "throughput.csv")
        write_md(args.out / "throughput.md", ctx, ctx["names"], rows)
        print(f"rewrote {args.out / 'throughput.md'}")
        return
    if args.steps % 2048 or args.steps < 4096:
        p.error("--steps must be a multiple of 2048 and at least 4096 (two iterations)")
    if not SB3_PY.exists():
        p.error(f"{SB3_PY} is missing: run `bash bench/setup_sb3.sh` first")
    sim_steps = args.sim_steps or args.steps
    plan = contenders(args.steps, sim_steps, args.envpool)
    skipped = {k: v for k, v in peers_available().items() if v}
    for prefix, setup in skipped.items():
        print(f"note: leaving out the {prefix.strip()} rows: run `{setup}` first", flush=True)
    plan = [(n, c) for n, c in plan if not any(n.startswith(k) for k in skipped)]
    if args.only:
        plan = [(n, c) for n, c in plan if any(s.lower() in n.lower() for s in args.only)]
    args.out.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = args.out / "throughput.csv", args.out / "throughput.md"

    env = dict(os.environ)
    if not args.jax_cache:
        env["PROXRL_JAX_CACHE"] = ""
    snap_dir = None
    pkg = ROOT / "proxrl"
    if not args.no_snapshot:
        snap_dir = Path(tempfile.mkdtemp(prefix="proxrl-bench-"))
        shutil.copytree(pkg, snap_dir / "proxrl", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        pkg = snap_dir / "proxrl"
        env["PYTHONPATH"] = str(snap_dir) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    code = {
        "commit": git("rev-parse", "--short", "HEAD") or "unknown",
        "dirty": bool(git("status", "--porcelain", "--", "proxrl")),
        "hash": source_hash(pkg),
        "snapshot": snap_dir is not None,
    }

    argv = getattr(sys, "orig_argv", [sys.executable, *sys.argv])
    command = shlex.join([os.path.relpath(a, ROOT) if a.startswith(str(ROOT) + "/") else a for a in argv])
    ctx: dict[str, Any] = {
        "command": command,
        "started": dt.datetime.now().strftime("%Y-%m-%d %H:%M:%S"),
        "finished": "(running)",
        "steps": args.steps,
        "sim_steps": sim_steps,
        "machine": machine_info(),
        "versions": {},
        "busy_start": busy_processes(),
        "code": code,
        "jax_cache": args.jax_cache,
        "skipped_peers": skipped,
        "packages": {  # every venv's package list: throughput.meta.json holds them, the .md does not
            name: installed_packages(py)
            for name, py in ((".venv", Path(sys.executable)), ("bench/.venv-sb3", SB3_PY), ("bench/.venv-sbx", SBX_PY))
        },
    }
    try:
        campaign(plan, args.rounds, args.timeout, env, pkg, snap_dir, ctx, csv_path, md_path)
    finally:
        if snap_dir is not None:
            shutil.rmtree(snap_dir, ignore_errors=True)
    print(f"wrote {md_path} and {csv_path}")


if __name__ == "__main__":
    main()
