"""bench/run.py and bench/time_to_return.py: the peers' rows, the summary and the time-to-return report
(synthetic measurements; the benchmarks themselves are run by hand, never as timed tests)."""

import csv
import importlib.util
import json
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_run_has_sbx_and_cleanrl_rows_and_ratio_columns(tmp_path):
    run = _load("run")
    plan = dict(run.contenders(40960, 40960))
    for name in (run.SBX_NAME, run.SBX_TUNED, run.SBX_8, run.CLEANRL_NAME):
        assert name in plan and run.is_peer(name)
    assert "--tuned" in plan[run.SBX_TUNED] and plan[run.CLEANRL_NAME][1].endswith("cleanrl_ppo.py")
    assert not run.is_peer("proxrl PPO 8x256")
    names = ["sim 8 envs", run.SB3_NAME, run.SBX_TUNED, run.CLEANRL_NAME, "proxrl PPO 8x256"]
    sps = {"sim 8 envs": 14000.0, run.SB3_NAME: 1300.0, run.SBX_TUNED: 650.0, run.CLEANRL_NAME: 1000.0}
    sps["proxrl PPO 8x256"] = 9100.0
    rows = []
    for rd in (1, 2):
        for i, n in enumerate(names):
            rows.append(
                {"round": rd, "order": i, "contender": n, "ok": True, "returncode": 0, "started": "", "error": ""}
                | {"load1_before": 0.5, "sps": sps[n], "sps_cpu": sps[n], "cores_used": 1.0, "steps": 40960}
                | {"peak_rss_mib": 300.0, "proxrl_src": ""}
            )
    run.write_csv(tmp_path / "t.csv", rows)
    assert [r["sps"] for r in run.read_csv(tmp_path / "t.csv")] == [r["sps"] for r in rows]
    ctx = {
        "command": "bench/run.py",
        "started": "s",
        "finished": "f",
        "steps": 40960,
        "sim_steps": 40960,
        "machine": {"nproc": "2", "cpu": "x", "memory": "1 GiB", "kernel": "k", "python": "3"},
        "versions": {"sbx": "0.28.0", "cleanrl": "1.2.0"},
        "code": {"commit": "abc", "dirty": False, "hash": "h", "snapshot": True},
        "jax_cache": False,
    }
    run.write_md(tmp_path / "t.md", ctx, names, rows)
    text = (tmp_path / "t.md").read_text()
    header = next(line for line in text.splitlines() if line.startswith("| contender | steps/s"))
    assert "× SBX tuned" in header and "× CleanRL" in header and "× SB3 8x256" not in header  # no SB3 8x256 row
    proxrl_row = next(line for line in text.splitlines() if line.startswith("| proxrl PPO 8x256 |"))
    assert "7.00×" in proxrl_row and "14.00×" in proxrl_row and "9.10×" in proxrl_row  # x SB3, x SBX, x CleanRL
    assert len(proxrl_row.split("|")) == len(header.split("|"))
    assert "| sbx | 0.28.0 |" in text and "| cleanrl | 1.2.0 |" in text


def test_time_to_return_report_from_run_files(tmp_path):
    ttr = _load("time_to_return")
    out = tmp_path / "out"
    rec = ttr.Recorder(ttr.run_paths(out, "proxrl PPO", 0)[0], max_steps=10**6, max_wall=1e9, stop_at=2500.0)
    rec.episodes([100.0] * 9)
    assert not rec.row(2048)  # 9 episodes: no mean of 10 yet
    rec.episodes([3000.0] * 10)
    assert rec.row(4096) and rec.reason == "reached 2500"
    rec.close()
    rows = ttr.read_run(out, "proxrl PPO", 0)
    assert [r["steps"] for r in rows] == [2048, 4096] and rows[1]["mean_last10"] == 3000.0
    assert ttr.first_reach(rows, 1000.0)["steps"] == 4096
    info = {"started": "2026-12-18 04:00:00", "stopped": rec.reason, "wall_s": 5.0, "loadavg_before": [0.1] * 3}
    info |= {"loadavg_after": [0.2] * 3, "versions": {"proxrl": "0.1.0"}, "max_steps": 10**6, "max_wall": 900.0}
    ttr.run_paths(out, "proxrl PPO", 0)[1].write_text(json.dumps(info))
    # SB3's run of seed 0 is not finished (no .json): pending, and left out of the report
    with ttr.run_paths(out, "SB3 PPO", 0)[0].open("w") as fh:
        fh.write("wall_s,steps,episodes,mean_last10\n")
    assert ttr.pending(out, ["proxrl PPO", "SB3 PPO"], [0]) == [("SB3 PPO", 0)]
    md = tmp_path / "ttr.md"
    ttr.render(out, ["proxrl PPO", "SB3 PPO"], [0], md, "bench/time_to_return.py run")
    text = md.read_text()
    assert "| proxrl PPO | 1 |" in text and "| SB3 PPO | 0 | not run |" in text
    assert "Caps per run: 1,000,000 env steps or 900 s" in text
    assert "| 4,096 | 819 | – |" in text  # steps/s = 4,096 steps / 5 s; ran beside nothing
    assert md.with_suffix(".png").stat().st_size > 0
    with md.with_suffix(".csv").open() as fh:
        summary = list(csv.DictReader(fh))
    assert {(r["threshold"], r["steps"]) for r in summary} == {("1000", "4096"), ("2000", "4096"), ("2500", "4096")}


def test_time_to_return_names_the_runs_that_overlapped():
    ttr = _load("time_to_return")
    done = {
        ("SB3 PPO", 0): {"started": "2026-12-18 04:00:00", "wall_s": 100.0},
        ("SBX PPO", 0): {"started": "2026-12-18 04:01:00", "wall_s": 100.0},  # overlaps both
        ("SB3 PPO", 1): {"started": "2026-12-18 04:01:41", "wall_s": 100.0},  # starts as SB3 0 ends
    }
    spans = ttr.run_spans(done)
    assert spans[("SBX PPO", 0)][0] - spans[("SB3 PPO", 0)][0] == 60.0
    assert ttr.overlapping(spans, ("SB3 PPO", 0)) == [("SBX PPO", 0)]
    assert ttr.overlapping(spans, ("SBX PPO", 0)) == [("SB3 PPO", 0), ("SB3 PPO", 1)]
    assert ttr.overlapping(spans, ("SB3 PPO", 1)) == [("SBX PPO", 0)]
    assert ttr.method_style("proxrl PC-PPO") == ("#d62728", "-")  # the project's PC-PPO red
    assert ttr.method_style("proxrl PPO")[0] == "#1f77b4" and ttr.method_style("SB3 PPO")[1] == "--"


@pytest.mark.slow
def test_proxrl_runner_with_a_run_dir_times_the_loops_writes(tmp_path):
    """bench/proxrl_run.py --run-dir patches proxrl.loop's writers (it broke when the loop moved there)."""
    import subprocess

    root = BENCH.parent
    cmd = [sys.executable, str(BENCH / "proxrl_run.py"), "--env", "InvertedPendulum-v5", "--num-envs", "2"]
    cmd += ["--num-steps", "64", "--steps", "256", "--run-dir", "--checkpoint-every", "1"]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=root, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    record = json.loads(out.stdout.strip().splitlines()[-1])
    assert record["steps"] == 256 and record["logging_s"] > 0


def test_run_records_every_package_of_a_venv():
    import numpy

    run = _load("run")
    packages = run.installed_packages(Path(sys.executable))
    assert f"numpy=={numpy.__version__}" in packages and packages == sorted(packages)
    assert run.installed_packages(Path("/nonexistent/bin/python")) == []


def test_time_to_return_run_keeps_every_finished_method_in_the_report(tmp_path):
    """``run --methods 'SB3 PPO'`` rewrites the report: the proxrl runs already in the folder stay in it."""
    ttr = _load("time_to_return")
    out = tmp_path / "out"
    for method, seed in [("proxrl PPO", 3), ("proxrl PC-PPO", 0), ("SBX PPO", 7)]:
        csv_path, done = ttr.run_paths(out, method, seed)
        csv_path.parent.mkdir(parents=True, exist_ok=True)
        done.write_text("{}")
    ttr.run_paths(out, "SB3 PPO", 9)[0].write_text("")  # unfinished: no .json, so seed 9 is not added
    methods, seeds = ttr.campaign(out, ["SB3 PPO"], [0, 1])
    assert methods == ["proxrl PPO", "proxrl PC-PPO", "SB3 PPO", "SBX PPO"]
    assert seeds == [0, 1, 3, 7]


def test_peer_venvs_get_pyprojects_mujoco_pin():
    """Every contender steps the same simulator: bench/_venv.sh installs the MuJoCo that pyproject.toml allows."""
    import re
    import tomllib

    root = Path(__file__).resolve().parents[1]
    deps = tomllib.loads((root / "pyproject.toml").read_text())["project"]["dependencies"]
    (pin,) = [d for d in deps if re.match(r"mujoco\b", d)]
    import subprocess
    import sys

    script = root / "bench" / "_venv.sh"
    out = subprocess.run(
        ["bash", "-c", f'source "{script}" && printf %s "$MUJOCO_PIN"'],
        env={"PATH": "/usr/bin:/bin", "PYTHON": sys.executable},
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout == pin
    assert '"$venv/bin/pip" install "$@" "$MUJOCO_PIN"' in script.read_text()


@pytest.mark.slow
def test_one_million_times_the_users_command(tmp_path):
    """bench/one_million.py runs ``proxrl train`` and reports its steps and times (here 2 iterations of PPO)."""
    import subprocess

    out = tmp_path / "one_million.md"
    old = "2026-12-21 13:00:02,c50ae5d,ppo,999424,107.1,100.3,10046,kept,1.57\n"
    out.with_suffix(".csv").write_text(",".join(_load("one_million").FIELDS) + "\n" + old)
    cmd = [sys.executable, str(BENCH / "one_million.py"), "--algos", "ppo", "--total-steps", "4096", "--out", str(out)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    rows = [[c.strip() for c in line.split("|")[1:-1]] for line in out.read_text().splitlines() if "| ppo |" in line]
    assert len(rows) == 2 and rows[0][3] == "999,424" and rows[1][3] == "4,096"  # the earlier run, then this one
    wall, loop = float(rows[1][4]), float(rows[1][5])
    assert 0 < loop < wall and rows[1][7] in ("kept", "relieved for a while (no core)") and rows[1][9] == "-"
    history = list(csv.DictReader(out.with_suffix(".csv").open()))
    assert len(history) == 2 and history[0]["started"] == "2026-12-21 13:00:02"  # the earlier run is kept
