"""Start-up of proxrl, piece by piece: imports, `proxrl --help`, and a 2,048-step PC-PPO Hopper run, cold and warm.

    .venv/bin/python bench/startup.py --repeats 3      # ~3 min on the 2-core machine
    git archive REV | tar -x -C /tmp/rev && .venv/bin/python bench/startup.py --repeats 3 --against /tmp/rev

Every measurement is a fresh subprocess. ``--against DIR`` also measures another commit's tree (copied into DIR)
and this one side by side, round by round in alternating order: ``proxrl --help``, the cold and warm runs, and
``proxrl eval RUN --episodes 1`` of a saved 2,048-step run.

For the run, a small driver times the imports and ``train()``,
and JAX's monitoring events split the run's compile work into tracing (jaxpr), lowering (MLIR) and XLA's
backend compile, and count the compile requests that the persistent cache served. "Cold" runs use an
empty cache folder (``PROXRL_JAX_CACHE``), "warm" runs the folder the cold run just filled, which is what
a user's second run finds. The rest of ``train()`` (env construction and the worker's spawn, the first
reset, the one iteration itself, writing nothing: no run dir) is ``train - trace - lower - compile``.
Medians over ``--repeats``; the load average before each run is recorded, so a loaded machine shows.
Writes ``results/bench/startup.md`` and ``results/bench/startup.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "bench"
MODULES = ("numpy", "jax", "flax", "optax", "gymnasium", "mujoco", "tyro", "rich", "matplotlib", "proxrl", "proxrl.cli")

_IMPORT = "import time; t = time.perf_counter(); import {m}; print(time.perf_counter() - t)"

_RUN = r"""
import json, time
t0 = time.perf_counter()
from jax import monitoring
d = {"trace": 0.0, "lower": 0.0, "compile": 0.0, "requests": 0, "hits": 0}
NAMES = {"/jax/core/compile/jaxpr_trace_duration": "trace",
         "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
         "/jax/core/compile/backend_compile_duration": "compile"}
def on_duration(name, secs, **kw):
    if name in NAMES:
        d[NAMES[name]] += secs
def on_event(name, **kw):
    if name == "/jax/compilation_cache/compile_requests_use_cache":
        d["requests"] += 1
    elif name == "/jax/compilation_cache/cache_hits":
        d["hits"] += 1
monitoring.register_event_duration_secs_listener(on_duration)
monitoring.register_event_listener(on_event)
import proxrl
from proxrl import TrainConfig, train
t1 = time.perf_counter()
train(TrainConfig(env="Hopper-v5", algo="pc-ppo", total_steps=2048, progress=False, tensorboard=False))
t2 = time.perf_counter()
d |= {"imports": t1 - t0, "train": t2 - t1}
print(json.dumps(d))
"""


def _loadavg() -> float:
    return os.getloadavg()[0]


def _python(code: str, env: dict[str, str], cwd: Path = ROOT) -> tuple[float, str]:
    """Run ``code`` in a fresh interpreter in ``cwd`` (first on its sys.path: the tree whose proxrl it runs)."""
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=cwd, capture_output=True, text=True, check=True)
    return time.perf_counter() - t, out.stdout.strip().splitlines()[-1]


def measure(repeats: int) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    imports = {m: [] for m in MODULES}
    for _ in range(repeats):
        for m in MODULES:
            imports[m].append(float(_python(_IMPORT.format(m=m), env)[1]))
    helps = []
    proxrl_bin = Path(sys.executable).with_name("proxrl")
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run([str(proxrl_bin), "--help"], env=env, capture_output=True, check=True)
        helps.append(time.perf_counter() - t)
    runs: dict[str, list[dict]] = {"cold": [], "warm": []}
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as cache:
            for kind in ("cold", "warm"):
                load = _loadavg()
                wall, line = _python(_RUN, env | {"PROXRL_JAX_CACHE": cache})
                runs[kind].append(json.loads(line) | {"process": wall, "loadavg": load})
    return {"imports": imports, "help": helps, "runs": runs, "eval": _eval_times(proxrl_bin, env, repeats)}


def _eval_times(proxrl_bin: Path, env: dict[str, str], repeats: int) -> list[float]:
    """``proxrl eval RUN --episodes 1``, whole process, with a warm cache: RUN is a saved 2,048-step run."""
    with tempfile.TemporaryDirectory() as tmp:
        run, cache = Path(tmp) / "run", {"PROXRL_JAX_CACHE": str(Path(tmp) / "cache")}
        train = ["train", "--env", "Hopper-v5", "--algo", "pc-ppo", "--total-steps", "2048", "--run-dir", str(run)]
        subprocess.run([str(proxrl_bin), *train, "--no-progress"], env=env | cache, capture_output=True, check=True)
        argv = [str(proxrl_bin), "eval", str(run), "--episodes", "1"]
        subprocess.run(argv, env=env | cache, capture_output=True, check=True)  # fills the cache
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            subprocess.run(argv, env=env | cache, capture_output=True, check=True)
            times.append(time.perf_counter() - t)
        return times


def _tree_env(tree: Path) -> dict[str, str]:
    """The environment that runs ``tree``'s proxrl (first on PYTHONPATH, before the editable install)."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(tree), os.environ.get("PYTHONPATH")]))}


def side_by_side(other: Path, repeats: int) -> dict:
    """``proxrl --help``, a cold and a warm 2,048-step run and ``proxrl eval``, of this tree and of ``other`` (a
    copy of another commit: ``git archive REV | tar -x -C DIR``), interleaved round by round (the order
    alternates), so that both see the same load."""
    trees = {"this": ROOT, "other": other.resolve()}
    proxrl_bin = Path(sys.executable).with_name("proxrl")
    out = {k: {"help": [], "cold": [], "warm": [], "eval": [], "loadavg": []} for k in trees}
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        train = ["train", "--env", "Hopper-v5", "--algo", "pc-ppo", "--total-steps", "2048", "--run-dir", str(run)]
        env0 = _tree_env(ROOT) | {"PROXRL_JAX_CACHE": str(Path(tmp) / "cache-this")}
        subprocess.run([str(proxrl_bin), *train, "--no-progress"], env=env0, capture_output=True, check=True)
        evals = {k: [str(proxrl_bin), "eval", str(run), "--episodes", "1"] for k in trees}
        for k, tree in trees.items():  # fills each tree's eval cache
            env = _tree_env(tree) | {"PROXRL_JAX_CACHE": str(Path(tmp) / f"cache-{k}")}
            subprocess.run(evals[k], env=env, cwd=tree, capture_output=True, check=True)
        for i in range(repeats):
            for k in list(trees) if i % 2 == 0 else list(trees)[::-1]:
                env = _tree_env(trees[k])
                out[k]["loadavg"].append(_loadavg())
                t = time.perf_counter()
                subprocess.run([str(proxrl_bin), "--help"], env=env, cwd=trees[k], capture_output=True, check=True)
                out[k]["help"].append(time.perf_counter() - t)
                with tempfile.TemporaryDirectory() as cache:
                    for kind in ("cold", "warm"):
                        wall, line = _python(_RUN, env | {"PROXRL_JAX_CACHE": cache}, cwd=trees[k])
                        out[k][kind].append(json.loads(line) | {"process": wall})
                t = time.perf_counter()
                eval_env = env | {"PROXRL_JAX_CACHE": str(Path(tmp) / f"cache-{k}")}
                subprocess.run(evals[k], env=eval_env, cwd=trees[k], capture_output=True, check=True)
                out[k]["eval"].append(time.perf_counter() - t)
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return {"other_path": str(other), "this_commit": commit.stdout.strip()} | out


def _med(xs: list[float]) -> float:
    return statistics.median(xs)


def render(data: dict) -> str:
    m = data["machine"]
    lines = [
        "# Start-up, piece by piece",
        "",
        f"`.venv/bin/python bench/startup.py --repeats {data['repeats']}`, {data['when']}; "
        f"{m['cpu']} ({m['isa']}), {os.cpu_count()} cores; jax {data['versions'].get('jax')}, "
        f"mujoco {data['versions'].get('mujoco')}. Medians of {data['repeats']} fresh processes.",
        "",
        "## Imports (each in a fresh interpreter, with what it imports)",
        "",
        "| module | s |",
        "|---|---|",
    ]
    lines += [f"| `{k}` | {_med(v):.2f} |" for k, v in data["imports"].items()]
    lines += ["", f"`proxrl --help`, whole process: **{_med(data['help']):.2f} s**", ""]
    if data.get("eval"):
        lines += [
            f"`proxrl eval RUN --episodes 1` (a saved 2,048-step run, warm cache), whole process: "
            f"**{_med(data['eval']):.2f} s**",
            "",
        ]
    lines += [
        "## A 2,048-step PC-PPO run on Hopper-v5 (`TrainConfig(env='Hopper-v5', algo='pc-ppo', total_steps=2048)`)",
        "",
        "| cache | process s | imports s | train() s | trace s | lower s | XLA compile s | rest of train() s |"
        " compiles from cache | load avg before |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for kind in ("cold", "warm"):
        rs = data["runs"][kind]
        g = {k: _med([r[k] for r in rs]) for k in ("process", "imports", "train", "trace", "lower", "compile")}
        rest = _med([r["train"] - r["trace"] - r["lower"] - r["compile"] for r in rs])
        hits = f"{_med([r['hits'] for r in rs]):.0f} of {_med([r['requests'] for r in rs]):.0f}"
        load = max(r["loadavg"] for r in rs)
        lines.append(
            f"| {kind} | **{g['process']:.2f}** | {g['imports']:.2f} | {g['train']:.2f} | {g['trace']:.2f} | "
            f"{g['lower']:.2f} | {g['compile']:.2f} | {rest:.2f} | {hits} | {load:.2f} |"
        )
    lines += [
        "",
        "*rest of train()*: env construction and the env worker's spawn, the first reset, the one iteration "
        "(256 vector steps of 8 envs, 1 update) and its row; *trace* and *lower* are JAX's "
        "jaxpr tracing and MLIR lowering, which the persistent cache does not save (they run before its key "
        "is known); *XLA compile* is what it does save. The done-when of issue 36: warm <= 3 s, cold <= 6 s.",
        "",
    ]
    vs = data.get("against")
    if vs:
        lines += [
            f"## Side by side with `{vs['other_path']}` (`--against`; this tree: commit {vs['this_commit']} and its "
            "working tree), interleaved round by round",
            "",
            "| measure, median s | other | this |",
            "|---|---|---|",
        ]
        rows = [
            ("`proxrl --help`", lambda r: _med(r["help"])),
            ("`proxrl eval RUN --episodes 1`", lambda r: _med(r["eval"])),
        ]
        for kind in ("cold", "warm"):
            rows += [
                (f"{kind} run, process", lambda r, k=kind: _med([x["process"] for x in r[k]])),
                (f"{kind} run, trace + lower", lambda r, k=kind: _med([x["trace"] + x["lower"] for x in r[k]])),
                (f"{kind} run, XLA compile", lambda r, k=kind: _med([x["compile"] for x in r[k]])),
                (f"{kind} run, compile requests", lambda r, k=kind: _med([x["requests"] for x in r[k]])),
            ]
        for name, f in rows:
            lines.append(f"| {name} | {f(vs['other']):.2f} | **{f(vs['this']):.2f}** |")
        loads = vs["this"]["loadavg"] + vs["other"]["loadavg"]
        lines += ["", f"Load average before each round: {min(loads):.2f}-{max(loads):.2f}.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--render-only", action="store_true", help="rebuild startup.md from startup.json")
    p.add_argument("--against", type=Path, help="also measure this copy of another commit's tree, side by side")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error(f"--repeats must be >= 1, got {args.repeats}")
    sys.path.insert(0, str(ROOT))
    from proxrl.loop import versions
    from proxrl.provenance import machine

    path = OUT / "startup.json"
    if args.render_only:
        data = json.loads(path.read_text())
    else:
        data = measure(args.repeats) | {"repeats": args.repeats}
        if args.against is not None:
            data["against"] = side_by_side(args.against, args.repeats)
        data |= {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": machine()}
        data["versions"] = versions()
        OUT.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=1) + "\n")
    (OUT / "startup.md").write_text(render(data))
    print((OUT / "startup.md").read_text())


if __name__ == "__main__":
    main()
