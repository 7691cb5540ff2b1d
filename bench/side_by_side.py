"""Issue 36's peer figure: a whole-process PC-PPO run against SB3 and SBX, side by side in one run.

    bash bench/setup_sb3.sh && bash bench/setup_sbx.sh      # once: the peers' venvs
    .venv/bin/python bench/side_by_side.py --rounds 2       # -> results/bench/side_by_side.{md,csv,json}

Each round runs, each in a fresh process and in this order:

1. **proxrl, cold**: ``proxrl train --env Hopper-v5 --algo pc-ppo --total-steps 102400 --run-dir TMP
   --no-progress`` (every other setting at its default: ``env_processes="auto"``, the fast update, a run
   directory with metrics, TensorBoard and checkpoints) with ``PROXRL_JAX_CACHE`` an empty folder made for
   this round: a user's first run, which fills the persistent compilation cache;
2. **proxrl, warm**: the same command with the folder the cold run just filled: a user's second run, what
   proxrl's default cache (``~/.cache/proxrl/jax``) gives every later run;
3. **SB3**: ``bench/sb3_ppo.py --steps 102400 --num-envs 1`` (``PPO('MlpPolicy')``, n_steps=2048, 1 torch
   thread, bench/.venv-sb3);
4. **SBX**: ``bench/sbx_ppo.py --steps 61440`` (SBX as a user runs it, bench/.venv-sbx).

proxrl's steps/s is the *whole process*: env steps / the command's wall seconds (interpreter start, imports,
env and worker start, compilation, training, writing the run directory, exit). SB3's is ``learn()`` alone
(it has no compilation); SBX's is ``learn()`` with its compilation (its first iteration) included, as
issue 36 defines them; both peers' whole-process figures are reported too. Ratios are taken within a
round, then the median over rounds; the 1-minute load average before each run is recorded.
"""

from __future__ import annotations

import argparse
import csv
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

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(BENCH))
from run import SB3_PY, SBX_PY, busy_processes, git, machine_info, run_one  # noqa: E402

PROXRL_BIN = ROOT / ".venv" / "bin" / "proxrl"
FIELDS = [
    "round",
    "contender",
    "started_utc",
    "load1_before",
    "steps",
    "process_s",
    "sps_process",
    "learn_s",
    "sps_learn",
    "loop_s",
    "steady_sps",
    "cache_files_after",
    "returncode",
    "error",
]


def cache_files(folder: Path) -> int:
    return sum(1 for p in folder.rglob("*") if p.is_file())


def proxrl_run(steps: int, cache: Path, timeout: float) -> dict[str, Any]:
    """One ``proxrl train`` of ``steps`` PC-PPO steps with the compilation cache in ``cache``: its timings."""
    tmp = Path(tempfile.mkdtemp(prefix="side_by_side_"))
    cmd = [str(PROXRL_BIN), "train", "--env", "Hopper-v5", "--algo", "pc-ppo", "--total-steps", str(steps)]
    cmd += ["--run-dir", str(tmp / "run"), "--no-progress"]
    env = dict(os.environ, PROXRL_JAX_CACHE=str(cache))
    try:
        t = time.perf_counter()
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
        wall = time.perf_counter() - t
        if proc.returncode != 0:
            return {"returncode": proc.returncode, "error": " | ".join(proc.stderr.strip().splitlines()[-3:])}
        with (tmp / "run" / "metrics.csv").open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        done, loop = int(float(rows[-1]["global_step"])), float(rows[-1]["time"])
        first_steps, first_time = int(float(rows[0]["global_step"])), float(rows[0]["time"])
        return {
            "returncode": 0,
            "steps": done,
            "process_s": wall,
            "sps_process": done / wall,
            "loop_s": loop,
            "steady_sps": (done - first_steps) / (loop - first_time),
            "cache_files_after": cache_files(cache),
            "worker_relieved": "got no core of its own" in proc.stderr,
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def peer_run(python: Path, script: str, args: list[str], timeout: float) -> dict[str, Any]:
    rec, rc, err, elapsed = run_one([str(python), str(BENCH / script), *args], timeout)
    if rec is None:
        return {"returncode": rc, "error": err}
    return {
        "returncode": 0,
        "steps": rec["steps"],
        "process_s": elapsed,  # the subprocess from the parent's side: interpreter start to exit
        "sps_process": rec["steps"] / elapsed,
        "learn_s": rec["wall_s"],
        "sps_learn": rec["steps"] / rec["wall_s"],  # learn() from its start, compilation included (SBX)
        "steady_sps": rec.get("sps"),
        "versions": rec.get("versions", {}),
    }


def med(xs: list[float]) -> float:
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else float("nan")


def span(xs: list[float], digits: int = 0, suffix: str = "") -> str:
    xs = [x for x in xs if x is not None]
    if not xs:
        return "n/a"
    f = f"{{:,.{digits}f}}"
    if len(xs) == 1:
        return f.format(xs[0]) + suffix
    return f"{f.format(med(xs))}{suffix} ({f.format(min(xs))}–{f.format(max(xs))})"


def render(ctx: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    rounds = sorted({r["round"] for r in rows})
    names = ["proxrl PC-PPO, cold cache", "proxrl PC-PPO, warm cache", "SB3 PPO", "SBX PPO"]
    by = {(r["round"], r["contender"]): r for r in rows if r.get("returncode") == 0}

    def col(name: str, key: str) -> list[float]:
        return [by[(rd, name)].get(key) for rd in rounds if (rd, name) in by]

    def ratio(name: str, key: str, peer: str, peer_key: str) -> list[float]:
        out = []
        for rd in rounds:
            a, b = by.get((rd, name)), by.get((rd, peer))
            if a and b and a.get(key) and b.get(peer_key):
                out.append(a[key] / b[peer_key])
        return out

    lines = [
        "# A 102,400-step PC-PPO run against SB3 and SBX, whole process, side by side",
        "",
        f"Command: `{ctx['command']}` (from the repository root; the peers run bench/.venv-sb3 and bench/.venv-sbx, "
        "made by `bash bench/setup_sb3.sh` and `bash bench/setup_sbx.sh`). "
        f"{ctx['started']} – {ctx['finished']} UTC, {len(rounds)} round(s); "
        f"{ctx['machine']['nproc']} cores ({ctx['machine']['cpu']}), no GPU; proxrl at commit `{ctx['commit']}`"
        + (" plus uncommitted changes to `proxrl/`" if ctx["dirty"] else "")
        + ". bench/side_by_side.py's docstring says what each contender runs.",
        "",
        "| contender | env steps | process s | steps/s, whole process | learn() s | steps/s, learn() | "
        "training loop s | steady steps/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for n in names:
        lines.append(
            f"| {n} | {span(col(n, 'steps'))} | {span(col(n, 'process_s'), 1)} | {span(col(n, 'sps_process'))} | "
            f"{span(col(n, 'learn_s'), 1)} | {span(col(n, 'sps_learn'))} | {span(col(n, 'loop_s'), 1)} | "
            f"{span(col(n, 'steady_sps'))} |"
        )
    lines += [
        "",
        "Median (min–max) over rounds. proxrl has no learn() column: its figure is the whole process; the "
        "training loop is its metrics' last `time` (the loop from its start, iteration 1's compilation "
        "included), steady steps/s leaves iteration 1 out. SB3's learn() has no compile; SBX's learn() "
        "includes its JIT compilation (its first iteration); *steady* for the peers leaves their first iteration "
        "out (SB3: all iterations).",
        "",
        "## Ratios (within a round, then the median over rounds)",
        "",
        "| proxrl, whole process | × SB3 learn() (issue 36: ≥ 8×) | × SBX learn() incl. compile "
        "(issue 36: ≥ 8×) | × SB3 whole process | × SBX whole process |",
        "|---|---|---|---|---|",
    ]
    for n in names[:2]:
        cells = [
            span(ratio(n, "sps_process", "SB3 PPO", "sps_learn"), 2, "×"),
            span(ratio(n, "sps_process", "SBX PPO", "sps_learn"), 2, "×"),
            span(ratio(n, "sps_process", "SB3 PPO", "sps_process"), 2, "×"),
            span(ratio(n, "sps_process", "SBX PPO", "sps_process"), 2, "×"),
        ]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Each run",
        "",
        "| round | contender | started (UTC) | load avg (1 min) before | process s | steps/s (whole process) | "
        "cache files after |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        sps = f"{r['sps_process']:,.0f}" if r.get("sps_process") else f"failed: {r.get('error', '')}"
        proc = f"{r['process_s']:.1f}" if r.get("process_s") else "–"
        cache = r.get("cache_files_after", "")
        lines.append(
            f"| {r['round']} | {r['contender']} | {r['started_utc']} | {r['load1_before']:.2f} | {proc} | {sps} | "
            f"{cache if cache != '' else '–'} |"
        )
    lines += [
        "",
        "*cache files after*: files in the round's compilation-cache folder after the run; the warm run adding "
        "none means it compiled nothing new.",
    ]
    if ctx.get("busy_start"):
        lines += ["", "CPU-heavy processes when the benchmark started (`ps`: %CPU, elapsed, command):"]
        lines += [f"- `{p}`" for p in ctx["busy_start"]]
    if ctx.get("versions"):
        lines += ["", "Peer versions: " + ", ".join(f"{k} {v}" for k, v in sorted(ctx["versions"].items())) + "."]
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--steps", type=int, default=102400, help="env steps of proxrl and SB3")
    p.add_argument("--sbx-steps", type=int, default=61440, help="env steps of SBX")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "bench" / "side_by_side.md")
    p.add_argument("--timeout", type=float, default=900.0)
    args = p.parse_args()
    for py, setup in ((SB3_PY, "bench/setup_sb3.sh"), (SBX_PY, "bench/setup_sbx.sh")):
        if not py.exists():
            p.error(f"{py} is missing: run `bash {setup}` first")
    argv = getattr(sys, "orig_argv", [sys.executable, *sys.argv])
    now = lambda: dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M:%S")  # noqa: E731
    ctx: dict[str, Any] = {
        "command": shlex.join([os.path.relpath(a, ROOT) if a.startswith(str(ROOT) + "/") else a for a in argv]),
        "started": now(),
        "finished": "(running)",
        "machine": machine_info(),
        "commit": git("rev-parse", "--short", "HEAD") or "unknown",
        "dirty": bool(git("status", "--porcelain", "--", "proxrl")),
        "busy_start": busy_processes(),
        "versions": {},
    }
    rows: list[dict[str, Any]] = []
    csv_path, json_path = args.out.with_suffix(".csv"), args.out.with_suffix(".json")
    for rd in range(1, args.rounds + 1):
        cache = Path(tempfile.mkdtemp(prefix="side_by_side_cache_"))
        plan = [
            ("proxrl PC-PPO, cold cache", lambda c=cache: proxrl_run(args.steps, c, args.timeout)),
            ("proxrl PC-PPO, warm cache", lambda c=cache: proxrl_run(args.steps, c, args.timeout)),
            ("SB3 PPO", lambda: peer_run(SB3_PY, "sb3_ppo.py", ["--steps", str(args.steps)], args.timeout)),
            ("SBX PPO", lambda: peer_run(SBX_PY, "sbx_ppo.py", ["--steps", str(args.sbx_steps)], args.timeout)),
        ]
        try:
            for name, fn in plan:
                row = {"round": rd, "contender": name, "started_utc": now()[11:], "load1_before": os.getloadavg()[0]}
                row |= fn()
                ctx["versions"] |= row.pop("versions", {})
                rows.append(row)
                got = f"{row['sps_process']:,.0f} steps/s whole process" if row.get("sps_process") else row["error"]
                print(f"[round {rd}] {name:<28} load {row['load1_before']:.2f}  {got}", flush=True)
                with csv_path.open("w", newline="") as fh:
                    w = csv.DictWriter(fh, fieldnames=FIELDS, extrasaction="ignore")
                    w.writeheader()
                    w.writerows(rows)
        finally:
            shutil.rmtree(cache, ignore_errors=True)
    ctx["finished"] = now()
    json_path.write_text(json.dumps({"context": ctx, "runs": rows}, indent=1) + "\n")
    args.out.write_text(render(ctx, rows))
    print(f"wrote {args.out}, {csv_path} and {json_path}")


if __name__ == "__main__":
    main()
