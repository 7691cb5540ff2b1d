"""The CI-sized part of bench/command_fuzz.py (issue 34): every case of every subcommand but train's (whose bad
values bench/reliability.py's fuzz runs in tests/test_reliability_bench.py): 0 tracebacks, 0 hangs, 0 silent
acceptances, every refusal with a message and every valid case valid."""

import importlib.util
from pathlib import Path

BENCH = Path(__file__).resolve().parent.parent / "bench" / "command_fuzz.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_command_fuzz", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_subcommand_under_bad_input_gives_no_traceback_hang_or_silent_acceptance(tmp_path, monkeypatch):
    bench = _bench()
    monkeypatch.chdir(tmp_path)
    records = bench.fuzz(tmp_path / "work", timeout=60, train_cases=False)
    bad = [(r["argv"], r["outcome"], r["traceback"] or r["message"]) for r in records]
    bad = [b for b in bad if b[1] not in ("refused", "valid")]
    assert bad == []
    assert {r["subcommand"] for r in records} >= {"resume", "eval", "plot", "sweep", "reproduce", "summarize"}
    assert len(records) >= 150 and sum(r["subcommand"] == "train" for r in records) >= 8
    assert sum(r["outcome"] == "valid" for r in records) >= 8
    assert not (tmp_path / "runs").exists()
