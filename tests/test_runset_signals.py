"""Run sets stop cleanly (issue 34): `proxrl sweep` / `proxrl reproduce` under SIGINT and SIGTERM, as a user sends
them (a terminal's Ctrl-C to the process group, `kill PID` to the command). The CI-sized part of
bench/runset_signals.py: one sweep stopped at a random moment of its first trial and rerun, one reproduction
stopped twice."""

from __future__ import annotations

import csv
import importlib.util
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINE = re.compile(r"^interrupted: (\d+) of (\d+) trials done, (\d+) checkpointed; rerun the same command to resume$")
SPEC = """seeds = [0, 1]
[base]
env = "CartPole-v1"
algo = "ppo"
total_steps = 384
num_envs = 2
checkpoint_every = 1
"ppo.num_steps" = 32
"ppo.num_minibatches" = 2
"ppo.num_epochs" = 1
"""


def _bench():
    spec = importlib.util.spec_from_file_location("bench_runset_signals", ROOT / "bench" / "runset_signals.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _start(*argv: str, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ) | {"PYTHONPATH": str(ROOT)}
    env.pop("PROXRL_DEBUG", None)
    return subprocess.Popen(
        [sys.executable, "-m", "proxrl.cli", *argv],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # as a terminal starts it: a process group of its own
    )


def _rows(d: Path) -> list[dict[str, str]]:
    if not (d / "metrics.csv").exists():
        return []
    with open(d / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _wait_for_rows(d: Path, proc: subprocess.Popen, n: int = 1, timeout: float = 240) -> None:
    deadline = time.monotonic() + timeout
    while len(_rows(d)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no metrics row in time"
        time.sleep(0.05)


@pytest.mark.slow
def test_ctrl_c_on_a_sweep_launches_nothing_more_says_what_is_kept_and_a_rerun_finishes(tmp_path):
    bench = _bench()
    (tmp_path / "spec.toml").write_text(SPEC)
    argv = ("sweep", "spec.toml", "--out", "out", "--workers", "1")
    from proxrl.runsets.sweep import load_spec, sweep_units

    units = sweep_units(load_spec(tmp_path / "spec.toml"), tmp_path / "out")
    first, second = (Path(u.config.run_dir) for u, _ in units)
    p = _start(*argv, cwd=tmp_path)
    _wait_for_rows(first, p)
    time.sleep(random.uniform(0.0, 0.5))
    os.killpg(p.pid, signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in out + err, err
    m = LINE.match(out.strip().splitlines()[-1])
    assert m, out
    done = sum(bench.newest_checkpoint(d) >= 6 for d in (first, second))
    kept = sum(0 < bench.newest_checkpoint(d) < 6 for d in (first, second))
    assert (int(m[1]), int(m[2]), int(m[3])) == (done, 2, kept), out
    assert bench.newest_checkpoint(first) == len(_rows(first)) > 0  # the running trial checkpointed its last row
    if done == 0:
        assert not second.exists(), "a trial was launched after the signal"
    assert "SIGINT: launching no more runs" in err

    q = _start(*argv, cwd=tmp_path)
    out, err = q.communicate(timeout=300)
    assert q.returncode == 0, err
    for d in (first, second):
        assert [r["iteration"] for r in _rows(d)] == [str(i) for i in range(1, 7)]


def test_a_second_sigterm_stops_a_reproduction_at_once_with_the_same_line(tmp_path):
    argv = ("reproduce", "discrete", "--seeds", "1", "--methods", "ppo", "--env", "CartPole-v1")
    argv += ("--total-steps", "512000", "--workers", "1", "--out", "report", "--runs-dir", "runs")
    p = _start(*argv, cwd=tmp_path)
    run = tmp_path / "runs" / "ppo_seed0"
    _wait_for_rows(run, p)
    p.send_signal(signal.SIGTERM)  # kill PID: the command alone, which passes it on
    time.sleep(0.3)
    t = time.monotonic()
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130 and time.monotonic() - t < 20, err
    assert "Traceback" not in out + err, err
    m = LINE.match(out.strip().splitlines()[-1])
    assert m and (int(m[1]), int(m[2])) == (0, 1), out
    assert int(m[3]) == (1 if any((run / "checkpoints").glob("ckpt_*.msgpack")) else 0), out
    assert "second SIGTERM: stopping the 1 running run(s) at once" in err
    assert not (tmp_path / "report").exists()
