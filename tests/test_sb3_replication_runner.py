"""experiments/sb3_replication.py's runner: committed runs adopted as finished, the rest run N at a time in
plan order (the training itself is tests/test_torch_sb3.py's; these runs are stand-ins)."""

import argparse
import importlib.util
import json
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "experiments" / "sb3_replication.py"


def _load():
    spec = importlib.util.spec_from_file_location("sb3_replication_runner", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_committed_runs_are_adopted_and_the_rest_run_two_at_a_time(tmp_path, monkeypatch):
    rep = _load()
    results, out = tmp_path / "results", tmp_path / "out"
    committed = rep.run_paths(results, "Hopper-v5", "ppo", 0)["csv"]
    committed.parent.mkdir(parents=True)
    committed.write_text("global_step\n2048\n")
    runs = rep.plan([0, 1], ["Hopper-v5"], ["ppo", "pc-ppo"])
    assert rep.adopt_finished(out, results, runs) == [("Hopper-v5", "ppo", 0)]
    assert rep.run_paths(out, "Hopper-v5", "ppo", 0)["csv"].read_text() == "global_step\n2048\n"
    assert rep.adopt_finished(out, results, runs) == []  # already finished: nothing copied twice

    log = tmp_path / "log"

    def fake_command(args, env_id, algo, seed):  # a stand-in run: logs its start and end, marks itself done
        done = rep.run_paths(out, env_id, algo, seed)["done"]
        code = (
            "import time, pathlib, sys; log = open(sys.argv[1], 'a'); log.write(f'start {sys.argv[2]}\\n'); "
            "log.flush(); time.sleep(0.5); log.write(f'end {sys.argv[2]}\\n'); "
            "pathlib.Path(sys.argv[3]).write_text('{}')"
        )
        return [sys.executable, "-c", code, str(log), f"{algo}{seed}", str(done)]

    monkeypatch.setattr(rep, "run_command", fake_command)
    args = argparse.Namespace(out=str(out), seeds=[0, 1], envs=["Hopper-v5"], algos=["ppo", "pc-ppo"])
    args.from_results, args.workers = str(results), 2
    rep.cmd_run(args)
    events = log.read_text().split("\n")[:-1]
    assert sorted(e.split()[1] for e in events if e.startswith("start")) == ["pc-ppo0", "pc-ppo1", "ppo1"]
    assert set(events[:2]) == {"start pc-ppo0", "start ppo1"}  # plan order, two at once
    assert all(rep.run_paths(out, *r)["done"].exists() for r in runs)
    assert json.loads(rep.run_paths(out, "Hopper-v5", "ppo", 0)["done"].read_text())["adopted_from"] == str(committed)


def test_a_failed_run_is_reported_after_the_others_finish(tmp_path, monkeypatch):
    rep = _load()
    monkeypatch.setattr(rep, "run_command", lambda args, e, a, s: [sys.executable, "-c", f"raise SystemExit({s})"])
    args = argparse.Namespace(out=str(tmp_path), seeds=[0, 3], envs=["Hopper-v5"], algos=["ppo"])
    args.from_results, args.workers = None, 2
    with pytest.raises(SystemExit, match=r"1 run\(s\) failed: \[\('Hopper-v5', 'ppo', 3\)\]"):
        rep.cmd_run(args)
