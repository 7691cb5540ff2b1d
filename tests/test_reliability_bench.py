"""The CI-sized part of bench/reliability.py: the CLI fuzz in full (the trials are in test_reliability/test_resume)."""

import importlib.util
from pathlib import Path

BENCH = Path(__file__).resolve().parent.parent / "bench" / "reliability.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_reliability", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_cli_fuzz_of_invalid_values_gives_no_traceback_and_no_silent_acceptance(tmp_path):
    bench = _bench()
    got = bench.cli_fuzz(tmp_path)
    assert len(got) >= 60
    assert [t["argv"] for t in got if t["traceback"]] == []
    assert [t["argv"] for t in got if t["silently_accepted"]] == []
    assert [t["argv"] for t in got if not t["message"]] == []
    assert all(t["exit"] == 2 for t in got)
    assert "CLI fuzz: " in bench.summarize({"fuzz": got})
