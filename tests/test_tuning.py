"""experiments/tuning.py (issue 18, item 4): candidates read from the committed studies, the pre-stated selection
rule, and the whole run -> select -> final pipeline on a tiny task."""

from __future__ import annotations

import csv
import tomllib

import numpy as np
import pytest

from experiments import tuning
from proxrl.runsets.sweep import configurations, load_spec


def test_hopper_candidates_match_the_studies_own_summaries():
    """Each committed candidate's mean over seeds 0-4 equals the mean its study's sweep summary recorded."""
    task = tuning.hopper()
    assert [sum(c.method == m for c in task.candidates) for m in tuning.METHODS] == [9, 7, 7]
    assert [sum(c.is_default for c in task.candidates if c.method == m) for m in tuning.METHODS] == [1, 1, 1]
    with open(tuning.ROOT / "results" / "k_sensitivity" / "sweep_summary.csv", newline="") as fh:
        summary = {float(r["proximity.k"]): float(r["final_mean"]) for r in csv.DictReader(fh)}
    ks = [c for c in task.candidates if c.source.startswith("csv:k_sensitivity")]
    assert len(ks) == 4
    for c in ks:
        assert tuning.tuning_finals(task, c).mean() == pytest.approx(summary[c.overrides["proximity.k"]], rel=1e-9)
    with open(tuning.ROOT / "results" / "robustness" / "runs.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["method"] == "ppo" and r["learning_rate"] == "0.001"]
    cell = [float(r["final_return"]) for r in rows if r["log_std_init"] == "0.5"]
    c = next(c for c in task.candidates if c.stem == "ppo_lr0.001_logstd0.5")
    assert len(cell) == 5 and tuning.tuning_finals(task, c).mean() == pytest.approx(np.mean(cell))


def test_the_default_wins_a_tie_within_one_return_unit():
    d = tuning.candidate("pc-ppo", k=0.01)
    other = tuning.candidate("pc-ppo", k=0.1)
    assert d.is_default and not other.is_default and other.stem == "pc-ppo_k0.1_decay0.99"
    assert tuning.choose({d: 100.0, other: 100.9}) is d
    assert tuning.choose({d: 100.0, other: 101.1}) is other
    assert tuning.choose({d: 100.0, other: 50.0}) is d


BASE = """
[base]
env = "InvertedPendulum-v5"
total_steps = 512
num_envs = 2
"ppo.num_steps" = 128
"ppo.num_minibatches" = 2
"ppo.num_epochs" = 1
"""


def _shifted_copy(src, dst, by):
    """A committed study's run, made from ``src`` with every return moved by ``by``."""
    with open(src, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        if r["episodic_return"] not in ("", "nan"):
            r["episodic_return"] = str(float(r["episodic_return"]) + by)
    dst.parent.mkdir(parents=True, exist_ok=True)
    with open(dst, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


@pytest.mark.slow
def test_run_select_final_on_a_tiny_task(tmp_path):
    """Tuning sweeps run and land as CSVs; select picks per method and writes a [[configs]] spec; final runs it."""
    specs = []
    for method, extra in [
        ("ppo", 'algo = "ppo"\n[grid]\n"ppo.learning_rate" = [1e-3]\n'),
        ("bonus", 'algo = "ppo"\n[grid]\n"ppo.ent_coef" = [0.03]\n'),
        ("pc-ppo", 'algo = "pc-ppo"\n[grid]\n"proximity.k" = [0.1]\n'),
    ]:
        p = tmp_path / f"tune_{method}.toml"
        p.write_text(f'name = "t-{method}"\nseeds = [0]\n' + BASE + extra)
        specs.append((method, p))
    cands = [
        tuning.candidate("ppo", "csv:given:ppo"),  # the default, from a committed study
        tuning.candidate("ppo", lr=1e-3),
        tuning.candidate("bonus", ent=0.03),
        tuning.candidate("bonus", "csv:given:bonus", ent=0.01),
        tuning.candidate("pc-ppo", k=0.1),
    ]
    small = {"total_steps": 512, "num_envs": 2, "ppo.num_steps": 128, "ppo.num_minibatches": 2, "ppo.num_epochs": 1}
    task = tuning.Task(
        "tiny",
        "InvertedPendulum-v5",
        specs,
        cands,
        tmp_path / "results" / "tuned_tiny",
        tuning_seeds=[0],
        final_seeds=[5, 6],
        base=small,
        final_spec=tmp_path / "tuned_final_tiny.toml",
        results=tmp_path / "results",
    )
    assert tuning.cmd_run(task, workers=2, sweeps=tmp_path / "sweeps") == []
    made = sorted(p.name for p in (task.out / "tuning").iterdir())
    assert made == ["bonus_ent0.03_seed0.csv", "pc-ppo_k0.1_decay0.99_seed0.csv", "ppo_lr0.001_logstd0_seed0.csv"]
    # on a fresh machine (no sweep folders) the committed CSVs are enough: nothing runs again
    assert tuning.cmd_run(task, workers=2, sweeps=tmp_path / "fresh") == [] and not (tmp_path / "fresh").exists()
    (task.out / "tuning" / "bonus_ent0.03_seed0.csv").unlink()
    assert not tuning.collected(specs[1][1], "bonus", task.out / "tuning")
    assert tuning.collected(specs[0][1], "ppo", task.out / "tuning")
    assert tuning.cmd_run(task, workers=2, sweeps=tmp_path / "sweeps") == []  # finished: copied again, not rerun
    assert (task.out / "tuning" / "bonus_ent0.03_seed0.csv").exists()
    with pytest.raises(SystemExit, match=r"ppo_lr0.0003_logstd0 \(no .*given/ppo_seed0.csv"):
        tuning.cmd_select(task)
    tuned = task.out / "tuning"
    # PPO's default 0.5 below lr 1e-3 (a tie: the default wins); the bonus's 0.01 5 below 0.03 (0.03 wins)
    _shifted_copy(tuned / "ppo_lr0.001_logstd0_seed0.csv", task.results / "given" / "ppo_seed0.csv", -0.5)
    _shifted_copy(tuned / "bonus_ent0.03_seed0.csv", task.results / "given" / "bonus_seed0.csv", -5)

    chosen = tuning.cmd_select(task)
    assert chosen["ppo"] is cands[0] and chosen["bonus"] is cands[2] and chosen["pc-ppo"] is cands[4]
    spec = load_spec(task.spec_path)
    assert spec["seeds"] == [5, 6] and tomllib.loads(task.spec_path.read_text())["base"]["env"] == "InvertedPendulum-v5"
    assert [tuning.method_of(c) for c in configurations(spec)] == ["ppo", "bonus", "pc-ppo"]
    assert configurations(spec)[1] == {"algo": "ppo", "ppo.ent_coef": 0.03}
    assert "**selected**" in (task.out / "SELECTION.md").read_text()
    with open(task.out / "selection.csv", newline="") as fh:
        assert sum(r["selected"] == "True" for r in csv.DictReader(fh)) == 3

    lines = tuning.cmd_final(task, workers=2, sweep_dir=tmp_path / "sweeps" / "final")
    for m in tuning.METHODS:
        assert [(task.out / f"{m}_seed{s}.csv").exists() for s in (5, 6)] == [True, True]
    report = (task.out / "REPORT.md").read_text()
    assert "best pc-ppo above best ppo" in report and "best pc-ppo above best bonus" in report
    assert (task.out / "reward.png").stat().st_size > 0 and len(lines) > 8
    with open(task.out / "verdict.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["seed"] for r in rows] == ["5", "6"] and len(rows[0]) == 7
    # `report` writes the same REPORT from the copied CSVs alone
    (task.out / "REPORT.md").unlink()
    assert tuning.cmd_report(task) == lines and (task.out / "REPORT.md").read_text() == report
