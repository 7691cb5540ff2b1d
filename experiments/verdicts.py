"""Every claim of the committed REPORTs and README, recomputed from the committed CSVs under the one rule.

    .venv/bin/python experiments/verdicts.py            # writes results/VERDICTS.md and results/verdicts.csv

and adds (or replaces) the section "Under the one rule (issue 18)" of each study's REPORT.md with its claims.

The rule is docs/statistics.md (``proxrl.analysis.verdict``): the envelope of the t-interval and the BCa
bootstrap interval must exclude 0 on the claimed side and the permutation test (paired: sign flips) must
give p < 0.05; "no difference" claims need TOST within a stated margin (returns: 10% of PPO's mean final
return in the same study; entropy: 0.5 nats); a study at the task's return ceiling draws no verdict; a
family of cells is Holm-corrected; a cell picked after seeing it counts only its later seeds. Each claim
below names its study folder, the two methods, the seeds and the old verdict (as its REPORT or README
stated it). Final return: mean episodic return over the last 100k steps, for every run (the 200k-step
discrete runs included: the window docs/statistics.md states); final entropy (nats, summed over the action
dimensions): the mean of the last 20 iterations, or of the final-return window for the studies made by
``proxrl reproduce`` (results/hopper, results/discrete), as their REPORTs measured it. The primary family
(experiments/PRIMARY.md) opens the file; every other row is labelled exploratory.
"""

from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from proxrl.analysis import final_entropy, final_return, holm, read_metrics, verdict

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tuning import METHODS, TASKS, Task, claim_verdicts, finals  # noqa: E402  (experiments/tuning.py)

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"
S10, S5 = list(range(10)), list(range(5))


@dataclass
class Claim:
    """One claim: ``a`` compared with ``b`` on ``measure`` over ``seeds`` of the study ``folder``."""

    text: str
    folder: str
    a: str
    b: str
    seeds: list[int]
    old: str
    old_cat: str  # holds | contradicted | inconclusive | equivalent
    measure: str = "return"  # return | entropy
    direction: int = 1
    equivalence: bool = False  # a claim of "no difference": TOST with the margin
    reproduce: bool = False  # made by `proxrl reproduce` (its entropy window)
    ceiling: float | None = None  # the task's maximum return, if any
    note: str = ""
    ref: str = "ppo"  # the method whose mean sets the return margin
    fresh: bool = False  # a confirmation on fresh seeds: ``old`` is what the earlier seeds gave
    replication: bool = False  # the same seeds in another framework: ``old`` is what proxrl gave
    extra: dict = field(default_factory=dict)


def _window(m: dict[str, np.ndarray]) -> int:
    """The final-return window docs/statistics.md states: the last 100k steps, whatever the run's length (until
    issue 35 this took the last 10% of a run shorter than 1M steps, a window the rule did not state)."""
    return 100_000


def run_values(folder: Path, method: str, seeds: list[int], measure: str, reproduce: bool) -> np.ndarray:
    """Final return or final entropy of ``folder/<method>_seed<s>.csv`` for each seed."""
    out = []
    for s in seeds:
        m = read_metrics(folder / f"{method}_seed{s}.csv")
        w = _window(m)
        if measure == "return":
            out.append(final_return(m["global_step"], m["episodic_return"], w))
        elif reproduce:
            out.append(float(np.nanmean(m["entropy"][m["global_step"] > m["global_step"].max() - w])))
        else:
            out.append(final_entropy(m["entropy"]))
    return np.array(out)


def table_values(path: Path, where: dict, seeds: list[int], column: str) -> np.ndarray:
    """``column`` of the rows of a runs.csv matching ``where`` (string compare), ordered by seed."""
    with open(path, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if all(str(r[k]) == str(v) for k, v in where.items())]
    by_seed = {int(r["seed"]): float(r[column]) for r in rows}
    return np.array([by_seed[s] for s in seeds])


def margin_for(c: Claim, ref_values: np.ndarray) -> float:
    """The pre-stated margin: 10% of the reference's mean final return, or 0.5 nats of entropy."""
    return 0.5 if c.measure == "entropy" else 0.1 * abs(float(np.mean(ref_values)))


def claims() -> list[Claim]:
    """The claims of README's Results section and the REPORTs, with their old verdicts."""
    hc, hcb, long = "halfcheetah_seeds", "halfcheetah_bonus", "halfcheetah_long_bonus"
    return [
        Claim(
            "Hopper: PC-PPO reaches a higher return than PPO (or, under TOST, the same)",
            "hopper",
            "pc-ppo",
            "ppo",
            S10,
            "not shown (same return; CI [-338, 405])",
            "inconclusive",
            equivalence=True,
            reproduce=True,
        ),
        Claim(
            "Hopper: PC-PPO explores more (final entropy above PPO's)",
            "hopper",
            "pc-ppo",
            "ppo",
            S10,
            "contradicted (CI [-0.62, -0.00])",
            "contradicted",
            measure="entropy",
            reproduce=True,
        ),
        Claim(
            "Hopper: an entropy bonus of 0.01 costs reward",
            "hopper",
            "ppo-ent0.01",
            "ppo",
            S10,
            "costs reward (2,234 vs 2,593; README)",
            "holds",
            direction=-1,
            reproduce=True,
        ),
        Claim(
            "Hopper (results/ppo_hopper): PC-PPO matches PPO's return",
            "ppo_hopper",
            "pc-ppo_8x256",
            "ppo_8x256",
            S5,
            "same return (2,598 vs 2,585)",
            "equivalent",
            equivalence=True,
            ref="ppo_8x256",
        ),
        Claim(
            "A2C: PC-A2C keeps a higher entropy than A2C",
            "a2c",
            "pc-a2c",
            "a2c",
            S5,
            "held (+0.13, CI [0.06, 0.19])",
            "holds",
            measure="entropy",
        ),
        Claim(
            "A2C: PC-A2C's return above A2C's",
            "a2c",
            "pc-a2c",
            "a2c",
            S5,
            "not significant (CI [-237, 734])",
            "inconclusive",
            ref="a2c",
        ),
        Claim(
            "New statistics: value_variance's return vs PPO",
            "new_statistics",
            "value_variance",
            "ppo",
            S5,
            "not distinguishable",
            "inconclusive",
            equivalence=True,
        ),
        Claim(
            "New statistics: marginal_action_entropy's return vs PPO",
            "new_statistics",
            "marginal_action_entropy",
            "ppo",
            S5,
            "not distinguishable",
            "inconclusive",
            equivalence=True,
        ),
        Claim(
            "k sensitivity: k = 0.1 keeps more entropy than k = 0.01",
            "k_sensitivity",
            "0.1",
            "pc-ppo",
            S5,
            "keeps more entropy (REPORT)",
            "holds",
            measure="entropy",
        ),
        Claim(
            "k sensitivity: k = 0.03 keeps more entropy than k = 0.01",
            "k_sensitivity",
            "0.03",
            "pc-ppo",
            S5,
            "keeps more entropy (REPORT)",
            "holds",
            measure="entropy",
        ),
        Claim(
            "k sensitivity: k = 0.001's return vs k = 0.01's",
            "k_sensitivity",
            "0.001",
            "pc-ppo",
            S5,
            "does not depend measurably on k",
            "inconclusive",
            equivalence=True,
        ),
        Claim(
            "k sensitivity: k = 0.1's return vs k = 0.01's",
            "k_sensitivity",
            "0.1",
            "pc-ppo",
            S5,
            "does not depend measurably on k",
            "inconclusive",
            equivalence=True,
        ),
        Claim(
            "Decay 0.999: return above PPO's",
            "decay_sensitivity",
            "0.999",
            "ppo",
            S10,
            "not shown (+114, CI [-160, 376])",
            "inconclusive",
        ),
        Claim(
            "Decay 0.999 keeps PPO's entropy",
            "decay_sensitivity",
            "0.999",
            "ppo",
            S10,
            "keeps PPO's entropy",
            "equivalent",
            measure="entropy",
            equivalence=True,
        ),
        Claim(
            "Decay 0.99 (default) does not keep PPO's entropy (lower)",
            "decay_sensitivity",
            "pc-ppo",
            "ppo",
            S10,
            "does not keep it",
            "holds",
            measure="entropy",
            direction=-1,
        ),
        Claim(
            "Hopper cell lr 1e-3 / log-std -1, all 10 seeds (0-4 picked the cell)",
            "hopper_cell_seeds",
            "pc-ppo",
            "ppo",
            S10,
            "holds with 10 seeds (+604, CI [135, 1114])",
            "holds",
            note="seeds 0-4 chose this cell among 9: selection-biased, not a confirmation",
        ),
        Claim(
            "Hopper cell lr 1e-3 / log-std -1, selection-free seeds 5-9",
            "hopper_cell_seeds",
            "pc-ppo",
            "ppo",
            list(range(5, 10)),
            "+565, CI [-102, 1359] (stated, no verdict)",
            "inconclusive",
            note="the only seeds that confirm; fresh seeds 10-19 pre-registered (experiments/confirm_hopper_cell.toml)",
        ),
        Claim(
            "HalfCheetah 1M: PC-PPO's return above PPO's",
            hc,
            "pc-ppo",
            "ppo",
            S10,
            "holds (+846, CI [386, 1313])",
            "holds",
        ),
        Claim(
            "HalfCheetah 1M: PC-PPO keeps exploring (final entropy above PPO's)",
            hc,
            "pc-ppo",
            "ppo",
            S10,
            "keeps exploring (entropy above PPO's throughout)",
            "holds",
            measure="entropy",
        ),
        Claim(
            "HalfCheetah 1M: the new seeds 5-9 replicate on their own",
            hc,
            "pc-ppo",
            "ppo",
            list(range(5, 10)),
            "replicate (+1,167, CI [630, 1630])",
            "holds",
        ),
        Claim("HalfCheetah 1M: entropy bonus 0.01 above PPO", hcb, "0.01", "ppo", S10, "+607, CI [53, 1237]", "holds"),
        Claim(
            "HalfCheetah 1M: entropy bonus 0.001 above PPO",
            hcb,
            "0.001",
            "ppo",
            S10,
            "+710 (also leaves the plateau)",
            "holds",
        ),
        Claim(
            "HalfCheetah 1M: bonus 0.01 does not differ from PC-PPO",
            hcb,
            "0.01",
            "pc-ppo",
            S10,
            "neither bonus differs from PC-PPO",
            "inconclusive",
            equivalence=True,
        ),
        Claim(
            "HalfCheetah 3M: PC-PPO's return above PPO's",
            long,
            "pc-ppo",
            "ppo",
            S5,
            "bold +2,323 [742, 3920]",
            "holds",
            note="5 seeds; pre-registered 10-seed confirmation: experiments/confirm_halfcheetah_3m.toml",
        ),
        Claim("HalfCheetah 3M: bonus 0.01 above PPO", long, "0.01", "ppo", S5, "+2,238 [986, 3179]", "holds"),
        Claim(
            "HalfCheetah 3M: PC-PPO's entropy falls with PPO's (no difference)",
            long,
            "pc-ppo",
            "ppo",
            S5,
            "falls with PPO's (+0.32, CI [-0.65, 1.47])",
            "equivalent",
            measure="entropy",
            equivalence=True,
        ),
        Claim(
            "CartPole-v1: entropy bonus and PC-PPO reach the same return",
            "discrete/CartPole-v1",
            "pc-ppo",
            "ppo-ent0.01",
            S10,
            "held (CI [-0.9, 0.0])",
            "equivalent",
            equivalence=True,
            reproduce=True,
            ceiling=500.0,
        ),
        Claim(
            "Acrobot-v1: entropy bonus and PC-PPO reach the same return",
            "discrete/Acrobot-v1",
            "pc-ppo",
            "ppo-ent0.01",
            S10,
            "held",
            "equivalent",
            equivalence=True,
            reproduce=True,
            note="re-judged (issue 35) with the window docs/statistics.md states, the last 100k of the 200k steps: "
            "PC-PPO is above the bonus on 10 of 10 seeds ('holds' is the rule's word for that side), so 'the same "
            "return' does not stand; the last 10% "
            "(20k steps), which this script used before without the rule stating it, read equivalent",
        ),
    ]


S1019 = list(range(10, 20))


def confirmations() -> list[Claim]:
    """The pre-registered confirmations (experiments/PREREGISTRATION.md): evaluated once all their runs are in."""
    hc = "HalfCheetah 1M: PC-PPO's return above PPO's"
    return [
        Claim(
            f"CONFIRMATION (fresh seeds): {hc}",
            "confirm_halfcheetah_1m",
            "pc-ppo",
            "ppo",
            S1019,
            "holds with seeds 0-9 (+846)",
            "holds",
            note="pre-registered, commit 5235e8a",
            fresh=True,
        ),
        Claim(
            "CONFIRMATION (fresh seeds): HalfCheetah 3M: PC-PPO's return above PPO's",
            "confirm_halfcheetah_3m",
            "pc-ppo",
            "ppo",
            S1019,
            "+2,323 with seeds 0-4 (inconclusive)",
            "inconclusive",
            note="pre-registered, commit 5235e8a",
            fresh=True,
        ),
        Claim(
            "CONFIRMATION (fresh seeds): Hopper cell lr 1e-3 / log-std -1: PC-PPO above PPO",
            "confirm_hopper_cell",
            "pc-ppo",
            "ppo",
            S1019,
            "+565 with seeds 5-9 (inconclusive)",
            "inconclusive",
            note="pre-registered, commit 5235e8a",
            fresh=True,
        ),
        Claim(
            "PLACEBO: PC-PPO's return above the placebo's (HalfCheetah 1M)",
            "placebo_halfcheetah",
            "pc-ppo",
            "log_std_contrast",
            S1019,
            "(new)",
            "inconclusive",
            note="pre-registered, commit 5cb8d3d",
        ),
        Claim(
            "PLACEBO (persistent push): PC-PPO's return above linear_drift's (HalfCheetah 1M)",
            "placebo_drift_halfcheetah",
            "pc-ppo",
            "linear_drift",
            S1019,
            "(new)",
            "inconclusive",
            note="pre-registered with the second placebo (experiments/PREREGISTRATION.md)",
        ),
    ]


def replications() -> list[Claim]:
    """The SB3 replication (results/sb3, issue 15): the same protocol in Stable-Baselines3 with proxrl.sb3.PCPPO."""
    cheetah, hopper = "sb3/HalfCheetah-v5", "sb3/Hopper-v5"
    return [
        Claim(
            "SB3 REPLICATION: HalfCheetah 1M: PC-PPO's return above PPO's (proxrl.sb3.PCPPO vs SB3's PPO)",
            cheetah,
            "pc-ppo",
            "ppo",
            S10,
            "holds in proxrl (+846)",
            "holds",
            replication=True,
        ),
        Claim(
            "SB3 REPLICATION: HalfCheetah 1M: PC-PPO keeps a higher final entropy",
            cheetah,
            "pc-ppo",
            "ppo",
            S10,
            "inconclusive in proxrl (+0.65)",
            "inconclusive",
            replication=True,
            measure="entropy",
        ),
        Claim(
            "SB3 REPLICATION: Hopper 1M: PC-PPO reaches a higher return than PPO (or, under TOST, the same)",
            hopper,
            "pc-ppo",
            "ppo",
            S10,
            "inconclusive in proxrl (+63)",
            "inconclusive",
            replication=True,
            equivalence=True,
        ),
        Claim(
            "SB3 REPLICATION: Hopper 1M: PC-PPO keeps a higher final entropy",
            hopper,
            "pc-ppo",
            "ppo",
            S10,
            "inconclusive in proxrl (-0.31)",
            "inconclusive",
            replication=True,
            measure="entropy",
        ),
    ]


def report_of(folder: str) -> str:
    """The REPORT.md of a study folder, relative to results/ (the SB3 replication's env subfolders share one)."""
    return "sb3/REPORT.md" if folder.startswith("sb3/") else f"{folder}/REPORT.md"


def _complete(c: Claim) -> bool:
    folder = RESULTS / c.folder
    return all((folder / f"{m}_seed{s}.csv").exists() for m in (c.a, c.b) for s in c.seeds)


def why(c: Claim, new: str, v: dict) -> str:
    """Why the verdict changed (or did not), from the numbers."""
    n = v["n"][0]
    lo, hi = v["ci"]
    parts = []
    if c.old == "(new)":
        parts.append("a new claim")
    elif new == c.old_cat:
        parts.append("unchanged")
    if n <= 5 and (lo > 0 or hi < 0) and v["p_perm"] >= 0.05:
        parts.append("the interval excludes 0 but 5 pairs cannot pass the sign-flip test (p ≥ 0.0625)")
    elif c.old_cat in ("holds", "contradicted") and new == "inconclusive" and lo <= 0 <= hi:
        if c.fresh:
            parts.append("on the fresh seeds the t/BCa envelope includes 0")
        elif c.replication:
            parts.append("in SB3 the t/BCa envelope includes 0: the effect does not replicate")
        else:
            parts.append("the t/BCa envelope includes 0 (the percentile bootstrap was too narrow)")
    if c.equivalence and new == "inconclusive":
        parts.append(f"TOST p = {v['p_tost']:.2f}: no equivalence within ±{v['margin']:.3g} (absence of evidence)")
    if c.old_cat == "equivalent" and new == "inconclusive" and not c.equivalence:
        parts.append("no margin was stated")
    if c.note:
        parts.append(c.note)
    return "; ".join(parts) or "-"


def evaluate(c: Claim) -> dict:
    """The claim's verdict under the rule and the numbers behind it."""
    folder = RESULTS / c.folder
    a = run_values(folder, c.a, c.seeds, c.measure, c.reproduce)
    b = run_values(folder, c.b, c.seeds, c.measure, c.reproduce)
    ref = run_values(folder, c.ref, c.seeds, "return", c.reproduce) if c.measure == "return" else b
    margin = margin_for(c, ref) if c.equivalence else None
    v = verdict(a, b, direction=c.direction, margin=margin)
    new = v["verdict"]
    if c.ceiling is not None and np.all(np.concatenate([a, b]) >= 0.98 * c.ceiling):
        new = "uninformative (ceiling)"
    return {"claim": c, "a": a, "b": b, "v": v, "new": new}


def family_rows() -> list[dict]:
    """results/robustness: the grid pooled over its 45 pairs, and the 9 cells read with Holm's correction."""
    path = RESULTS / "robustness" / "runs.csv"
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    cells = sorted({(float(r["learning_rate"]), float(r["log_std_init"])) for r in rows})
    pa, pb, per_cell = [], [], []
    for lr, ls in cells:
        w = {"learning_rate": _fmt(rows, "learning_rate", lr), "log_std_init": _fmt(rows, "log_std_init", ls)}
        a = table_values(path, {**w, "method": "pc-ppo"}, S5, "final_return")
        b = table_values(path, {**w, "method": "ppo"}, S5, "final_return")
        pa.append(a)
        pb.append(b)
        per_cell.append(((lr, ls), verdict(a, b)))
    adj = holm([v["p_perm"] for _, v in per_cell])
    grid = verdict(np.concatenate(pa), np.concatenate(pb))
    out = [
        {
            "text": "Robustness grid (Hopper, 9 cells x 5 seeds): PC-PPO's return above PPO's, pooled over 45 pairs",
            "folder": "robustness",
            "old": "not shown (+114, paired CI [-90, 320])",
            "old_cat": "inconclusive",
            "v": grid,
            "new": grid["verdict"],
            "why": "unchanged" if grid["verdict"] == "inconclusive" else "-",
            "n": 45,
            "seeds": "0-4 x 9 cells",
        }
    ]
    passing = [
        f"lr {lr:g} / log-std {ls:g}"
        for ((lr, ls), v), p in zip(per_cell, adj, strict=True)
        if v["verdict"] != "inconclusive" and p < 0.05
    ]
    best = min(range(len(per_cell)), key=lambda i: per_cell[i][1]["p_perm"])
    (lr, ls), vb = per_cell[best]
    out.append(
        {
            "text": "Robustness cells: any of the 9 cells differs (Holm over the family)",
            "folder": "robustness",
            "old": "none after Bonferroni; lr 1e-3 / log-std -1 +643 [121, 1139] read alone",
            "old_cat": "inconclusive",
            "v": vb,
            "new": ("holds in " + ", ".join(passing)) if passing else "inconclusive",
            "why": (
                f"smallest cell p (lr {lr:g} / log-std {ls:g}): permutation p = {vb['p_perm']:.3f}, Holm-adjusted "
                f"{adj[best]:.2f}; 5 pairs per cell cannot pass the sign-flip test (p ≥ 0.0625)"
            ),
        }
    )
    return out


def _tuned_complete(task: Task) -> bool:
    return all((task.out / f"{m}_seed{s}.csv").exists() for m in METHODS for s in task.final_seeds)


def tuned_rows() -> list[dict]:
    """results/tuned_<task> (experiments/TUNING.md, section 4): each method's selected configuration on fresh seeds
    20-29; per task the two claims "best PC-PPO above best PPO" and "... above best bonus", Holm over the two (a
    verdict other than inconclusive needs a Holm-adjusted permutation p < 0.05), as experiments/tuning.py's REPORT.
    A task appears once all its 30 runs are in."""
    out = []
    for task in (make() for make in TASKS.values()):
        if not _tuned_complete(task):
            continue
        data = {m: finals(task.out, m, task.final_seeds) for m in METHODS}
        for _, b, v, p, word in claim_verdicts(data):
            out.append(
                {
                    "text": f"TUNED BASELINES (fresh seeds): {task.env} 1M: the best PC-PPO's return above the best "
                    + ("PPO's" if b == "ppo" else "entropy bonus's"),
                    "folder": task.out.name,
                    "old": "(new)",
                    "old_cat": "inconclusive",
                    "v": v,
                    "new": word,
                    "why": f"a new claim; configurations picked by the pre-stated rule (SELECTION.md); Holm p {p:.3f}",
                    "n": len(task.final_seeds),
                    "seeds": f"{task.final_seeds[0]}-{task.final_seeds[-1]}",
                }
            )
    return out


def _fmt(rows: list[dict], col: str, value: float) -> str:
    return next(r[col] for r in rows if float(r[col]) == value)


def task_rows() -> list[dict]:
    """results/tasks: PC-PPO - PPO per task, 5 paired seeds."""
    path = RESULTS / "tasks" / "runs.csv"
    out = []
    for env in ("Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "Ant-v5"):
        a = table_values(path, {"env": env, "method": "pc-ppo"}, S5, "final_return")
        b = table_values(path, {"env": env, "method": "ppo"}, S5, "final_return")
        v = verdict(a, b, margin=0.1 * abs(b.mean()))
        out.append(
            {
                "text": f"More tasks, {env} (5 seeds): PC-PPO's return vs PPO's",
                "folder": "tasks",
                "old": "no difference whose CI excludes 0",
                "old_cat": "inconclusive",
                "v": v,
                "new": v["verdict"],
                "why": "unchanged"
                + (
                    ""
                    if v["verdict"] != "inconclusive"
                    else f"; TOST p = {v['p_tost']:.2f} (margin ±{v['margin']:.0f})"
                ),
            }
        )
    return out


def primary_section() -> list[str]:
    """The primary family of experiments/PRIMARY.md: six rows, each "pending" until its study has a verdict."""
    from primary import CLAIMS, ENVS, TASKS

    words = {"a": "(a) more stable: smaller largest drawdown", "b": "(b) higher final return (training episodes)"}
    words["c"] = "(c) more exploration: higher final entropy"
    seeds = {"hopper": "198 planned (100-297)", "halfcheetah": "162 planned (100-261)"}
    lines = [
        "## Primary family (experiments/PRIMARY.md)",
        "",
        "Pre-registered in experiments/PRIMARY.md before any of its runs, and sized by experiments/power.py "
        "(results/primary/POWER.md). Six claims, PC-PPO minus PPO paired by seed, each method tuned on equal "
        "terms; Holm over exactly these six. **Pending** means no verdict yet: the runs have not finished. "
        "Verdicts per look: [primary/REPORT.md](primary/REPORT.md) (`experiments/primary.py report`).",
        "",
        "| claim | family | task | seeds | verdict | status |",
        "|---|---|---|---|---|---|",
    ]
    for task in TASKS:
        status = f"equal-terms tuning under way (its runs so far: results/primary/{task}/tuning)"
        for cid, _, _ in CLAIMS:
            lines.append(f"| {words[cid]} | primary | {ENVS[task]} | {seeds[task]} | **pending** | {status} |")
    return [*lines, ""]


def _numbers(v: dict, measure: str) -> str:
    d = 2 if measure == "entropy" else 0
    s = f"{v['diff']:+.{d}f} [{v['ci'][0]:.{d}f}, {v['ci'][1]:.{d}f}], perm p = {v['p_perm']:.3f}, t p = {v['p_t']:.3f}"
    if v["margin"] is not None:
        s += f", TOST p = {v['p_tost']:.2f} (±{v['margin']:.{d}f})"
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(RESULTS / "VERDICTS.md"))
    ap.add_argument("--no-reports", action="store_true", help="do not add the section to each study's REPORT.md")
    args = ap.parse_args()
    rows = []
    pending = [c for c in confirmations() if not _complete(c)]
    for c in claims() + replications() + [c for c in confirmations() if _complete(c)]:
        e = evaluate(c)
        rows.append(
            {
                "text": c.text,
                "folder": c.folder,
                "old": c.old,
                "old_cat": c.old_cat,
                "v": e["v"],
                "new": e["new"],
                "why": why(c, e["new"], e["v"])
                if not e["new"].startswith("uninformative")
                else "every run of both methods is at the 500 ceiling: zero variance, no test can tell them apart",
                "measure": c.measure,
                "n": len(c.seeds),
                "seeds": f"{c.seeds[0]}-{c.seeds[-1]}",
            }
        )
    for r in family_rows() + task_rows() + tuned_rows():
        r.setdefault("measure", "return")
        r.setdefault("n", 5)
        r.setdefault("seeds", "0-4")
        rows.append(r)
    lines = [
        "# Every claim under the one rule",
        "",
        *primary_section(),
        "## Exploratory claims (every row below)",
        "",
        "None of the rows below is in the primary family. Each was chosen, extended or re-judged after its data "
        "were seen, or was never sized for power, so each is **exploratory**: a lead, not a finding, whatever "
        "its verdict word. Holm runs only within the families named in a row (the 9-cell grid, the tuned pairs).",
        "",
        "Command: `.venv/bin/python experiments/verdicts.py` (from the committed CSVs; rule: "
        "[docs/statistics.md](../docs/statistics.md)). Difference = first method minus second, paired by seed; "
        "interval = envelope of the 95% t-interval and the BCa bootstrap interval; perm p = exact sign-flip test; "
        "t p = paired t-test; TOST only for claims of no difference (margin: 10% of PPO's mean final return, or "
        "0.5 nats). Entropy in nats, summed over action dimensions. Per-claim numbers also in "
        "[verdicts.csv](verdicts.csv).",
        "",
        "| claim | family | study | seeds | old verdict | new verdict | numbers | why it changed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['text']} | exploratory | [{r['folder']}]({report_of(r['folder'])}) | {r['n']} ({r['seeds']}) | "
            f"{r['old']} | **{r['new']}** | {_numbers(r['v'], r['measure'])} | {r['why']} |"
        )
    changed = sum(1 for r in rows if r["new"] != r["old_cat"])
    lines += ["", f"{len(rows)} claims; {changed} verdicts change category under the rule."]
    if pending:
        lines += ["", "Pre-registered studies not yet finished (their rows appear here once all runs are in):", ""]
        lines += [f"- {c.text} (results/{c.folder}, seeds {c.seeds[0]}-{c.seeds[-1]}; {c.note})" for c in pending]
    waiting = [t for t in (make() for make in TASKS.values()) if not _tuned_complete(t)]
    if waiting:
        lines += ["", "Tuned baselines not yet finished (experiments/TUNING.md, section 4; seeds 20-29):", ""]
        lines += [f"- {t.env}: results/{t.out.name}" for t in waiting]
    Path(args.out).write_text("\n".join(lines) + "\n")
    with open(Path(args.out).with_name("verdicts.csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "claim",
                "study",
                "n",
                "old_verdict",
                "new_verdict",
                "diff",
                "ci_lo",
                "ci_hi",
                "ci_t_lo",
                "ci_t_hi",
                "ci_bca_lo",
                "ci_bca_hi",
                "p_perm",
                "p_t",
                "margin",
                "p_tost",
            ]
        )
        for r in rows:
            v = r["v"]
            w.writerow(
                [
                    r["text"],
                    r["folder"],
                    r["n"],
                    r["old"],
                    r["new"],
                    f"{v['diff']:.6g}",
                    f"{v['ci'][0]:.6g}",
                    f"{v['ci'][1]:.6g}",
                    f"{v['ci_t'][0]:.6g}",
                    f"{v['ci_t'][1]:.6g}",
                    f"{v['ci_bca'][0]:.6g}",
                    f"{v['ci_bca'][1]:.6g}",
                    f"{v['p_perm']:.6g}",
                    f"{v['p_t']:.6g}",
                    "" if v["margin"] is None else f"{v['margin']:.6g}",
                    f"{v['p_tost']:.6g}",
                ]
            )
    print("\n".join(lines))
    if not args.no_reports:
        write_report_sections(rows)


REPORT_SECTION = "## Under the one rule (issue 18)"


def write_report_sections(rows: list[dict]) -> None:
    """Replace or add, in each affected study's REPORT.md, the section listing its claims under the rule."""
    by_folder: dict[str, list[dict]] = {}
    for r in rows:
        by_folder.setdefault(r["folder"], []).append(r)
    for folder, rs in by_folder.items():
        if folder.startswith(("confirm_", "placebo_", "sb3/", "tuned_")):
            continue  # their REPORTs get their own analysis (rule_report.py, placebo_report.py, sb3_replication.py,
            # tuning.py)
        report = RESULTS / folder / "REPORT.md"
        text = report.read_text()
        if REPORT_SECTION in text:
            text = text[: text.index(REPORT_SECTION)].rstrip() + "\n"
        sec = [
            REPORT_SECTION,
            "",
            "Recomputed from this folder's CSVs by `.venv/bin/python experiments/verdicts.py` under the rule of "
            "docs/statistics.md (95% envelope of the t-interval and the BCa interval, exact sign-flip test, "
            "TOST for no-difference claims; all rows: results/VERDICTS.md). The numbers above are unchanged; "
            "where a verdict above differs from this one, this one applies.",
            "",
            "| claim | seeds | old verdict | new verdict | numbers | why |",
            "|---|---|---|---|---|---|",
        ]
        if folder == "robustness":
            sec[2] += (
                " heatmap.png is now drawn by `experiments/figures.py`: the paired difference per cell with this "
                "rule's interval and p (experiments/robustness.py's own heatmap showed each method's IQM)."
            )
        sec += [
            f"| {r['text']} | {r['n']} ({r['seeds']}) | {r['old']} | **{r['new']}** | "
            f"{_numbers(r['v'], r['measure'])} | {r['why']} |"
            for r in rs
        ]
        report.write_text(text + "\n" + "\n".join(sec) + "\n")


if __name__ == "__main__":
    main()
