"""``proxrl sweep SPEC.toml``: a grid or random search over any config fields, as a resumable run set.

A spec is a small TOML file::

    name = "k-sweep"
    seeds = [0, 1, 2]                       # every configuration runs with each seed
    exclude = [{algo = "ppo", "proximity.k" = 0.1}]   # optional (before the tables): drop the grid
                                            # combinations matching every key of one entry

    [base]                                  # any TrainConfig fields; dotted names reach nested ones
    env = "InvertedPendulum-v5"
    total_steps = 50_000
    "ppo.num_steps" = 128

    [grid]                                  # the cartesian product of these lists
    algo = ["ppo", "pc-ppo"]
    "proximity.k" = [0.01, 0.1]

    [[configs]]                             # optional: listed configurations, each crossed with
    algo = "ppo"                            # the grid (one configuration per table; for methods
    "ppo.ent_coef" = 0.01                   # that differ in which fields they set)
    [[configs]]
    algo = "pc-ppo"

    [random]                                # optional: n configurations sampled (seeded) from
    n = 4                                   # {log_uniform = [lo, hi]}, {uniform = [lo, hi]} or
    "ppo.learning_rate" = {log_uniform = [1e-4, 1e-3]}   # {choice = [...]}
    sample_seed = 0

Trials run in parallel on this machine (``--workers``), or on Ray (``--backend ray``, the optional
extra ``proxrl[ray]``). Results land in ``OUT/trials/<config>_seed<s>/`` (run directories) with
``OUT/sweep.json`` describing them, whichever the backend; ``proxrl summarize OUT`` aggregates
them and ``proxrl plot OUT/trials/*`` draws them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from proxrl.analysis import bootstrap_ci, final_return, iqm, read_metrics
from proxrl.config import ConfigError, TrainConfig, closest, from_dict, to_dict, validate
from proxrl.experiments.runset import Unit, run_units

__all__ = ["load_spec", "apply_overrides", "sweep_units", "run_sweep", "summarize_sweep", "trial_finished"]


def apply_overrides(cfg: Any, overrides: dict[str, Any]) -> Any:
    """``cfg`` with dotted-name fields replaced, e.g. ``{"proximity.k": 0.1, "algo": "ppo"}``."""
    for key, value in overrides.items():
        cfg = _set(cfg, key.split("."), value, key)
    return cfg


def _set(obj: Any, path: list[str], value: Any, full: str) -> Any:
    names = [f.name for f in dataclasses.fields(obj)]
    head = path[0]
    if head not in names:
        raise ConfigError(full, value, f"{head!r} is not a field of {type(obj).__name__}{closest(head, names)}")
    if len(path) == 1:
        current = getattr(obj, head)
        if isinstance(current, tuple) and isinstance(value, list):
            value = tuple(value)
        return dataclasses.replace(obj, **{head: value})
    return dataclasses.replace(obj, **{head: _set(getattr(obj, head), path[1:], value, full)})


def load_spec(path: Path | str) -> dict[str, Any]:
    """Read and check a sweep spec."""
    try:
        spec = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ConfigError("spec", str(path), f"must be a readable TOML file ({e})") from None
    unknown = set(spec) - {"name", "seeds", "base", "grid", "configs", "random", "exclude"}
    if unknown:
        raise ConfigError("spec", sorted(unknown), "allowed keys are name, seeds, base, grid, configs, random, exclude")
    listed = spec.get("configs", [])
    if not isinstance(listed, list) or not all(isinstance(c, dict) and c for c in listed):
        raise ConfigError("configs", listed, "must be a list of non-empty tables ([[configs]]) of config fields")
    grid = spec.get("grid", {})
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"grid.{key}", values, "must be a non-empty list")
    exclude = spec.get("exclude", [])
    if not isinstance(exclude, list) or not all(isinstance(e, dict) and e for e in exclude):
        raise ConfigError("exclude", exclude, "must be a list of non-empty tables of grid values")
    for e in exclude:
        for key in e:
            if key not in grid:
                raise ConfigError(f"exclude.{key}", e[key], f"must be a grid key{closest(key, list(grid))}")
    return spec


def _sample(rng: np.random.Generator, dist: dict[str, Any], key: str) -> Any:
    if "log_uniform" in dist:
        lo, hi = dist["log_uniform"]
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    if "uniform" in dist:
        lo, hi = dist["uniform"]
        return float(rng.uniform(lo, hi))
    if "choice" in dist:
        return dist["choice"][int(rng.integers(len(dist["choice"])))]
    raise ConfigError(
        f"random.{key}", dist, "must be {log_uniform = [lo, hi]}, {uniform = [lo, hi]} or {choice = [...]}"
    )


def configurations(spec: dict[str, Any]) -> list[dict[str, Any]]:
    """The list of override dicts (without seed) the spec describes."""
    grid = spec.get("grid", {})
    combos = [dict(zip(grid, values, strict=True)) for values in itertools.product(*grid.values())] or [{}]
    exclude = spec.get("exclude", [])
    combos = [c for c in combos if not any(all(c.get(k) == v for k, v in e.items()) for e in exclude)]
    listed = spec.get("configs", [])
    if listed:
        combos = [c | one for c in combos for one in listed]
    rand = dict(spec.get("random", {}))
    if rand:
        n = int(rand.pop("n", 1))
        rng = np.random.default_rng(int(rand.pop("sample_seed", 0)))
        samples = [{k: _sample(rng, d, k) for k, d in rand.items()} for _ in range(n)]
        combos = [c | s for c in combos for s in samples]
    return combos


def _config_id(overrides: dict[str, Any]) -> str:
    text = json.dumps(overrides, sort_keys=True)
    label = "_".join(f"{k.split('.')[-1]}={v}" for k, v in overrides.items())[:60] or "base"
    return f"{label}-{hashlib.sha1(text.encode()).hexdigest()[:6]}".replace("/", "-")


def sweep_units(spec: dict[str, Any], out: Path) -> list[tuple[Unit, dict[str, Any]]]:
    """One unit per (configuration, seed), each validated before anything runs."""
    base = apply_overrides(TrainConfig(progress=False, tensorboard=False), spec.get("base", {}))
    seeds = spec.get("seeds", [base.seed])
    units = []
    for overrides in configurations(spec):
        cid = _config_id(overrides)
        for seed in seeds:
            cfg = apply_overrides(base, overrides)
            cfg = dataclasses.replace(cfg, seed=int(seed), run_dir=str(out / "trials" / f"{cid}_seed{seed}"))
            validate(cfg)
            units.append((Unit(cid, int(seed), cfg), overrides))
    return units


def run_sweep(
    spec_path: Path | str, out: Path | str, workers: int = 1, backend: str = "local", ray_address: str | None = None
) -> Path:
    """Run every trial of the spec (skipping finished ones); returns the sweep folder."""
    spec = load_spec(spec_path)
    out = Path(out)
    units = sweep_units(spec, out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = {
        "name": spec.get("name", out.name),
        "spec": spec,
        "trials": [
            {
                "config_id": u.method,
                "seed": u.seed,
                "overrides": o,
                "run_dir": str(Path(u.config.run_dir)),
                "config": to_dict(u.config),
            }
            for u, o in units
        ],
    }
    (out / "sweep.json").write_text(json.dumps(manifest, indent=2, default=str) + "\n")
    if backend == "local":
        run_units([u for u, _ in units], workers)
    elif backend == "ray":
        from proxrl.experiments.ray_backend import run_units_ray

        run_units_ray([u for u, _ in units], ray_address)
    else:
        raise ConfigError("backend", backend, "must be local or ray")
    return out


def trial_finished(metrics: dict[str, np.ndarray], cfg: TrainConfig) -> bool:
    """Whether a run's metrics reach its last iteration (``num_iterations * batch_size`` steps)."""
    steps = metrics["global_step"]
    return len(steps) > 0 and steps.max() >= cfg.num_iterations * cfg.batch_size


def summarize_sweep(out: Path | str, window_fraction: float = 0.1) -> list[dict[str, Any]]:
    """Per configuration: finished trials, final return mean / IQM / 95% CI; writes OUT/summary.csv, best first."""
    out = Path(out)
    manifest = json.loads((out / "sweep.json").read_text())
    groups: dict[str, dict[str, Any]] = {}
    for t in manifest["trials"]:
        csv_path = Path(t["run_dir"]) / "metrics.csv"
        if not csv_path.is_absolute() and not csv_path.exists():
            csv_path = out / "trials" / Path(t["run_dir"]).name / "metrics.csv"
        if not csv_path.exists():
            continue
        m = read_metrics(csv_path)
        cfg = from_dict(t["config"])
        total = cfg.total_steps
        if not trial_finished(m, cfg):
            continue  # still running or interrupted: its return is not final
        g = groups.setdefault(t["config_id"], {"overrides": t["overrides"], "finals": []})
        g["finals"].append(final_return(m["global_step"], m["episodic_return"], max(1, int(total * window_fraction))))
    rows = []
    for cid, g in groups.items():
        f = np.array(g["finals"])
        lo, hi = bootstrap_ci(f) if len(f) > 1 else (float("nan"), float("nan"))
        rows.append(
            {
                "config_id": cid,
                **{k: g["overrides"][k] for k in g["overrides"]},
                "trials": len(f),
                "final_mean": float(f.mean()),
                "final_iqm": iqm(f),
                "ci95_lo": lo,
                "ci95_hi": hi,
            }
        )
    rows.sort(key=lambda r: -r["final_iqm"])
    cols = list(dict.fromkeys(k for r in rows for k in r))
    with open(out / "summary.csv", "w") as fh:
        fh.write(",".join(cols) + "\n")
        for r in rows:
            fh.write(",".join(str(r.get(c, "")) for c in cols) + "\n")
    return rows
