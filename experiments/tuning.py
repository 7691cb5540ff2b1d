"""Tuned, compute-matched baselines (issue 18, item 4; the plan and its rules: experiments/TUNING.md).

    PYTHONPATH=. nice -n 19 .venv/bin/python experiments/tuning.py run --task hopper --workers 2
    .venv/bin/python experiments/tuning.py select --task hopper
    PYTHONPATH=. nice -n 19 .venv/bin/python experiments/tuning.py final --task hopper --workers 2
    .venv/bin/python experiments/tuning.py report --task hopper     # the REPORT again, from results/ alone

(``--task halfcheetah`` likewise.) ``run`` runs the task's tuning sweeps (the specs TUNING.md lists; resumable,
like any ``proxrl sweep``) and copies each finished run's metrics.csv to
``results/tuned_<task>/tuning/<config>_seed<s>.csv``. ``select`` reads seeds 0-4 of every candidate
configuration of each method (those CSVs and the committed studies TUNING.md names), picks per method the
highest mean final return, a tie within 1 return unit going to the method's default, and writes
``results/tuned_<task>/SELECTION.md`` and ``selection.csv`` and ``experiments/tuned_final_<task>.toml``: the three
selected configurations (``[[configs]]``) with the fresh seeds 20-29. ``final`` runs that spec, copies the runs to
``results/tuned_<task>/<method>_seed<s>.csv`` (method ``ppo``, ``bonus`` or ``pc-ppo``) and writes ``REPORT.md``
with the two claims "best PC-PPO above best PPO" and "best PC-PPO above best bonus" under the rule of
docs/statistics.md, Holm-corrected over the two. ``report`` writes that REPORT again from the committed CSVs
alone (no run).

Final return: mean episodic return over the last 100k steps (``proxrl.analysis.final_return``).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from proxrl.analysis import bootstrap_ci, final_entropy, final_return, format_verdict, holm, iqm, read_metrics, verdict
from proxrl.config import from_dict
from proxrl.plotting import plot_metric
from proxrl.runsets.sweep import configurations, load_spec, run_sweep, trial_finished

ROOT = Path(__file__).resolve().parent.parent
METHODS = ("ppo", "bonus", "pc-ppo")
# Each method's default configuration (the bonus has none: 0.01 is the value every earlier study used).
DEFAULTS: dict[str, dict[str, Any]] = {
    "ppo": {"algo": "ppo", "ppo.learning_rate": 3e-4, "policy.log_std_init": 0.0},
    "bonus": {"algo": "ppo", "ppo.ent_coef": 0.01},
    "pc-ppo": {"algo": "pc-ppo", "proximity.k": 0.01, "proximity.decay": 0.99},
}
SHORT = {
    "ppo.learning_rate": "lr",
    "policy.log_std_init": "logstd",
    "ppo.ent_coef": "ent",
    "proximity.k": "k",
    "proximity.decay": "decay",
}


@dataclass(frozen=True, eq=False)  # compared and hashed by identity: a dict key
class Candidate:
    """One configuration of a method and where its tuning seeds' runs are.

    ``source`` is ``"tuning"`` (``<out>/tuning/<stem>_seed<s>.csv``, made by ``run``), ``"csv:<folder>:<name>"``
    (``results/<folder>/<name>_seed<s>.csv``) or ``"table:<file>"`` (a runs.csv with ``method``, the fields'
    short names as columns, ``seed`` and ``final_return``, as results/robustness/runs.csv)."""

    method: str
    overrides: dict[str, Any]
    source: str = "tuning"

    @property
    def stem(self) -> str:
        """``<method>_<field><value>...``, e.g. ``ppo_lr0.001_logstd-1``."""
        vals = [f"{SHORT[k]}{v:g}" for k, v in self.overrides.items() if k != "algo"]
        return "_".join([self.method, *vals])

    @property
    def is_default(self) -> bool:
        return self.overrides == DEFAULTS[self.method]


def candidate(method: str, source: str = "tuning", **fields: Any) -> Candidate:
    """``method``'s default configuration with ``fields`` (short names: lr, logstd, ent, k, decay) replaced."""
    long = {v: k for k, v in SHORT.items()}
    return Candidate(method, {**DEFAULTS[method], **{long[k]: v for k, v in fields.items()}}, source)


@dataclass
class Task:
    """A tuning study: its env, its tuning sweeps (method, spec file), every candidate, and the final run."""

    name: str
    env: str
    specs: list[tuple[str, Path]]
    candidates: list[Candidate]
    out: Path
    tuning_seeds: list[int] = field(default_factory=lambda: list(range(5)))
    final_seeds: list[int] = field(default_factory=lambda: list(range(20, 30)))
    base: dict[str, Any] = field(default_factory=lambda: {"total_steps": 1_000_000})
    final_spec: Path | None = None
    results: Path = ROOT / "results"

    @property
    def spec_path(self) -> Path:
        return self.final_spec or ROOT / "experiments" / f"tuned_final_{self.name}.toml"


GRID_PPO = [(lr, ls) for lr in (1e-4, 3e-4, 1e-3) for ls in (-1.0, 0.0, 0.5)]
BONUS = (0.0001, 0.0003, 0.001, 0.003, 0.01, 0.03, 0.1)
KS, DECAYS = (0.001, 0.003, 0.01, 0.03, 0.1), (0.9, 0.999)


def hopper() -> Task:
    """Hopper-v5: PPO's 9 cells are results/robustness; the bonus's 0.001 and 0.01 and PC-PPO's default are
    results/hopper; PC-PPO's k and decay are results/k_sensitivity and results/decay_sensitivity."""
    spec = ROOT / "experiments" / "tune_hopper_bonus.toml"
    cands = [candidate("ppo", "table:robustness/runs.csv", lr=lr, logstd=ls) for lr, ls in GRID_PPO]
    cands += [candidate("bonus", f"csv:hopper:ppo-ent{c:g}" if c in (0.001, 0.01) else "tuning", ent=c) for c in BONUS]
    cands += [candidate("pc-ppo", "csv:hopper:pc-ppo" if k == 0.01 else f"csv:k_sensitivity:{k:g}", k=k) for k in KS]
    cands += [candidate("pc-ppo", f"csv:decay_sensitivity:{d:g}", decay=d) for d in DECAYS]
    return Task("hopper", "Hopper-v5", [("bonus", spec)], cands, ROOT / "results" / "tuned_hopper")


def halfcheetah() -> Task:
    """HalfCheetah-v5: the defaults of PPO and PC-PPO are results/halfcheetah_seeds, the bonus's 0.001 and 0.01
    results/halfcheetah_bonus; the other 19 configurations are tuned here (4 specs, 95 runs)."""
    ex = ROOT / "experiments"
    specs = [
        ("ppo", ex / "tune_halfcheetah_ppo.toml"),
        ("bonus", ex / "tune_halfcheetah_bonus.toml"),
        ("pc-ppo", ex / "tune_halfcheetah_pcppo_k.toml"),
        ("pc-ppo", ex / "tune_halfcheetah_pcppo_decay.toml"),
    ]
    seeds = "csv:halfcheetah_seeds"
    cands = [
        candidate("ppo", f"{seeds}:ppo" if (lr, ls) == (3e-4, 0.0) else "tuning", lr=lr, logstd=ls)
        for lr, ls in GRID_PPO
    ]
    cands += [
        candidate("bonus", f"csv:halfcheetah_bonus:{c:g}" if c in (0.001, 0.01) else "tuning", ent=c) for c in BONUS
    ]
    cands += [candidate("pc-ppo", f"{seeds}:pc-ppo" if k == 0.01 else "tuning", k=k) for k in KS]
    cands += [candidate("pc-ppo", "tuning", decay=d) for d in DECAYS]
    return Task("halfcheetah", "HalfCheetah-v5", specs, cands, ROOT / "results" / "tuned_halfcheetah")


TASKS = {"hopper": hopper, "halfcheetah": halfcheetah}


def method_of(overrides: dict[str, Any]) -> str:
    """``pc-ppo`` for PC-PPO, ``bonus`` for PPO with an entropy bonus, else ``ppo``."""
    if overrides.get("algo") == "pc-ppo":
        return "pc-ppo"
    return "bonus" if float(overrides.get("ppo.ent_coef", 0.0)) > 0 else "ppo"


def _sweep_dir(spec: Path) -> Path:
    return ROOT / "runs" / "sweeps" / str(load_spec(spec).get("name", spec.stem))


def collect(sweep: Path, dest: Path, method: str | None = None, stem: bool = True) -> list[str]:
    """Copy each finished trial of ``sweep`` to ``dest/<name>_seed<s>.csv`` (the candidate's stem, or with
    ``stem=False`` its method); returns what is not finished yet."""
    manifest = json.loads((sweep / "sweep.json").read_text())
    dest.mkdir(parents=True, exist_ok=True)
    missing = []
    for t in manifest["trials"]:
        m_name = method or method_of({"algo": t["config"]["algo"], **t["overrides"]})
        src = Path(t["run_dir"]) / "metrics.csv"
        name = Candidate(m_name, {**DEFAULTS[m_name], **t["overrides"]}).stem if stem else m_name
        if not src.exists() or not trial_finished(read_metrics(src), from_dict(t["config"])):
            missing.append(f"{name} seed {t['seed']}")
            continue
        shutil.copy(src, dest / f"{name}_seed{t['seed']}.csv")
    return missing


def collected(spec: Path, method: str, dest: Path) -> bool:
    """Whether every trial of the tuning sweep ``spec`` already has its CSV in ``dest`` (committed, say)."""
    s = load_spec(spec)
    stems = [Candidate(method, {**DEFAULTS[method], **ov}).stem for ov in configurations(s)]
    return all((dest / f"{stem}_seed{seed}.csv").exists() for stem in stems for seed in s["seeds"])


def cmd_run(task: Task, workers: int, sweeps: Path | None = None) -> list[str]:
    """Run (or finish) every tuning sweep of ``task``; copy its runs into ``task.out/tuning``. A sweep whose runs
    are all there already (committed by an earlier machine) is not run again."""
    missing = []
    for method, spec in task.specs:
        if collected(spec, method, task.out / "tuning"):
            print(f"{spec.name}: every run is in {task.out / 'tuning'} already", flush=True)
            continue
        sweep = run_sweep(spec, (sweeps / spec.stem) if sweeps else _sweep_dir(spec), workers)
        missing += collect(sweep, task.out / "tuning", method)
    return missing


def tuning_finals(task: Task, c: Candidate) -> np.ndarray:
    """Final return of each tuning seed of ``c``, from wherever its runs are."""
    kind, _, where = c.source.partition(":")
    if kind == "table":
        with open(task.results / where, newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if r["method"] == c.method]
        col = {"ppo.learning_rate": "learning_rate", "policy.log_std_init": "log_std_init"}
        mine = [r for r in rows if all(float(r[col[k]]) == v for k, v in c.overrides.items() if k in col)]
        by_seed = {int(r["seed"]): float(r["final_return"]) for r in mine}
        return np.array([by_seed[s] for s in task.tuning_seeds])
    if kind == "csv":
        folder, name = where.split(":")
        paths = [task.results / folder / f"{name}_seed{s}.csv" for s in task.tuning_seeds]
    else:
        paths = [task.out / "tuning" / f"{c.stem}_seed{s}.csv" for s in task.tuning_seeds]
    out = []
    for p in paths:
        m = read_metrics(p)
        out.append(final_return(m["global_step"], m["episodic_return"]))
    return np.array(out)


def choose(means: dict[Candidate, float]) -> Candidate:
    """The pre-stated rule: the highest mean final return; within 1 return unit of it the default wins."""
    best = max(means, key=lambda c: means[c])
    default = next((c for c in means if c.is_default), None)
    if default is not None and means[default] >= means[best] - 1.0:
        return default
    return best


def _missing(task: Task) -> list[str]:
    out = []
    for c in task.candidates:
        try:
            tuning_finals(task, c)
        except OSError as e:
            path = Path(e.filename)
            out.append(f"{c.stem} (no {path.relative_to(ROOT) if ROOT in path.parents else path})")
        except KeyError as e:
            out.append(f"{c.stem} (no seed {e} in {c.source})")
    return out


def _toml_line(key: str, value: Any) -> str:
    """``key = value`` in TOML (a dotted config name quoted, a string as JSON writes it)."""
    k = f'"{key}"' if "." in key else key
    return f"{k} = {json.dumps(value) if isinstance(value, str) else repr(value)}"


def final_spec_text(task: Task, chosen: dict[str, Candidate]) -> str:
    lines = [
        f"# Written by `experiments/tuning.py select --task {task.name}` from results/{task.out.name}/SELECTION.md",
        "# (issue 18, experiments/TUNING.md): each method's selected configuration, fresh seeds, one sweep.",
        f"#   PYTHONPATH=. nice -n 19 .venv/bin/python experiments/tuning.py final --task {task.name} --workers 2",
        f'name = "tuned-final-{task.name}"',
        f"seeds = {task.final_seeds}",
        "",
        "[base]",
        f'env = "{task.env}"',
        *[_toml_line(k, v) for k, v in task.base.items()],
    ]
    for m in METHODS:
        lines += ["", "[[configs]]"]
        lines += [_toml_line(k, v) for k, v in chosen[m].overrides.items()]
    return "\n".join(lines) + "\n"


def cmd_select(task: Task) -> dict[str, Candidate]:
    """Apply the selection rule; write SELECTION.md, selection.csv and the final spec."""
    missing = _missing(task)
    if missing:
        raise SystemExit(
            f"cannot select for {task.name} yet: {len(missing)} candidate(s) lack runs for seeds "
            f"{task.tuning_seeds}: " + "; ".join(missing) + f" (run `experiments/tuning.py run --task {task.name}`)"
        )
    task.out.mkdir(parents=True, exist_ok=True)
    values = {c: tuning_finals(task, c) for c in task.candidates}
    chosen = {m: choose({c: float(v.mean()) for c, v in values.items() if c.method == m}) for m in METHODS}
    seeds = task.tuning_seeds
    lines = [
        f"# Selection: each method's configuration on {task.env} (issue 18, experiments/TUNING.md)",
        "",
        f"Command: `.venv/bin/python experiments/tuning.py select --task {task.name}`. Rule (written before the "
        f"runs): per method the highest mean final return over seeds {seeds[0]}-{seeds[-1]} (mean episodic return "
        "over the last 100k steps); a tie within 1 return unit goes to the default (PPO lr 3e-4 / log-std 0; "
        "bonus 0.01; PC-PPO k 0.01 / decay 0.99). Final comparison: "
        f"experiments/{task.spec_path.name}, seeds {task.final_seeds[0]}-{task.final_seeds[-1]}.",
        "",
        "| method | configuration | runs from | mean final return | " + " | ".join(f"seed {s}" for s in seeds) + " | |",
        "|---|---|---|---|" + "---|" * len(seeds) + "---|",
    ]
    with open(task.out / "selection.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["method", "config", "source", "mean_final_return", *[f"seed{s}" for s in seeds], "selected"])
        for m in METHODS:
            for c in sorted((c for c in task.candidates if c.method == m), key=lambda c: -values[c].mean()):
                v, sel = values[c], c == chosen[m]
                w.writerow([m, c.stem, c.source, f"{v.mean():.6g}", *[f"{x:.6g}" for x in v], sel])
                lines.append(
                    f"| {m} | {c.stem}{' (default)' if c.is_default else ''} | {c.source} | {v.mean():.0f} | "
                    + " | ".join(f"{x:.0f}" for x in v)
                    + f" | {'**selected**' if sel else ''} |"
                )
    (task.out / "SELECTION.md").write_text("\n".join(lines) + "\n")
    task.spec_path.write_text(final_spec_text(task, chosen))
    print("\n".join(lines))
    return chosen


def finals(folder: Path, method: str, seeds: list[int]) -> tuple[np.ndarray, np.ndarray, list]:
    """Final return and final entropy of ``folder/<method>_seed<s>.csv`` per seed, and the runs' metrics."""
    runs = [read_metrics(folder / f"{method}_seed{s}.csv") for s in seeds]
    ret = np.array([final_return(m["global_step"], m["episodic_return"]) for m in runs])
    ent = np.array([final_entropy(m["entropy"]) for m in runs])
    return ret, ent, runs


CLAIMS = (("pc-ppo", "ppo"), ("pc-ppo", "bonus"))


def claim_verdicts(data: dict[str, tuple]) -> list[tuple[str, str, dict, float, str]]:
    """The two return claims of :data:`CLAIMS` under the rule (margin 10% of the other method's mean), Holm over
    the two: ``(a, b, verdict, Holm p, word)``, ``word`` inconclusive unless the Holm-adjusted p < 0.05."""
    vs = [verdict(data[a][0], data[b][0], margin=0.1 * abs(data[b][0].mean())) for a, b in CLAIMS]
    adj = holm([v["p_perm"] for v in vs])
    return [
        (a, b, v, float(p), v["verdict"] if (v["verdict"] == "inconclusive" or p < 0.05) else "inconclusive (Holm)")
        for (a, b), v, p in zip(CLAIMS, vs, adj, strict=True)
    ]


def cmd_final(task: Task, workers: int, sweep_dir: Path | None = None) -> list[str]:
    """Run the final comparison (resumable), copy its runs next to SELECTION.md and write its REPORT."""
    if not task.spec_path.exists():
        raise SystemExit(
            f"{task.spec_path} does not exist: run `experiments/tuning.py select --task {task.name}` first"
        )
    sweep = run_sweep(task.spec_path, sweep_dir or _sweep_dir(task.spec_path), workers)
    missing = collect(sweep, task.out, stem=False)
    if missing:
        raise SystemExit("not finished: " + ", ".join(missing))
    return cmd_report(task)


def cmd_report(task: Task) -> list[str]:
    """REPORT.md and verdict.csv of the final comparison, from ``task.out/<method>_seed<s>.csv`` alone.

    Two claims on final return, "best PC-PPO above best PPO" and "best PC-PPO above best bonus", each under the
    rule of docs/statistics.md (paired by seed; equivalence margin 10% of the other method's mean) and
    Holm-corrected over the two: a verdict other than inconclusive needs a Holm-adjusted permutation p < 0.05.
    Final entropy is reported beside them (margin 0.5 nats), as a secondary, uncorrected reading."""
    seeds = task.final_seeds
    data = {m: finals(task.out, m, seeds) for m in METHODS}
    ves = [verdict(data[a][1], data[b][1], margin=0.5) for a, b in CLAIMS]
    with open(task.out / "verdict.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["seed", *[f"{m}_final_return" for m in METHODS], *[f"{m}_final_entropy" for m in METHODS]])
        for i, s in enumerate(seeds):
            w.writerow([s, *[f"{data[m][0][i]:.6g}" for m in METHODS], *[f"{data[m][1][i]:.6g}" for m in METHODS]])
    spec = load_spec(task.spec_path)
    configs = {method_of(c): Candidate(method_of(c), c).stem for c in spec["configs"]}
    lines = [
        f"# Tuned baselines on {task.env}: the best PPO, the best entropy bonus and the best PC-PPO, fresh seeds",
        "",
        f"Commands: `experiments/tuning.py run --task {task.name}`, `select --task {task.name}` "
        f"([SELECTION.md](SELECTION.md)), `final --task {task.name}` (spec experiments/{task.spec_path.name}); "
        f"this REPORT again from the committed CSVs: `experiments/tuning.py report --task {task.name}`. "
        f"Seeds {seeds[0]}-{seeds[-1]}, never used before. "
        "Final return: mean episodic return over the last 100k steps; final entropy (nats, summed over action "
        "dimensions): mean of the last 20 iterations. Rule: docs/statistics.md, paired by seed, equivalence margin "
        "10% of the other method's mean return; Holm over the two return claims (a verdict other than "
        "inconclusive needs its Holm-adjusted permutation p < 0.05). Per-seed numbers: verdict.csv.",
        "",
        "| method | configuration | final return | IQM | 95% CI | final entropy |",
        "|---|---|---|---|---|---|",
    ]
    for m in METHODS:
        ret, ent, _ = data[m]
        lo, hi = bootstrap_ci(ret)
        lines.append(
            f"| {m} | {configs[m]} | {ret.mean():.0f} | {iqm(ret):.0f} | [{lo:.0f}, {hi:.0f}] | {ent.mean():.2f} |"
        )
    lines += [
        "",
        "| claim | difference | 95% interval | perm p | Holm p | t p | TOST p | verdict |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for a, b, v, p, word in claim_verdicts(data):
        lines.append(
            f"| best {a} above best {b} | {v['diff']:+.0f} | [{v['ci'][0]:.0f}, {v['ci'][1]:.0f}] | "
            f"{v['p_perm']:.3f} | {p:.3f} | {v['p_t']:.3f} | {v['p_tost']:.3f} | **{word}** |"
        )
    lines += ["", "Secondary (not corrected): final entropy.", ""]
    for (a, b), v in zip(CLAIMS, ves, strict=True):
        lines.append(f"- best {a} above best {b}: {format_verdict(v, digits=2)}")
    groups = {m: data[m][2] for m in METHODS}
    plot_metric(groups, "episodic_return", task.out / "reward.png", "episodic return", f"{task.env}: tuned methods")
    plot_metric(groups, "entropy", task.out / "entropy.png", "", f"{task.env}: policy entropy")
    lines += ["", "![reward](reward.png)", "![entropy](entropy.png)"]
    (task.out / "REPORT.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("step", choices=["run", "select", "final", "report"])
    ap.add_argument("--task", required=True, choices=sorted(TASKS))
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    task = TASKS[args.task]()
    if args.step == "run":
        missing = cmd_run(task, args.workers)
        print(f"{len(missing)} tuning run(s) not finished" + (": " + ", ".join(missing) if missing else ""))
    elif args.step == "select":
        cmd_select(task)
    elif args.step == "final":
        cmd_final(task, args.workers)
    else:
        cmd_report(task)


if __name__ == "__main__":
    main()
