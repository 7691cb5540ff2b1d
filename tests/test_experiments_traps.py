"""proxrl reproduce and proxrl plot without traps (issue #17): verdicts only from 3 seeds, outputs under runs/,
the whole command and the wall time in REPORT.md; seed folders grouped, fine bins, short runs drawn."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest

from proxrl.cli import main
from proxrl.plotting import _edges, group_runs, plot_metric
from proxrl.progress import Progress, format_duration


def _write_metrics(path: Path, steps: np.ndarray, rng: np.random.Generator, log_std: bool = True) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = ["iteration", "global_step", "episodic_return", "entropy", "time"] + (["log_std"] if log_std else [])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for i, s in enumerate(steps):
            row = [i + 1, int(s), float(rng.normal(100 + s / 100, 5)), float(1 - s / steps[-1]), 0.01 * (i + 1)]
            w.writerow(row + ([float(-s / steps[-1])] if log_std else []))


@pytest.fixture
def fake_runs(monkeypatch):
    """reproduce() with run_units replaced by one that writes synthetic metrics: no training."""
    import proxrl.runsets.reproduce as rep

    def run_units(units, workers):
        for u in units:
            steps = np.arange(1, u.config.num_iterations + 1) * u.config.batch_size
            rng = np.random.default_rng(hash((u.method, u.seed)) % 2**32)
            _write_metrics(u.run_dir / "metrics.csv", steps, rng, log_std=u.config.env.startswith("Hopper"))

    monkeypatch.setattr(rep, "run_units", run_units)


@pytest.mark.parametrize("seeds", [2, 3])
def test_reproduce_verdicts_need_three_seeds_and_outputs_go_under_runs(tmp_path, monkeypatch, fake_runs, seeds):
    monkeypatch.chdir(tmp_path)
    argv = ["reproduce", "hopper", "--seeds", str(seeds), "--total-steps", "40960", "--runs-dir", "runs/rr"]
    assert main(argv) == 0
    out = tmp_path / "runs" / "reproduce" / "hopper"
    assert not (tmp_path / "results").exists()
    for name in ["fig1_reward.png", "fig2_entropy.png", "fig3_entropy_bonus.png", "summary.csv", "REPORT.md"]:
        assert (out / name).stat().st_size > 0, name
    report = (out / "REPORT.md").read_text()
    assert f"Command: `proxrl {' '.join(argv)}`" in report and "Wall time of this invocation" in report
    if seeds < 3:
        assert "No verdicts: 2 seed(s) per method" in report and "more stably" not in report
    else:
        for claim in ["more stably", "higher reward", "explores more", "variance to infinity"]:
            assert claim in report
        assert "No verdicts" not in report


def test_reproduce_rejects_an_unknown_method_in_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["reproduce", "discrete", "--methods", "ppo", "pcppo"]) == 2
    err = capsys.readouterr().err
    assert "methods=['pcppo']" in err and "ppo-ent0.01" in err


def test_plot_groups_num_seeds_folders_and_bins_finely(tmp_path, capsys):
    rng = np.random.default_rng(0)
    for s in range(3):
        _write_metrics(tmp_path / "g" / f"seed{s}" / "metrics.csv", np.arange(1, 489) * 2048, rng)
    (tmp_path / "g" / "group.json").write_text("{}")
    for s in range(2):
        _write_metrics(tmp_path / f"b_seed{s}" / "metrics.csv", np.arange(1, 489) * 2048, rng)
    groups = group_runs([tmp_path / "g", tmp_path / "b_seed0", tmp_path / "b_seed1"])
    assert {k: len(v) for k, v in groups.items()} == {"g": 3, "b": 2}
    # the seed directories given one by one form the same group
    assert {k: len(v) for k, v in group_runs(sorted((tmp_path / "g").glob("seed*"))).items()} == {"g": 3}
    edges = _edges(groups, bins=100, bin_steps=None)
    assert 90 <= len(edges) - 1 <= 101 and edges[1] - edges[0] == math.ceil(488 * 2048 / 100)
    out = tmp_path / "p.png"
    assert main(["plot", str(tmp_path / "g"), str(tmp_path / "b_seed0"), "--per-seed", "--out", str(out)]) == 0
    assert out.stat().st_size > 0


def test_plot_short_runs_have_no_empty_bins(tmp_path):
    rng = np.random.default_rng(1)
    for s in range(2):
        _write_metrics(tmp_path / f"short_seed{s}" / "metrics.csv", np.array([512, 1024]), rng)
    groups = group_runs([tmp_path / "short_seed0", tmp_path / "short_seed1"])
    edges = _edges(groups, bins=100, bin_steps=None)
    from proxrl.plotting import curves

    c = curves(groups["short"], "episodic_return", edges)
    assert np.isfinite(c).any(axis=0).sum() == 2  # one bin per row, none left empty between them
    assert len(edges) - 1 <= 3
    plot_metric(groups, "episodic_return", tmp_path / "s.png", "r", "t")
    assert (tmp_path / "s.png").stat().st_size > 0


def test_progress_reports_current_steps_per_second_eta_and_plain_lines(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr("proxrl.progress.time.perf_counter", lambda: clock[0])
    buf = io.StringIO()
    p = Progress(10_000, True, stream=buf, tty=False, every_s=10.0, window=2)
    clock[0] = 5.0  # the first iteration holds the compilation
    p.update(1000, 10.0)
    for step in range(2000, 7000, 1000):  # then 1000 steps per second
        clock[0] += 1.0
        p.update(step, 20.0)
    assert p.sps == pytest.approx(1000.0)  # the current rate, not the cumulative 6000 / 9 s
    assert p.eta == pytest.approx(4.0)
    clock[0] += 10.0
    p.update(8000, 30.0)  # 10 s after the last line: a new one
    clock[0] += 1.0
    p.update(10_000, 40.0)  # the end: always a line
    lines = buf.getvalue().splitlines()
    assert len(lines) == 3, lines
    assert lines[0].startswith("train: 1,000/10,000 steps (10%)")
    assert lines[-1] == "train: 10,000/10,000 steps (100%) | 364 steps/s | return 40.0 | ETA 0s"
    assert format_duration(75) == "1m15s" and format_duration(4000) == "1h06m" and format_duration(math.nan) == "?"


def test_reproduce_takes_user_envs_kwargs_and_imports(tmp_path, monkeypatch):
    import proxrl.runsets.reproduce as rep

    (tmp_path / "repplug.py").write_text(
        "import gymnasium as gym\n"
        "gym.register('RepPendulum-v0', entry_point='gymnasium.envs.classic_control.pendulum:PendulumEnv',"
        " max_episode_steps=200)\n"
    )
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    seen = []

    def run_units(units, workers):
        seen.extend(units)
        for u in units:
            steps = np.arange(1, u.config.num_iterations + 1) * u.config.batch_size
            _write_metrics(u.run_dir / "metrics.csv", steps, np.random.default_rng(u.seed))

    monkeypatch.setattr(rep, "run_units", run_units)
    argv = ["reproduce", "hopper", "--seeds", "1", "--total-steps", "4096", "--env", "repplug:RepPendulum-v0"]
    argv += ["--env-kwargs", "g=9.81", "--import", "repplug", "--methods", "ppo", "pc-ppo"]
    assert main(argv) == 0
    assert {u.method for u in seen} == {"ppo", "pc-ppo"}
    assert all(u.config.env == "repplug:RepPendulum-v0" and u.config.env_kwargs == {"g": 9.81} for u in seen)
    assert all(u.config.imports == ("repplug",) for u in seen)


def test_make_run_installs_the_core_and_make_test_the_test_extras(tmp_path):
    import subprocess

    root = Path(__file__).parents[1]
    venv = f"VENV={tmp_path / 'v'}"
    run = subprocess.run(["make", "-n", "-C", str(root), "run", venv], capture_output=True, text=True, check=True)
    assert "pip install --progress-bar off -e ." in run.stdout and ".[" not in run.stdout
    assert "about 1.1 GB" in run.stdout and "minutes" in run.stdout
    test = subprocess.run(["make", "-n", "-C", str(root), "test", venv], capture_output=True, text=True, check=True)
    assert '-e ".[test]"' in test.stdout and "mkdocs build --strict" in test.stdout and "pytest" in test.stdout
    ci = (root / ".ci" / "run").read_text()
    assert ci.strip().splitlines()[-1] == "make test"
