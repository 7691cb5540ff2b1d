"""Time-to-return on Hopper-v5: wall-clock seconds until the mean of the last 10 training episodes
reaches 1,000, 2,000 and 2,500, for proxrl PPO, proxrl PC-PPO, SB3 PPO and SBX PPO.

    bash bench/setup_sb3.sh && bash bench/setup_sbx.sh                  # once: the peers' venvs
    .venv/bin/python bench/time_to_return.py run --seeds 0 1 2 3 4      # hours: see --max-wall
    .venv/bin/python bench/time_to_return.py render                     # the .md and .png again

Every run is a fresh subprocess; one driver runs them one at a time, in the order seed 0 of every
method, then seed 1, ... (so a campaign stopped early still compares the methods on the same seeds).
Run it alone: on the 2-core development machine two single-core peers side by side (SB3 at 1 torch
thread beside SBX at 1 XLA thread) halved each other's steps/s (SB3 680 against 1,284 alone, at
04:10 on 2026-12-18; those runs were not kept), though ``bench/cores_probe.py`` found its second
core a full one for short MuJoCo and matmul jobs an hour later (results/bench/cores.md): what the
second core is worth varies with the host, so every run of results/bench is alone on the machine.
The report's *ran beside* column names any runs that overlapped (two drivers at once), and its
*steps/s* column can be held against the same contender's steps/s in ``results/bench/throughput.md``.

Each run writes ``OUT/raw/<method>-seed<s>.csv`` as it trains, one row per rollout: wall seconds
since the run's process started (imports, env creation and JAX/XLA compilation included: what a
user waits for), env steps, episodes finished so far and the mean return of the last 10 of them;
``OUT/raw/<method>-seed<s>.json`` marks it finished (with the load average before and after, the
versions and why it stopped). A run stops at ``--max-steps`` env steps, at ``--max-wall`` seconds,
or once the last threshold is reached (``--run-past-threshold`` keeps it going to a cap). The
campaign is resumable: finished runs are skipped, an unfinished one (killed) is run again from the
start (its wall clock would be wrong otherwise). ``--max-runs N`` runs at most N pending runs and
exits, so that a wrapper can pause other work around each run, e.g.

    while .venv/bin/python bench/time_to_return.py pending; do
        /work/bg.sh stop; .venv/bin/python bench/time_to_return.py run --max-runs 1; /work/bg.sh cont
    done

Settings: proxrl ``proxrl.train.train(TrainConfig(algo=...))`` with the defaults a user gets
(``env_processes="auto"``, which is 2 on a 2-core machine with nothing else of proxrl running; 8
envs x 256 steps, obs and reward normalisation), progress bar and run directory off; *PC-PPO* is
the default constraint and fast update. SB3 ``PPO('MlpPolicy', 'Hopper-v5')`` with SB3's defaults
(n_steps 2048, batch 64, 10 epochs; no VecNormalize) at ``torch.set_num_threads(1)``; SBX the same
with ``sbx.PPO`` and the JAX settings of ``bench/sbx_ppo.py --tuned``. The returns are the training
episodes' (stochastic policy), as each library logs them (proxrl: the rollout's finished episodes;
SB3/SBX: the Monitor wrapper's).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import datetime as dt
import json
import os
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

T_PROCESS = time.perf_counter()
BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
THRESHOLDS = (1000.0, 2000.0, 2500.0)
PYTHONS = {
    "proxrl": ROOT / ".venv" / "bin" / "python",
    "sb3": BENCH / ".venv-sb3" / "bin" / "python",
    "sbx": BENCH / ".venv-sbx" / "bin" / "python",
}
# method -> (library, proxrl algo or None)
METHODS = {
    "proxrl PPO": ("proxrl", "ppo"),
    "proxrl PC-PPO": ("proxrl", "pc-ppo"),
    "SB3 PPO": ("sb3", None),
    "SBX PPO": ("sbx", None),
}
FIELDS = ["wall_s", "steps", "episodes", "mean_last10"]
XLA_ONE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def slug(method: str) -> str:
    return method.lower().replace(" ", "-")


def run_paths(out: Path, method: str, seed: int) -> tuple[Path, Path]:
    base = out / "raw" / f"{slug(method)}-seed{seed}"
    return base.with_suffix(".csv"), base.with_suffix(".json")


class Recorder:
    """Appends one CSV row per rollout and tells when to stop (used inside the run's process)."""

    def __init__(self, path: Path, max_steps: int, max_wall: float, stop_at: float | None) -> None:
        self.path, self.max_steps, self.max_wall, self.stop_at = path, max_steps, max_wall, stop_at
        self.returns: list[float] = []
        self.reason = ""
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = path.open("w", newline="")
        self._w = csv.writer(self._fh)
        self._w.writerow(FIELDS)

    def episodes(self, returns: list[float]) -> None:
        self.returns.extend(float(r) for r in returns)

    def row(self, steps: int) -> bool:
        """Write a row at ``steps`` env steps; True when the run should stop."""
        wall = time.perf_counter() - T_PROCESS
        last = self.returns[-10:]
        mean = sum(last) / len(last) if last else float("nan")
        self._w.writerow([f"{wall:.3f}", steps, len(self.returns), f"{mean:.3f}"])
        self._fh.flush()
        if steps >= self.max_steps:
            self.reason = f"max steps {self.max_steps}"
        elif wall >= self.max_wall:
            self.reason = f"max wall {self.max_wall:.0f} s"
        elif self.stop_at is not None and len(last) == 10 and mean >= self.stop_at:
            self.reason = f"reached {self.stop_at:.0f}"
        return bool(self.reason)

    def close(self) -> None:
        self._fh.close()


class _Stop(Exception):
    pass


def one_proxrl(algo: str, seed: int, rec: Recorder) -> dict[str, str]:
    import gymnasium
    import jax
    import mujoco

    import proxrl
    import proxrl.rollout as prollout
    from proxrl.config import TrainConfig
    from proxrl.train import train

    collect = prollout.Collector.collect

    def recording_collect(self, *a, **k):  # the rollout's finished episodes, unchanged
        out = collect(self, *a, **k)
        rec.episodes(out[1][0])
        return out

    prollout.Collector.collect = recording_collect
    iterations = -(-rec.max_steps // 2048)
    cfg = TrainConfig(algo=algo, seed=seed, total_steps=iterations * 2048, progress=False, run_dir=None)

    def callback(iteration: int, row: dict[str, float]) -> None:
        if rec.row((iteration + 1) * cfg.batch_size):
            raise _Stop

    try:
        result = train(cfg, callback=callback)
        env_processes = result.config.env_processes
    except _Stop:
        from proxrl.plan import resolve

        env_processes = resolve(cfg).processes
    return {
        "proxrl": proxrl.__version__,
        "jax": jax.__version__,
        "gymnasium": gymnasium.__version__,
        "mujoco": mujoco.__version__,
        "env_processes": str(env_processes),
    }


def one_sb3(lib: str, seed: int, rec: Recorder) -> dict[str, str]:
    if lib == "sbx":
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + XLA_ONE_THREAD).strip()
        import jax

        jax.config.update("jax_cpu_enable_async_dispatch", False)
        from sbx import PPO
    else:
        from stable_baselines3 import PPO
    import gymnasium
    import stable_baselines3
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)

    class Cb(BaseCallback):
        def _on_step(self) -> bool:
            rec.episodes([i["episode"]["r"] for i in self.locals["infos"] if "episode" in i])
            return True

        def _on_rollout_end(self) -> None:
            if rec.row(int(self.num_timesteps)):
                raise _Stop

    model = PPO("MlpPolicy", "Hopper-v5", seed=seed, verbose=0, **({"device": "cpu"} if lib == "sb3" else {}))
    with contextlib.suppress(_Stop):
        model.learn(total_timesteps=rec.max_steps + 2048, callback=Cb())
    import mujoco

    versions = {
        "stable_baselines3": stable_baselines3.__version__,
        "gymnasium": gymnasium.__version__,
        "mujoco": mujoco.__version__,
    }
    if lib == "sbx":
        import jax
        import sbx

        versions |= {"sbx": sbx.__version__, "jax": jax.__version__}
    else:
        versions["torch"] = torch.__version__
    return versions


def cmd_one(args: argparse.Namespace) -> None:
    lib, algo = METHODS[args.method]
    csv_path, done_path = run_paths(args.out, args.method, args.seed)
    done_path.unlink(missing_ok=True)
    load_before = os.getloadavg()
    started = dt.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
    rec = Recorder(csv_path, args.max_steps, args.max_wall, None if args.run_past_threshold else max(THRESHOLDS))
    try:
        versions = one_proxrl(algo, args.seed, rec) if lib == "proxrl" else one_sb3(lib, args.seed, rec)
    finally:
        rec.close()
    info = {
        "method": args.method,
        "seed": args.seed,
        "started": started,
        "wall_s": time.perf_counter() - T_PROCESS,
        "stopped": rec.reason or "training ended",
        "loadavg_before": load_before,
        "loadavg_after": os.getloadavg(),
        "max_steps": args.max_steps,
        "max_wall": args.max_wall,
        "versions": versions,
    }
    done_path.write_text(json.dumps(info, indent=1) + "\n")


def plan(methods: list[str], seeds: list[int]) -> list[tuple[str, int]]:
    return [(m, s) for s in seeds for m in methods]


def pending(out: Path, methods: list[str], seeds: list[int]) -> list[tuple[str, int]]:
    return [(m, s) for m, s in plan(methods, seeds) if not run_paths(out, m, s)[1].exists()]


def cmd_run(args: argparse.Namespace) -> None:
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "commands.txt").open("a").write(args.command + "\n")  # every run command, for the report
    todo = pending(args.out, args.methods, args.seeds)
    total = len(plan(args.methods, args.seeds))
    print(f"{total - len(todo)}/{total} runs done; {len(todo)} to run -> {args.out}", flush=True)
    for i, (method, seed) in enumerate(todo[: args.max_runs] if args.max_runs else todo):
        lib = METHODS[method][0]
        py = Path(getattr(args, f"{lib}_python") or PYTHONS[lib])
        if not py.exists():
            print(f"skip {method} seed {seed}: {py} is missing (see the docstring's setup)", flush=True)
            continue
        cmd = [str(py), str(Path(__file__).resolve()), "one", "--method", method, "--seed", str(seed)]
        cmd += ["--out", str(args.out), "--max-steps", str(args.max_steps), "--max-wall", str(args.max_wall)]
        cmd += ["--run-past-threshold"] if args.run_past_threshold else []
        env = dict(os.environ)
        if lib == "proxrl":
            env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        t = time.perf_counter()
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=args.max_wall + 600)
        if proc.returncode != 0:
            print(f"{method} seed {seed} FAILED ({proc.returncode}): {proc.stderr.strip()[-2000:]}", flush=True)
            continue
        info = json.loads(run_paths(args.out, method, seed)[1].read_text())
        print(f"[{i + 1}] {method} seed {seed}: {info['stopped']} after {time.perf_counter() - t:.0f} s", flush=True)
    methods, seeds = campaign(args.out, args.methods, args.seeds)
    render(args.out, methods, seeds, args.md, args.command)


def campaign(out: Path, methods: list[str], seeds: list[int]) -> tuple[list[str], list[int]]:
    """The methods and seeds the report covers after ``run --methods ... --seeds ...``: those asked for, plus
    every method and seed with a finished run in ``out`` (a run of some methods keeps the others in the report)."""
    found = {
        (m, int(p.stem.removeprefix(f"{slug(m)}-seed")))
        for m in METHODS
        for p in (out / "raw").glob(f"{slug(m)}-seed*.json")
    }
    kept = [m for m in METHODS if m in methods or any(mm == m for mm, _ in found)]
    return kept, sorted(set(seeds) | {s for _, s in found})


def read_run(out: Path, method: str, seed: int) -> list[dict[str, float]]:
    path = run_paths(out, method, seed)[0]
    with path.open(newline="") as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def first_reach(rows: list[dict[str, float]], threshold: float) -> dict[str, float] | None:
    """The first row whose mean of the last 10 episodes is at least ``threshold`` (10 episodes needed)."""
    for r in rows:
        if r["episodes"] >= 10 and r["mean_last10"] >= threshold:
            return r
    return None


def fmt_s(x: float) -> str:
    return f"{x:,.0f}"


def render(out: Path, methods: list[str], seeds: list[int], md: Path, command: str) -> None:
    """Write the summary table (``md``), its CSV and the plot from the finished runs in ``out``."""
    finished = [(m, s) for m, s in plan(methods, seeds) if run_paths(out, m, s)[1].exists()]
    done = {(m, s): json.loads(run_paths(out, m, s)[1].read_text()) for m, s in finished}
    runs = {k: read_run(out, *k) for k in done}
    summary = []
    for (m, s), rows in runs.items():
        for th in THRESHOLDS:
            hit = first_reach(rows, th)
            summary.append(
                {
                    "method": m,
                    "seed": s,
                    "threshold": int(th),
                    "wall_s": "" if hit is None else f"{hit['wall_s']:.1f}",
                    "steps": "" if hit is None else int(hit["steps"]),
                    "run_wall_s": f"{rows[-1]['wall_s']:.1f}" if rows else "",
                    "run_steps": int(rows[-1]["steps"]) if rows else "",
                }
            )
    with md.with_suffix(".csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(summary[0]) if summary else ["method"])
        w.writeheader()
        w.writerows(summary)
    plot(runs, methods, md.with_suffix(".png"))
    lines = [
        "# Time to return: Hopper-v5, wall clock on this machine",
        "",
        f"Command: `{command}` (from the repository root; see `bench/time_to_return.py` for the settings"
        + (
            "; the runs were made by "
            + ", ".join(f"`{c}`" for c in dict.fromkeys((out / "commands.txt").read_text().split("\n")) if c)
            if (out / "commands.txt").exists()
            else ""
        )
        + "). "
        f"Written {dt.datetime.now().strftime('%Y-%m-%d %H:%M:%S')} "
        f"from the runs in `{os.path.relpath(out, ROOT)}/raw/` "
        "(one CSV per run, one row per rollout: wall s since the process started, env steps, episodes, "
        "mean of the last 10 training episodes).",
        "",
        f"![return against wall-clock seconds]({md.with_suffix('.png').name})",
        "",
        "Seconds until the mean return of the last 10 training episodes first reaches the threshold, counted "
        "from the start of the run's process (imports, env creation and compilation included); median "
        "(min–max) over the seeds that reached it, and how many did within the run's caps.",
        "",
        "| method | seeds run | " + " | ".join(f"to {th:,.0f}: s (env steps)" for th in THRESHOLDS) + " |",
        "|---|---|" + "---|" * len(THRESHOLDS),
    ]
    for m in methods:
        mine = [s for mm, s in runs if mm == m]
        if not mine:
            lines.append(f"| {m} | 0 |" + " not run |" * len(THRESHOLDS))
            continue
        cells = []
        for th in THRESHOLDS:
            hits = [first_reach(runs[(m, s)], th) for s in mine]
            ok = [h for h in hits if h is not None]
            if not ok:
                cells.append(f"none of {len(mine)}")
                continue
            ws, st = [h["wall_s"] for h in ok], [h["steps"] for h in ok]
            span = f" ({fmt_s(min(ws))}–{fmt_s(max(ws))})" if len(ok) > 1 else ""
            med = f"{fmt_s(statistics.median(ws))}{span} s ({statistics.median(st) / 1e3:,.0f}k)"
            cells.append(f"{med}; {len(ok)}/{len(mine)}")
        lines.append(f"| {m} | {len(mine)} | " + " | ".join(cells) + " |")
    caps = sorted({(int(i["max_steps"]), float(i["max_wall"])) for i in done.values()})
    caps_txt = "; ".join(f"{st:,} env steps or {wl:,.0f} s" for st, wl in caps) or "none"
    lines += ["", f"Caps per run: {caps_txt} (a run also stops once the last threshold is reached)."]
    lines += ["", "## Runs", ""]
    lines += [
        "*steps/s* is the run's env steps over its wall seconds (start-up included); *ran beside* names the "
        "runs of this campaign whose time overlapped this one's (two drivers run at once; none should), "
        "so a reader can tell which runs shared the machine.",
        "",
    ]
    lines += [
        "| method | seed | started | stopped | wall s | env steps | steps/s | ran beside | load before | load after |"
    ]
    lines += ["|---|---|---|---|---|---|---|---|---|---|"]
    spans = run_spans(done)
    for (m, s), info in sorted(done.items(), key=lambda kv: (methods.index(kv[0][0]), kv[0][1])):
        rows = runs[(m, s)]
        steps = int(rows[-1]["steps"]) if rows else 0
        beside = ", ".join(f"{mm} {ss}" for mm, ss in overlapping(spans, (m, s))) or "–"
        lines.append(
            f"| {m} | {s} | {info['started']} | {info['stopped']} | {info['wall_s']:.0f} | "
            f"{steps:,} | {steps / info['wall_s']:,.0f} | {beside} | "
            f"{info['loadavg_before'][0]:.2f} | {info['loadavg_after'][0]:.2f} |"
        )
    lines += ["", "Versions (each method's venv):", ""]
    for m in methods:
        vers = [info["versions"] for (mm, _s), info in done.items() if mm == m]
        if vers:
            lines.append(f"- {m}: " + ", ".join(f"{k} {v}" for k, v in sorted(vers[-1].items())))
    lines += ["", f"Per-threshold numbers of every run: `{md.with_suffix('.csv').name}`."]
    md.write_text("\n".join(lines) + "\n")
    print(f"wrote {md}, {md.with_suffix('.csv')} and {md.with_suffix('.png')}")


def run_spans(done: dict[tuple[str, int], dict]) -> dict[tuple[str, int], tuple[float, float]]:
    """Each finished run's (start, end) in seconds since the epoch, from its start time and wall seconds."""
    fmt = "%Y-%m-%d %H:%M:%S"
    out = {}
    for key, info in done.items():
        t0 = dt.datetime.strptime(info["started"], fmt).timestamp()
        out[key] = (t0, t0 + float(info["wall_s"]))
    return out


def overlapping(spans: dict[tuple[str, int], tuple[float, float]], key: tuple[str, int]) -> list[tuple[str, int]]:
    """The other runs whose time overlapped run ``key``'s by more than 1 s (start times have 1 s resolution)."""
    a0, a1 = spans[key]
    return sorted(k for k, (b0, b1) in spans.items() if k != key and min(a1, b1) - max(a0, b0) > 1.0)


def method_style(method: str) -> tuple[str, str]:
    """The colour (the project's :func:`proxrl.plotting.method_color`: proxrl PPO blue, PC-PPO red) and
    line style (peers dashed) of ``method`` in the figure."""
    from proxrl.plotting import method_color

    lib = METHODS[method][0]
    name = slug(method).removeprefix("proxrl-")
    return method_color(name), "-" if lib == "proxrl" else "--"


def plot(runs: dict[tuple[str, int], list[dict[str, float]]], methods: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5), dpi=120)
    for m in methods:
        color, style = method_style(m)
        first = True
        for (mm, _s), rows in sorted(runs.items()):
            if mm != m:
                continue
            pts = [(r["wall_s"], r["mean_last10"]) for r in rows if r["episodes"] >= 10]
            if not pts:
                continue
            xs, ys = zip(*pts, strict=True)
            ax.plot(xs, ys, color=color, ls=style, lw=1.2, alpha=0.8, label=m if first else None)
            first = False
    for th in THRESHOLDS:
        ax.axhline(th, color="grey", lw=0.6, ls=":")
    ax.set_xlabel("wall-clock seconds since the run's process started")
    ax.set_ylabel("mean return of the last 10 training episodes")
    ax.set_title("Hopper-v5 on this machine: one line per seed")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    out_default = ROOT / "results" / "bench" / "time_to_return"
    for name in ("run", "one", "render", "pending"):
        q = sub.add_parser(name)
        q.add_argument("--out", type=Path, default=out_default, help="folder of the per-run files")
        q.add_argument("--max-steps", type=int, default=1_000_000, help="env steps per run at most")
        q.add_argument("--max-wall", type=float, default=1800.0, help="wall seconds per run at most")
        q.add_argument("--run-past-threshold", action="store_true", help="do not stop at the last threshold")
        if name == "one":
            q.add_argument("--method", choices=list(METHODS), required=True)
            q.add_argument("--seed", type=int, required=True)
        else:
            q.add_argument("--methods", nargs="+", choices=list(METHODS), default=list(METHODS))
            q.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
            q.add_argument("--md", type=Path, default=ROOT / "results" / "bench" / "time_to_return.md")
        if name == "run":
            q.add_argument("--max-runs", type=int, default=0, help="run at most this many pending runs (0: all)")
            for lib in PYTHONS:
                q.add_argument(f"--{lib}-python", default=None, help=f"python of the {lib} runs ({PYTHONS[lib]})")
    args = p.parse_args()
    argv = getattr(sys, "orig_argv", [sys.executable, *sys.argv])
    args.command = shlex.join(os.path.relpath(a, ROOT) if a.startswith(str(ROOT) + "/") else a for a in argv)
    if args.cmd == "one":
        cmd_one(args)
    elif args.cmd == "run":
        cmd_run(args)
    elif args.cmd == "pending":
        todo = pending(args.out, args.methods, args.seeds)
        print(f"{len(todo)} runs pending")
        sys.exit(0 if todo else 1)
    else:
        render(args.out, args.methods, args.seeds, args.md, args.command)


if __name__ == "__main__":
    main()
