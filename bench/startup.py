"""Start-up of proxrl, piece by piece: imports, `proxrl --help`, and a 2,048-step PC-PPO Hopper run, cold and warm.

    .venv/bin/python bench/startup.py --repeats 3      # ~3 min on the 2-core machine

Every measurement is a fresh subprocess. For the run, a small driver times the imports and ``train()``,
and JAX's monitoring events split the run's compile work into tracing (jaxpr), lowering (MLIR) and XLA's
backend compile, and count the compile requests that the persistent cache served. "Cold" runs use an
empty cache folder (``PROXRL_JAX_CACHE``), "warm" runs the folder the cold run just filled, which is what
a user's second run finds. The rest of ``train()`` (env construction and the worker's spawn, the first
reset, the two iterations themselves, writing nothing: no run dir) is ``train - trace - lower - compile``.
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


def _python(code: str, env: dict[str, str]) -> tuple[float, str]:
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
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
    return {"imports": imports, "help": helps, "runs": runs, "repeats": repeats}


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
        "*rest of train()*: env construction and the env worker's spawn, the first reset, the two iterations "
        "(4,096 policy calls and 2 updates) and the first iteration's row; *trace* and *lower* are JAX's "
        "jaxpr tracing and MLIR lowering, which the persistent cache does not save (they run before its key "
        "is known); *XLA compile* is what it does save. The done-when of issue 36: warm <= 3 s, cold <= 6 s.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--render-only", action="store_true", help="rebuild startup.md from startup.json")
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
        data = measure(args.repeats)
        data |= {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": machine()}
        data["versions"] = versions()
        OUT.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=1) + "\n")
    (OUT / "startup.md").write_text(render(data))
    print((OUT / "startup.md").read_text())


if __name__ == "__main__":
    main()
