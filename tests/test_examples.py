"""The examples in examples/ run as documented (docs/use-in-your-loop.md): each in a fresh process."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(name: str, *args: str) -> dict:
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True, timeout=600, check=False
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_purejaxrl_pc_ppo_fast_learns_and_moves_its_anchor():
    s = _run("purejaxrl_pc_ppo.py", "--iterations", "40")
    assert s["last_return_per_step"] > s["first_return_per_step"] + 1.0  # Pendulum: about -6 -> -2
    assert s["first_penalty"] > 0 and s["last_penalty"] > 0
    assert s["last_anchor_entropy"] < s["first_anchor_entropy"] - 0.1  # the EMA anchor follows the entropy down
    assert abs(s["last_entropy"] - s["last_anchor_entropy"]) < 0.1


@pytest.mark.slow
@pytest.mark.parametrize("update", ["none", "exact"])
def test_purejaxrl_pc_ppo_plain_and_exact(update):
    s = _run("purejaxrl_pc_ppo.py", "--iterations", "6", "--num-steps", "64", "--update", update, "--k", "0.1")
    if update == "none":
        assert s["first_penalty"] == 0 and s["last_penalty"] == 0
    else:
        assert s["last_penalty"] > 0 and s["last_anchor_entropy"] != s["first_anchor_entropy"]


@pytest.mark.slow
def test_custom_statistic_holds_the_statistic_and_reaches_the_trainer():
    s = _run("custom_statistic.py")
    assert s["free"] > 10 * s["constrained_k10"]  # the constraint holds f near its anchor
    assert set(s["trainer"]) == {"statistic", "anchor", "distance", "penalty", "k"}
    assert s["trainer"]["k"] == 1.0 and s["trainer"]["statistic"] > 0
