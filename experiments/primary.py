"""The primary family of issue 35 (experiments/PRIMARY.md): its measures, its claims and its equal-terms tuning.

    .venv/bin/python experiments/power.py                      # the power analysis (results/primary/POWER.md)
    PYTHONPATH=. nice -n 19 .venv/bin/python experiments/primary.py run --task hopper --stage 1 --workers 2
    .venv/bin/python experiments/primary.py collect --task hopper --sweeps /work/wtstudy/runs/sweeps  # copy finished

This module holds what PRIMARY.md fixes in advance, so that the power analysis, the tuning and the final
analysis read the same definitions:

* :func:`smoothed_return` and :func:`max_drawdown`: the stability measure of claim (a);
* :data:`CLAIMS`, :data:`WINDOW`, :data:`ENTROPY_LAST`: the family and its windows;
* the equal-terms tuning (stage 1: lr x initial log-std for both methods, 10 tuning seeds; stage 2: each
  method's own exploration knob on top of its stage-1 cell, the same number of runs), built from
  ``experiments/tuning.py``'s :class:`Candidate` and sweep machinery rather than a second runner.
"""

from __future__ import annotations

import argparse
import csv
import functools
import sys
from pathlib import Path

import numpy as np

from proxrl.analysis import final_entropy, final_return, read_metrics

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

# The windows every primary measure uses (PRIMARY.md, "Measures").
WINDOW = 100_000  # final return: mean episodic return over the last 100k environment steps
ENTROPY_LAST = 20  # final entropy: mean of the last 20 iterations (nats, summed over action dimensions)
SMOOTH = 100_000  # stability: the return smoothed over the trailing 100k steps, from step 100k on

TASKS = ("hopper", "halfcheetah")
ENVS = {"hopper": "Hopper-v5", "halfcheetah": "HalfCheetah-v5"}
# The family: (claim id, measure, direction of the paper's claim for PC-PPO minus PPO). Holm runs over all six
# (3 claims x 2 tasks) and over nothing else.
CLAIMS = (
    ("a", "drawdown", -1),  # (a) more stable learning: a smaller largest drop from the running best
    ("b", "final_return", +1),  # (b) a higher final return
    ("c", "final_entropy", +1),  # (c) more exploration: a higher final entropy
)
FAMILY = [(task, cid, measure, direction) for task in TASKS for cid, measure, direction in CLAIMS]


def smoothed_return(steps: np.ndarray, returns: np.ndarray, window: int = SMOOTH) -> tuple[np.ndarray, np.ndarray]:
    """The return smoothed over the trailing ``window`` steps: at each iteration's step ``t >= window``, the mean of
    the finite episodic returns logged at steps in ``(t - window, t]``. Returns ``(t, S_t)``."""
    steps, returns = np.asarray(steps, float), np.asarray(returns, float)
    ok = np.isfinite(returns)
    csum = np.concatenate([[0.0], np.cumsum(np.where(ok, returns, 0.0))])
    ccnt = np.concatenate([[0], np.cumsum(ok)])
    keep = steps >= window
    hi = np.arange(1, len(steps) + 1)  # rows [lo, hi) are in the window of row hi - 1
    lo = np.searchsorted(steps, steps - window, side="right")
    cnt = ccnt[hi] - ccnt[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        s = (csum[hi] - csum[lo]) / cnt
    s[cnt == 0] = np.nan
    return steps[keep], s[keep]


def max_drawdown(steps: np.ndarray, returns: np.ndarray, window: int = SMOOTH) -> float:
    """Claim (a)'s stability measure: the largest drop of the smoothed return below its running best,
    ``max_t (max_{s <= t} S_s - S_t)`` over ``t >= window`` (0 for a curve that never falls). Return units."""
    _, s = smoothed_return(steps, returns, window)
    s = s[np.isfinite(s)]
    if len(s) == 0:
        return float("nan")
    return float((np.maximum.accumulate(s) - s).max())


def measures(path: Path) -> dict[str, float]:
    """The three primary measures of one run's metrics.csv."""
    m = read_metrics(path)
    return {
        "final_return": final_return(m["global_step"], m["episodic_return"], WINDOW),
        "final_entropy": final_entropy(m["entropy"], ENTROPY_LAST),
        "drawdown": max_drawdown(m["global_step"], m["episodic_return"]),
    }


# ---- the equal-terms tuning (PRIMARY.md, "Tuning") -------------------------------------------------------------

GRID = [(lr, ls) for lr in (1e-4, 3e-4, 1e-3) for ls in (-1.0, 0.0, 0.5)]  # stage 1, both methods
TUNING_SEEDS = list(range(10))
# Stage 2, on top of each method's own stage-1 cell, 4 configurations x 10 seeds each: its exploration knob.
STAGE2 = {
    "ppo": [{"ppo.ent_coef": c} for c in (0.0003, 0.001, 0.003, 0.01)],
    "pc-ppo": [{"proximity.k": k, "proximity.decay": d} for k in (0.003, 0.03) for d in (0.99, 0.999)],
}
METHODS = ("ppo", "pc-ppo")
OUT = ROOT / "results" / "primary"
SPEC1 = {t: {m: ROOT / "experiments" / f"primary_tune_{t}_{m.replace('-', '')}.toml" for m in METHODS} for t in TASKS}


SPECS = ROOT / "experiments"  # where select writes the specs it derives


def stage2_spec(task: str) -> Path:
    return SPECS / f"primary_tune_{task}_stage2.toml"


def _stem(method: str, overrides: dict) -> str:
    from tuning import DEFAULTS, Candidate

    base = {"algo": "pc-ppo" if method == "pc-ppo" else "ppo"}
    if method == "pc-ppo":
        base |= {k: v for k, v in DEFAULTS["pc-ppo"].items() if k != "algo"}
    return Candidate("pc-ppo" if method == "pc-ppo" else "ppo", {**base, **overrides}).stem


def stage1_stem(method: str, lr: float, ls: float) -> str:
    """``ppo_lr0.001_logstd-1`` / ``pc-ppo_k0.01_decay0.99_lr0.001_logstd-1``: the CSV names of
    results/primary/<task>/tuning."""
    return _stem(method, {"ppo.learning_rate": lr, "policy.log_std_init": ls})


def _committed(task: str, method: str, lr: float, ls: float, seed: int) -> Path | float | None:
    """Where a stage-1 tuning run committed by an earlier study is: a CSV path, or a final return from a table."""
    res = ROOT / "results"
    default, cell = (lr, ls) == (3e-4, 0.0), (lr, ls) == (1e-3, -1.0)
    if task == "hopper":
        if default:
            return res / "hopper" / f"{method}_seed{seed}.csv"
        if cell:
            return res / "hopper_cell_seeds" / f"{method}_seed{seed}.csv"
        if seed < 5:
            with open(res / "robustness" / "runs.csv", newline="") as fh:
                for r in csv.DictReader(fh):
                    if (r["method"], float(r["learning_rate"]), float(r["log_std_init"]), int(r["seed"])) == (
                        method,
                        lr,
                        ls,
                        seed,
                    ):
                        return float(r["final_return"])
        return None
    if default:
        return res / "halfcheetah_seeds" / f"{method}_seed{seed}.csv"
    if method == "ppo" and seed < 5:
        return res / "tuned_halfcheetah" / "tuning" / f"{stage1_stem('ppo', lr, ls)}_seed{seed}.csv"
    return None


def stage1_value(task: str, method: str, lr: float, ls: float, seed: int) -> float:
    """Final return of one stage-1 tuning run (this study's CSV first, else the earlier study's)."""
    mine = OUT / task / "tuning" / f"{stage1_stem(method, lr, ls)}_seed{seed}.csv"
    src = mine if mine.exists() else _committed(task, method, lr, ls, seed)
    if src is None:
        raise FileNotFoundError(mine)
    if isinstance(src, float):
        return src
    m = read_metrics(src)
    return final_return(m["global_step"], m["episodic_return"], WINDOW)


def rest_specs(spec: Path, method: str, dest: Path, where: Path) -> list[Path]:
    """For a sweep that has no folder on this machine but some of whose runs are committed in ``dest``: specs of
    the runs still missing, one per set of missing seeds (``[[configs]]``, no grid), written under ``where``."""
    from tuning import _toml_line

    from proxrl.runsets.sweep import configurations, load_spec

    s = load_spec(spec)
    groups: dict[tuple[int, ...], list[dict]] = {}
    for ov in configurations(s):
        stem = _stem(method, {k: v for k, v in ov.items() if k != "algo"})
        seeds = tuple(x for x in s["seeds"] if not (dest / f"{stem}_seed{x}.csv").exists())
        if seeds:
            groups.setdefault(seeds, []).append(ov)
    where.mkdir(parents=True, exist_ok=True)
    out = []
    for i, (seeds, ovs) in enumerate(sorted(groups.items())):
        lines = [f'name = "{s["name"]}-rest{i}"', f"seeds = {list(seeds)}", "", "[base]"]
        lines += [_toml_line(k, v) for k, v in s.get("base", {}).items()]
        for ov in ovs:
            lines += ["", "[[configs]]", *[_toml_line(k, v) for k, v in ov.items()]]
        path = where / f"{spec.stem}-rest{i}.toml"
        path.write_text("\n".join(lines) + "\n")
        out.append(path)
    return out


def cmd_run(task: str, stage: int, workers: int) -> list[str]:
    """Run (or finish) the stage's tuning sweeps and copy every finished run to results/primary/<task>/tuning.

    A sweep whose folder is on this machine resumes there. One with no folder here but with runs committed in
    results/primary/<task>/tuning (a fresh machine) runs only the missing ones (:func:`rest_specs`)."""
    from tuning import _sweep_dir, collect, collected

    from proxrl.runsets.sweep import run_sweep

    specs = list(SPEC1[task].items()) if stage == 1 else [("", stage2_spec(task))]
    missing = []
    dest = OUT / task / "tuning"
    for method, spec in specs:
        if not spec.exists():
            raise SystemExit(f"{spec} does not exist: run `experiments/primary.py select --task {task} --stage 1`")
        if method and collected(spec, method, dest):
            print(f"{spec.name}: every run is in results/primary/{task}/tuning already", flush=True)
            continue
        if method and not (_sweep_dir(spec) / "sweep.json").exists() and any(dest.glob("*.csv")):
            for rest in rest_specs(spec, method, dest, ROOT / "runs" / "primary-specs"):
                sweep = run_sweep(rest, _sweep_dir(rest), workers)
                missing += collect(sweep, dest, method)
            continue
        sweep = run_sweep(spec, _sweep_dir(spec), workers)
        missing += collect(sweep, dest, method)
    print(f"{len(missing)} run(s) not finished" + (": " + ", ".join(missing) if missing else ""))
    return missing


def cmd_collect(task: str, stage: int, sweeps: Path) -> list[str]:
    """Copy the finished runs of the stage's sweeps under ``sweeps`` (e.g. the frozen worktree's runs/sweeps) to
    this checkout's results/primary/<task>/tuning, without running anything: a chunk can be committed while the
    sweep goes on."""
    from tuning import collect

    from proxrl.runsets.sweep import load_spec

    specs = list(SPEC1[task].items()) if stage == 1 else [("", stage2_spec(task))]
    missing = []
    for method, spec in specs:
        folder = sweeps / str(load_spec(spec).get("name", spec.stem))
        if not (folder / "sweep.json").exists():
            missing.append(f"{spec.name}: not started")
            continue
        missing += collect(folder, OUT / task / "tuning", method or None)
    n = len(list((OUT / task / "tuning").glob("*.csv"))) if (OUT / task / "tuning").is_dir() else 0
    print(f"results/primary/{task}/tuning: {n} CSVs; {len(missing)} run(s) of stage {stage} not finished")
    return missing


def _pick(means: dict[str, float], default: str) -> str:
    """The pre-stated rule: the highest mean; within 1 return unit of it the default wins."""
    best = max(means, key=means.get)
    return default if means[default] >= means[best] - 1.0 else best


def cmd_select1(task: str) -> dict[str, tuple[float, float]]:
    """Stage 1's selection: per method the lr x log-std cell with the highest mean final return over tuning seeds
    0-9 (tie within 1: the default cell). Writes results/primary/<task>/SELECTION1.md and the stage-2 spec."""
    out = OUT / task
    out.mkdir(parents=True, exist_ok=True)
    lines = [
        f"# Stage 1 selection on {ENVS[task]} (issue 35, experiments/PRIMARY.md)",
        "",
        f"Command: `.venv/bin/python experiments/primary.py select --task {task} --stage 1`. Mean final return over "
        "tuning seeds 0-9 (last 100k steps); the highest wins, a tie within 1 goes to lr 3e-4 / log-std 0.",
        "",
        "| method | lr | initial log-std | mean | " + " | ".join(f"s{s}" for s in TUNING_SEEDS) + " | |",
        "|---|---|---|---|" + "---|" * len(TUNING_SEEDS) + "---|",
    ]
    chosen = {}
    rows = []
    for method in METHODS:
        vals = {c: [stage1_value(task, method, *c, s) for s in TUNING_SEEDS] for c in GRID}
        means = {f"{c}": float(np.mean(v)) for c, v in vals.items()}
        pick = _pick(means, f"{(3e-4, 0.0)}")
        chosen[method] = next(c for c in GRID if f"{c}" == pick)
        for c in sorted(GRID, key=lambda c: -means[f"{c}"]):
            sel = c == chosen[method]
            rows.append([method, c[0], c[1], means[f"{c}"], *vals[c], sel])
            lines.append(
                f"| {method} | {c[0]:g} | {c[1]:g} | {means[f'{c}']:.0f} | "
                + " | ".join(f"{x:.0f}" for x in vals[c])
                + f" | {'**selected**' if sel else ''} |"
            )
    with open(out / "selection1.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["method", "lr", "log_std_init", "mean", *[f"seed{s}" for s in TUNING_SEEDS], "selected"])
        w.writerows([[f"{x:.6g}" if isinstance(x, float) else x for x in r] for r in rows])
    (out / "SELECTION1.md").write_text("\n".join(lines) + "\n")
    spec = [
        f"# Written by `experiments/primary.py select --task {task} --stage 1` (issue 35, experiments/PRIMARY.md):",
        "# stage 2, each method's exploration knob on top of its own stage-1 cell, 4 configurations x seeds 0-9.",
        f"#   PYTHONPATH=. nice -n 19 .venv/bin/python experiments/primary.py run --task {task} --stage 2 --workers 2",
        f'name = "primary-tune-{task}-stage2"',
        f"seeds = {TUNING_SEEDS}",
        "",
        "[base]",
        f'env = "{ENVS[task]}"',
        "total_steps = 1000000",
    ]
    for method in METHODS:
        lr, ls = chosen[method]
        for ov in STAGE2[method]:
            spec += ["", "[[configs]]", f'algo = "{"pc-ppo" if method == "pc-ppo" else "ppo"}"']
            spec += [f'"ppo.learning_rate" = {lr!r}', f'"policy.log_std_init" = {ls!r}']
            spec += [f'"{k}" = {v!r}' for k, v in ov.items()]
    stage2_spec(task).write_text("\n".join(spec) + "\n")
    print("\n".join(lines))
    return chosen


FINAL_SEEDS = {"hopper": list(range(100, 298)), "halfcheetah": list(range(100, 262))}  # PRIMARY.md section 3
LOOKS = 3


def final_block_spec(task: str, look: int) -> Path:
    return SPECS / f"primary_final_{task}_look{look}.toml"


def blocks(task: str) -> list[list[int]]:
    """The final seeds in three equal blocks, in seed order (PRIMARY.md section 5)."""
    seeds = FINAL_SEEDS[task]
    k = len(seeds) // LOOKS
    return [seeds[i * k : (i + 1) * k] for i in range(LOOKS)]


def _stage2_candidates(task: str) -> dict[str, list[tuple[dict, str]]]:
    """Per method: its stage-1 configuration, then the 4 stage-2 ones, as (overrides, CSV stem)."""
    from tuning import Candidate

    with open(OUT / task / "selection1.csv", newline="") as fh:
        sel = {
            r["method"]: (float(r["lr"]), float(r["log_std_init"]))
            for r in csv.DictReader(fh)
            if r["selected"] == "True"
        }
    out = {}
    for method in METHODS:
        lr, ls = sel[method]
        cell = {"ppo.learning_rate": lr, "policy.log_std_init": ls}
        base = (
            {"algo": "pc-ppo", "proximity.k": 0.01, "proximity.decay": 0.99} if method == "pc-ppo" else {"algo": "ppo"}
        )
        cands = [({**base, **cell}, stage1_stem(method, lr, ls))]
        for ov in STAGE2[method]:
            name = "pc-ppo" if method == "pc-ppo" else "bonus"
            dflt = (
                {"algo": "pc-ppo", "proximity.k": 0.01, "proximity.decay": 0.99}
                if name == "pc-ppo"
                else {
                    "algo": "ppo",
                    "ppo.ent_coef": 0.01,
                }
            )
            cands.append(({**base, **cell, **ov}, Candidate(name, {**dflt, **cell, **ov}).stem))
        out[method] = cands
    return out


def cmd_select2(task: str) -> dict[str, dict]:
    """Stage 2's selection (the same rule; a tie within 1 goes to the stage-1 configuration) and the final specs:
    results/primary/<task>/SELECTION2.md and experiments/primary_final_<task>_look{1,2,3}.toml."""
    from tuning import _toml_line

    cands = _stage2_candidates(task)
    lines = [
        f"# Stage 2 selection on {ENVS[task]} (issue 35, experiments/PRIMARY.md)",
        "",
        f"Command: `.venv/bin/python experiments/primary.py select --task {task} --stage 2`. Mean final return over "
        "tuning seeds 0-9; the highest wins, a tie within 1 goes to the method's stage-1 configuration.",
        "",
        "| method | configuration | mean | |",
        "|---|---|---|---|",
    ]
    chosen = {}
    for method in METHODS:
        means = {}
        for _ov, stem in cands[method]:
            vals = []
            for seed in TUNING_SEEDS:
                m = read_metrics(OUT / task / "tuning" / f"{stem}_seed{seed}.csv")
                vals.append(final_return(m["global_step"], m["episodic_return"], WINDOW))
            means[stem] = float(np.mean(vals))
        pick = _pick(means, cands[method][0][1])
        chosen[method] = next(ov for ov, stem in cands[method] if stem == pick)
        for stem, v in sorted(means.items(), key=lambda kv: -kv[1]):
            lines.append(f"| {method} | {stem} | {v:.0f} | {'**selected**' if stem == pick else ''} |")
    (OUT / task / "SELECTION2.md").write_text("\n".join(lines) + "\n")
    for look, seeds in enumerate(blocks(task), start=1):
        spec = [
            f"# Written by `experiments/primary.py select --task {task} --stage 2` (issue 35, experiments/PRIMARY.md):",
            f"# the final runs of look {look} of {LOOKS}, seeds {seeds[0]}-{seeds[-1]}, each method as stage 2 chose.",
            f'name = "primary-final-{task}-look{look}"',
            f"seeds = {seeds}",
            "",
            "[base]",
            f'env = "{ENVS[task]}"',
            "total_steps = 1000000",
        ]
        for method in METHODS:
            spec += ["", "[[configs]]"] + [_toml_line(k, v) for k, v in chosen[method].items()]
        final_block_spec(task, look).write_text("\n".join(spec) + "\n")
    print("\n".join(lines))
    return chosen


# ---- the final runs: evaluation and the per-look report (PRIMARY.md sections 1, 2 and 5) -------------------------

EVAL = {"episodes": 20, "seed": 12345, "deterministic": True}  # `proxrl eval RUN --episodes 20 --seed 12345`
ALPHA = 0.05
# TOST's levels by look (PRIMARY.md, amendment of 2026-12-22 09:04 UTC). Every claim that ends neither "holds" nor
# "contradicted" is read with TOST exactly once, at the look at which its task's runs stop, at that look's level.
# The levels are pre-allocated shares of 0.05 / 6 per claim, so by the union bound over the claims and the looks
# P(any false "equivalent" in the family) <= 0.05 whatever the stopping rule.
ALPHA_EQ_CLAIM = ALPHA / len(FAMILY)  # 0.05 / 6: a claim's whole equivalence level, over all looks
ALPHA_EQ_INTERIM = 0.1 * ALPHA_EQ_CLAIM  # looks 1 and 2 (a third and two thirds of the seeds)
ALPHA_EQ_FINAL = 0.8 * ALPHA_EQ_CLAIM  # look 3 (all the seeds)
ALPHA_EQ = (ALPHA_EQ_INTERIM, ALPHA_EQ_INTERIM, ALPHA_EQ_FINAL)  # by look; sums to ALPHA_EQ_CLAIM
assert len(ALPHA_EQ) == LOOKS


def cmd_collect_final(task: str, look: int, sweeps: Path) -> list[str]:
    """Copy the finished final runs of one look's sweep to results/primary/<task>/<method>_seed<s>.csv and evaluate
    each (deterministic episodes, EVAL) into results/primary/<task>/eval.csv (a run already there is skipped)."""
    import json

    from tuning import collect

    from proxrl.evaluate import evaluate
    from proxrl.runsets.sweep import load_spec

    spec = final_block_spec(task, look)
    folder = sweeps / str(load_spec(spec)["name"])
    missing = collect(folder, OUT / task, stem=False)
    path = OUT / task / "eval.csv"
    done = set()
    if path.exists():
        with open(path, newline="") as fh:
            done = {(r["method"], int(r["seed"])) for r in csv.DictReader(fh)}
    new = not path.exists()
    with open(path, "a", newline="") as fh:
        w = csv.writer(fh)
        if new:
            w.writerow(["method", "seed", "eval_return", "episodes", "eval_seed"])
        for t in json.loads((folder / "sweep.json").read_text())["trials"]:
            method = "pc-ppo" if t["config"]["algo"] == "pc-ppo" else "ppo"
            if (method, int(t["seed"])) in done or not (OUT / task / f"{method}_seed{t['seed']}.csv").exists():
                continue
            rets, _ = evaluate(Path(t["run_dir"]), EVAL["episodes"], EVAL["seed"], deterministic=EVAL["deterministic"])
            w.writerow([method, t["seed"], f"{float(np.mean(rets)):.6g}", EVAL["episodes"], EVAL["seed"]])
            fh.flush()
    return missing


def looks_taken(task: str, out: Path | None = None) -> int:
    """How many blocks of the task's final seeds are complete (both methods' CSVs there)."""
    out = out or OUT
    k = 0
    for block in blocks(task):
        if all((out / task / f"{m}_seed{s}.csv").exists() for m in METHODS for s in block):
            k += 1
        else:
            break
    return k


@functools.lru_cache(maxsize=256)
def obf_bounds(level: float, looks: int) -> tuple[float, ...]:
    """experiments/power.py's O'Brien-Fleming thresholds, cached (each is a few hundred normal integrals)."""
    from power import obf_bounds as bounds

    return tuple(bounds(level, looks))


def family_decisions(diffs: dict[tuple[str, str], list[np.ndarray]], sesoi: dict[tuple[str, str], float]) -> dict:
    """The group-sequential graphical Holm of PRIMARY.md over the six claims, with its amended TOST reading.

    ``diffs[(task, claim id)]``: the per-seed differences PC-PPO minus PPO at each look taken so far (cumulative);
    ``sesoi``: the equivalence margin of each claim. Each claim starts at level 0.05 / 6. A claim is decided at the
    first look where the rule (``proxrl.analysis.verdict``) puts its interval off 0 and its sign-flip p is below
    that look's O'Brien-Fleming threshold for the claim's current level (``power.obf_bounds``). A decided claim's
    level goes, in equal shares, to the claims still open, and the search repeats until nothing changes. An open
    claim whose mean difference is not on the paper's side at an interim look is stopped for futility
    (non-binding): that ends its efficacy reading.

    TOST (PRIMARY.md, amendment of 2026-12-22): a task's runs stop at the last look taken when none of its claims
    is still open there, or at the design's last look. Then, and only then, each of its claims that is neither
    holds nor contradicted is read with TOST once, on the cumulative seeds of that look (the seeds at hand), at
    that look's level ``ALPHA_EQ[look - 1]``: "equivalent" when p < the level. Before its task stops, a claim
    stopped for futility stays "inconclusive (stopped for futility)" with its TOST pending. The look at which a
    task stops is where its blocks end: no block runs after it, so a stopped task's reading never changes."""
    from proxrl.analysis import tost, verdict

    direction = {cid: d for cid, _, d in CLAIMS}
    level = {key: ALPHA / len(FAMILY) for key in diffs}
    decided: dict = {}

    def read(key):
        """The claim's first event in look order at its current level: efficacy, futility, or still open."""
        per_look, dr = diffs[key], direction[key[1]]
        bounds = obf_bounds(level[key], LOOKS)
        for look, d in enumerate(per_look):
            v = verdict(d, np.zeros_like(d), direction=dr)
            side = 1 if v["ci"][0] > 0 else (-1 if v["ci"][1] < 0 else 0)
            base = {"look": look + 1, "v": v, "threshold": bounds[look], "level": level[key]}
            if side != 0 and v["p_perm"] < bounds[look]:
                return {**base, "verdict": "holds" if side == dr else "contradicted"}
            if look + 1 < LOOKS and dr * d.mean() <= 0:
                return {**base, "verdict": "inconclusive (stopped for futility)"}
        return {**base, "verdict": "open"}

    while True:
        reads = {key: read(key) for key in diffs if key not in decided}
        new = [key for key, r in reads.items() if r["verdict"] in ("holds", "contradicted")]
        if not new:
            break
        key = min(new, key=lambda k: reads[k]["v"]["p_perm"])  # one rejection at a time, then recycle
        decided[key] = reads[key]
        still = [k for k, r in reads.items() if k != key and r["verdict"] == "open"]
        for k in still:
            level[k] += level[key] / len(still)
    out = {**reads, **decided}
    for task in {key[0] for key in out}:
        keys = [key for key in out if key[0] == task]
        taken = {len(diffs[key]) for key in keys}
        if len(taken) != 1:
            raise ValueError(f"{task}: its claims have different numbers of looks ({sorted(taken)})")
        stop = taken.pop()
        if stop > LOOKS:
            raise ValueError(f"{task}: {stop} looks, the design has {LOOKS}")
        if stop < LOOKS and any(out[key]["verdict"] == "open" for key in keys):
            continue  # the task's runs go on: no TOST yet (a futility-stopped claim's is read at the task's stop)
        for key in keys:
            r = out[key]
            r["stop_look"] = stop
            if r["verdict"] in ("holds", "contradicted"):
                continue
            d = diffs[key][stop - 1]
            r["tost_look"], r["tost_level"], r["tost_seeds"] = stop, ALPHA_EQ[stop - 1], len(d)
            r["p_tost"] = tost(d, np.zeros_like(d), sesoi[key])
            if r["p_tost"] < r["tost_level"]:
                r["verdict"] = "equivalent"
            elif r["verdict"] == "open":
                r["verdict"] = "inconclusive"
    return out


def cmd_report(out: Path | None = None) -> list[str]:
    """results/primary/REPORT.md at the looks taken so far: the six claims under the group-sequential Holm."""
    out = out or OUT
    diffs, sesoi, seeds_used = {}, {}, {}
    for task in TASKS:
        k = looks_taken(task, out)
        if k == 0:
            continue
        seeds = [s for b in blocks(task)[:k] for s in b]
        meas = {m: [measures(out / task / f"{m}_seed{s}.csv") for s in seeds] for m in METHODS}
        ppo_mean = float(np.mean([x["final_return"] for x in meas["ppo"]]))
        for cid, measure, _ in CLAIMS:
            d = np.array([a[measure] - b[measure] for a, b in zip(meas["pc-ppo"], meas["ppo"], strict=True)])
            cum = [d[: len(b) * (i + 1)] for i, b in enumerate(blocks(task)[:k])]
            diffs[(task, cid)] = cum
            sesoi[(task, cid)] = 0.5 if measure == "final_entropy" else 0.1 * abs(ppo_mean)
            seeds_used[(task, cid)] = len(seeds)
    dec = family_decisions(diffs, sesoi) if diffs else {}
    lines = [
        "# The primary family (issue 35): verdicts at the looks taken",
        "",
        "Command: `.venv/bin/python experiments/primary.py report`. Plan: experiments/PRIMARY.md (the rule, Holm "
        "over the six claims in its group-sequential form, the O'Brien-Fleming thresholds, futility) and its "
        "amendment of 2026-12-22 on TOST: every claim that is neither holds nor contradicted is read with TOST once, "
        "at the look at which its task's runs stop, on the seeds at hand, at level "
        f"{ALPHA_EQ_INTERIM:.3g} (0.1 x 0.05/6) at look 1 or 2 and {ALPHA_EQ_FINAL:.3g} (0.8 x 0.05/6) at look 3. "
        "Differences PC-PPO minus PPO, paired by seed; the difference, interval and p are those of the look in the "
        "look column (the claim's decision, futility stop, or latest look).",
        "",
        "| task | claim | seeds used | look | difference | 95% interval | sign-flip p | threshold | "
        "TOST p (look, seeds, level) | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task in TASKS:
        for cid, measure, _ in CLAIMS:
            key = (task, cid)
            if key not in dec:
                lines.append(f"| {ENVS[task]} | ({cid}) {measure} | 0 | - | - | - | - | - | - | **pending** |")
                continue
            r, v = dec[key], dec[key]["v"]
            dig = 2 if measure == "final_entropy" else 0
            word = r["verdict"] if r["verdict"] != "open" else f"open (pending look {r['look'] + 1})"
            if "p_tost" in r:
                eq = f"{r['p_tost']:.2g} (look {r['tost_look']}, {r['tost_seeds']}, {r['tost_level']:.3g})"
            else:
                eq = "-" if r["verdict"] in ("holds", "contradicted") else "at the task's stop"
            lines.append(
                f"| {ENVS[task]} | ({cid}) {measure} | {seeds_used[key]} | {r['look']} | {v['diff']:+.{dig}f} | "
                f"[{v['ci'][0]:.{dig}f}, {v['ci'][1]:.{dig}f}] | {v['p_perm']:.2g} | {r['threshold']:.2g} | {eq} | "
                f"**{word}** |"
            )
    lines.append("")
    for task in TASKS:
        keys = [(task, cid) for cid, _, _ in CLAIMS if (task, cid) in dec]
        if not keys:
            lines.append(f"- {ENVS[task]}: no look taken yet.")
        elif "stop_look" in dec[keys[0]]:
            lines.append(f"- {ENVS[task]}: the runs stop at look {dec[keys[0]]['stop_look']}; TOST read there.")
        else:
            nxt = len(diffs[keys[0]]) + 1
            lines.append(f"- {ENVS[task]}: a claim is still open, so block {nxt} (look {nxt}) runs.")
    lines += ["", *secondary_lines(out)]
    (out / "REPORT.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return lines


def _iqr(x: np.ndarray) -> float:
    q1, q3 = np.percentile(x, [25, 75])
    return float(q3 - q1)


def secondary_lines(out: Path) -> list[str]:
    """PRIMARY.md section 2's secondary readings, outside the family: the evaluation return beside (b) (the rule,
    Holm over the two tasks) and the spread across seeds (IQR ratio PC-PPO / PPO, paired seed bootstrap)."""
    from proxrl.analysis import holm, verdict

    lines = ["Secondary readings (outside the family; PRIMARY.md section 2):", ""]
    evals, spreads = {}, {}
    for task in TASKS:
        k = looks_taken(task, out)
        if k == 0:
            continue
        seeds = [s for b in blocks(task)[:k] for s in b]
        path = out / task / "eval.csv"
        if path.exists():
            with open(path, newline="") as fh:
                ev = {(r["method"], int(r["seed"])): float(r["eval_return"]) for r in csv.DictReader(fh)}
            if all((m, s) in ev for m in METHODS for s in seeds):
                a, b = (np.array([ev[(m, s)] for s in seeds]) for m in ("pc-ppo", "ppo"))
                evals[task] = verdict(a, b, margin=0.1 * abs(b.mean()))
        fr = {m: np.array([measures(out / task / f"{m}_seed{s}.csv")["final_return"] for s in seeds]) for m in METHODS}
        rng = np.random.default_rng(0)
        idx = rng.integers(0, len(seeds), (10_000, len(seeds)))
        ratios = np.array([_iqr(fr["pc-ppo"][i]) / max(_iqr(fr["ppo"][i]), 1e-12) for i in idx])
        point = _iqr(fr["pc-ppo"]) / max(_iqr(fr["ppo"]), 1e-12)
        spreads[task] = (point, *np.quantile(ratios, [0.025, 0.975]), len(seeds))
    adj = dict(zip(evals, holm([v["p_perm"] for v in evals.values()]), strict=True)) if evals else {}
    for task in TASKS:
        if task in evals:
            v = evals[task]
            word = v["verdict"] if v["verdict"] == "inconclusive" or adj[task] < ALPHA else "inconclusive (Holm)"
            lines.append(
                f"- {ENVS[task]}, evaluation return (20 deterministic episodes), PC-PPO minus PPO: {v['diff']:+.0f} "
                f"[{v['ci'][0]:.0f}, {v['ci'][1]:.0f}], sign-flip p {v['p_perm']:.2g}, Holm p {adj[task]:.2g}: {word}"
            )
        else:
            lines.append(f"- {ENVS[task]}, evaluation return: pending")
        if task in spreads:
            p, lo, hi, n = spreads[task]
            lines.append(
                f"- {ENVS[task]}, spread across {n} seeds: IQR ratio PC-PPO / PPO {p:.2f} [{lo:.2f}, {hi:.2f}]"
            )
        else:
            lines.append(f"- {ENVS[task]}, spread across seeds: pending")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("step", choices=["run", "collect", "select", "final-collect", "report", "measures"])
    ap.add_argument("csv", nargs="*", type=Path, help="measures: metrics CSVs")
    ap.add_argument("--task", choices=TASKS)
    ap.add_argument("--stage", type=int, choices=[1, 2], default=1)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--look", type=int, choices=[1, 2, 3], default=1)
    ap.add_argument("--sweeps", type=Path, default=ROOT / "runs" / "sweeps", help="collect: where the sweeps are")
    args = ap.parse_args()
    if args.step == "measures":
        for p in args.csv:
            print(p, measures(p))
    elif args.step == "run":
        cmd_run(args.task, args.stage, args.workers)
    elif args.step == "collect":
        cmd_collect(args.task, args.stage, args.sweeps)
    elif args.step == "final-collect":
        cmd_collect_final(args.task, args.look, args.sweeps)
    elif args.step == "report":
        cmd_report()
    elif args.stage == 1:
        cmd_select1(args.task)
    else:
        cmd_select2(args.task)


if __name__ == "__main__":
    main()
