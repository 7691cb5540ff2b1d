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
from proxrl.config import INT32_MAX, ConfigError, TrainConfig, closest, from_dict, to_dict, validate
from proxrl.runsets.runset import RunSetInterrupted, Unit, interrupted_line, run_units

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


SECTIONS = ("base", "grid", "configs", "random")
"""The parts of a spec that say what to train (one of them at least)."""


def load_spec(path: Path | str) -> dict[str, Any]:
    """Read and check a sweep spec: UTF-8 TOML, not empty, every key of the right type (ConfigError naming
    it otherwise). The config values themselves are checked by :func:`sweep_units` (``validate``)."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError("spec", str(path), "is a folder; give the TOML spec file (see docs/sweeps.md)")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ConfigError("spec", str(path), f"must be a readable TOML file ({e.strerror or e})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(
            "spec",
            str(path),
            f"is not UTF-8 text (byte {data[e.start]:#04x} at offset {e.start}): a spec is a TOML file",
        ) from None
    try:
        spec = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("spec", str(path), f"must be a readable TOML file ({e})") from None
    unknown = set(spec) - {"name", "seeds", *SECTIONS, "exclude"}
    if unknown:
        raise ConfigError("spec", sorted(unknown), "allowed keys are name, seeds, base, grid, configs, random, exclude")
    if not any(spec.get(k) for k in SECTIONS):
        raise ConfigError(
            "spec",
            str(path),
            "says nothing to train: give a [base] table, a [grid], [[configs]] or [random] (an empty spec would "
            "train proxrl's default run, 1M steps of Hopper-v5); see docs/sweeps.md",
        )
    _check_spec_types(spec)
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


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_spec_types(spec: dict[str, Any]) -> None:
    """ConfigError for a key of the spec's own of the wrong type: name, seeds, the tables, [random]'s n,
    sample_seed and distributions."""
    name = spec.get("name")
    if name is not None and (not isinstance(name, str) or not name.strip() or "/" in name or name in (".", "..")):
        raise ConfigError("name", name, "must be a non-empty string usable as a folder name (no '/')")
    if "seeds" in spec:
        seeds = spec["seeds"]
        if not isinstance(seeds, list) or not seeds:
            raise ConfigError("seeds", seeds, "must be a non-empty list of integers, e.g. seeds = [0, 1, 2]")
        bad = [s for s in seeds if not _is_int(s) or not 0 <= s <= INT32_MAX]
        if bad:
            raise ConfigError("seeds", seeds, f"must be integers in [0, {INT32_MAX:,}] (not {bad[0]!r})")
        if len(set(seeds)) < len(seeds):
            raise ConfigError("seeds", seeds, "must not repeat a seed (two trials would share one run directory)")
    for key, kind in (("base", "a table ([base])"), ("grid", "a table ([grid])"), ("random", "a table ([random])")):
        if key in spec and not isinstance(spec[key], dict):
            raise ConfigError(key, spec[key], f"must be {kind} of config fields")
    rand = spec.get("random", {})
    if "n" in rand and (not _is_int(rand["n"]) or not 1 <= rand["n"] <= 100_000):
        raise ConfigError("random.n", rand["n"], "must be an integer in [1, 100,000]")
    if "sample_seed" in rand and (not _is_int(rand["sample_seed"]) or rand["sample_seed"] < 0):
        raise ConfigError("random.sample_seed", rand["sample_seed"], "must be an integer >= 0")
    for key, dist in rand.items():
        if key in ("n", "sample_seed"):
            continue
        _check_distribution(key, dist)


def _check_distribution(key: str, dist: Any) -> None:
    shapes = "{log_uniform = [lo, hi]}, {uniform = [lo, hi]} or {choice = [...]}"
    if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in ("log_uniform", "uniform", "choice"):
        raise ConfigError(f"random.{key}", dist, f"must be {shapes}")
    kind, values = next(iter(dist.items()))
    if kind == "choice":
        if not isinstance(values, list) or not values:
            raise ConfigError(f"random.{key}", dist, "choice must be a non-empty list")
        return
    ok = isinstance(values, list) and len(values) == 2 and all(_is_int(v) or isinstance(v, float) for v in values)
    if not ok or not all(math.isfinite(v) for v in values) or not values[0] < values[1]:
        raise ConfigError(f"random.{key}", dist, f"{kind} must be [lo, hi], two finite numbers with lo < hi")
    if kind == "log_uniform" and values[0] <= 0:
        raise ConfigError(f"random.{key}", dist, "log_uniform needs lo > 0")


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
        from proxrl.runsets.ray_backend import run_units_ray

        try:
            run_units_ray([u for u, _ in units], ray_address)
        except KeyboardInterrupt:  # Ray Tune stops its trials on Ctrl-C; say what is on disk as locally
            raise RunSetInterrupted(interrupted_line([u for u, _ in units])) from None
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
    try:
        manifest = json.loads((out / "sweep.json").read_text())
        trials = manifest["trials"]
        if not isinstance(trials, list) or not all(isinstance(t, dict) and "run_dir" in t for t in trials):
            raise TypeError("its trials are not a list of run directories")
    except (ValueError, KeyError, TypeError) as e:
        why = f"holds a sweep.json that proxrl sweep did not write ({type(e).__name__}: {e})"
        raise ConfigError("sweep_dir", str(out), why) from None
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
