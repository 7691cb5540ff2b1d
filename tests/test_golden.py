"""The trainer reproduces the golden runs recorded before the 0.2 refactor: a refactoring guard.

Each case (PPO, PC-PPO fast and exact, SGD and RMSprop, several constraints with every anchor and
magnitude, A2C, a Categorical policy, a state-dependent std with an entropy bonus, two seeds in one
process, resume) is rerun and compared with ``tests/golden/golden.json`` and ``tests/golden/params.npz``
(metrics added later may appear beside the recorded ones). Regenerate them only for a change meant to
alter the numbers: ``python -m tests.golden.cases --record`` (and say so in the CHANGELOG).

What is bit-identical, and where (issue 32):

* **On the machine that recorded them** (the same CPU model, vendor, instruction-set flags, ``XLA_FLAGS``
  and releases, ``golden.json["_recorded_on"]``): the parameters' bytes (SHA-256) and every metric's
  ``repr``. :func:`test_golden_run_is_bit_identical_on_the_recording_machine` checks that, and is skipped,
  saying why, on any other machine.
* **On any other x86-64 machine**: XLA compiles for the CPU it runs on, so the float bits differ. Pinning
  the instruction set does not make them portable: on the recording Intel Xeon (AVX-512),
  ``XLA_FLAGS=--xla_cpu_max_isa=AVX2`` reproduces the recorded ``ppo_hopper`` digest ``beb8c0ef...``,
  while an AMD EPYC with AVX2 gives ``9b8683e7...`` with or without the same cap; so the CPU, not only its
  instruction set, decides the bits, and a pinned ISA would still fail there. The cases are therefore
  compared within float32 rounding (:func:`test_golden_run_matches_within_float32_rounding`): the counts
  (steps, iterations, episodes) exactly, the parameters within :data:`PARAMS_ATOL` elementwise and the other
  metrics within ``METRIC_ATOL + METRIC_RTOL * |value|``. The bounds come from measurement: capping the
  recording machine at AVX and at SSE4.2 (which changes its bits, rollouts included) moved no parameter by
  more than 3.7e-6 and no metric by more than 6e-7 absolute (2.8e-8 relative on returns); the bounds are
  about 5x that. Each case runs 3 iterations of 8-24 optimizer steps in float32 (unit roundoff 6e-8);
  Adam's normalised step m/sqrt(v) turns a last-bit difference in a near-zero gradient into a difference
  of a small fraction of the learning rate (3e-4), which is where the 3.7e-6 comes from. A change of the
  learning rate by 1% moves the parameters by 4e-4 and fails this check; changes smaller than rounding
  (a decay of 0.9 against 0.91 moved them by 1.8e-6) are caught only by the bit-for-bit check, on the
  recording machine.
"""

import json
import math

import numpy as np
import pytest

from tests.golden.cases import GOLDEN, fingerprint, names, recorded_arrays, run

EXPECTED = json.loads(GOLDEN.read_text())
RECORDED_ON = EXPECTED.get("_recorded_on")

PARAMS_ATOL = 2e-5
"""Largest elementwise parameter difference allowed off the recording machine (measured: 3.7e-6)."""
METRIC_ATOL, METRIC_RTOL = 3e-6, 2e-5
"""A metric may differ by ``METRIC_ATOL + METRIC_RTOL * |value|`` off the recording machine (measured: 6e-7)."""
EXACT_METRICS = ("global_step", "iteration", "charts/episodes")
"""Counts, equal on every machine."""

_RUNS: dict[str, dict] = {}


def _run(name: str) -> dict:
    """One run per case per session, shared by the two tests below."""
    if name not in _RUNS:
        _RUNS[name] = run(name)
    return _RUNS[name]


def _same_machine() -> tuple[bool, str]:
    here = fingerprint()
    if here == RECORDED_ON:
        return True, ""
    diff = {
        f"{part}.{k}": (RECORDED_ON.get(part, {}).get(k), v)
        for part in ("machine", "versions")
        for k, v in here[part].items()
        if RECORDED_ON is None or RECORDED_ON.get(part, {}).get(k) != v
    }
    return False, f"not the recording machine (recorded, here): {diff}"


@pytest.mark.parametrize("name", names())
def test_golden_run_matches_within_float32_rounding(name):
    """Any x86-64 CPU: counts exact, parameters and metrics within the measured float32 rounding bounds."""
    got, want = _run(name), EXPECTED[name]
    for m, (g, w) in enumerate(zip(got["arrays"], recorded_arrays(name), strict=True)):
        assert len(g) == len(w), f"{name} member {m}: {len(g)} parameter arrays, recorded {len(w)}"
        for j, (a, b) in enumerate(zip(g, w, strict=True)):
            assert a.shape == b.shape and a.dtype == b.dtype, f"{name} member {m} leaf {j}: {a.shape} vs {b.shape}"
            worst = float(np.max(np.abs(a.astype(np.float64) - b))) if a.size else 0.0
            assert worst <= PARAMS_ATOL, f"{name} member {m} leaf {j}: parameters differ by {worst:.3g}"
    for seed, (g, w) in enumerate(zip(got["metrics"], want["metrics"], strict=True)):
        assert len(g) == len(w)
        for i, (gr, wr) in enumerate(zip(g, w, strict=True)):
            bad = {}
            for k, v in wr.items():
                a, b = float(gr[k]), float(v)
                if k in EXACT_METRICS:
                    ok = a == b
                else:
                    ok = (math.isnan(a) and math.isnan(b)) or abs(a - b) <= METRIC_ATOL + METRIC_RTOL * abs(b)
                if not ok:
                    bad[k] = (gr[k], v)
            assert not bad, f"{name} seed {seed} iteration {i + 1}: {bad}"


@pytest.mark.parametrize("name", names())
def test_golden_run_is_bit_identical_on_the_recording_machine(name):
    """The recording machine: the same parameter bytes and every recorded metric's repr."""
    same, why = _same_machine()
    if not same:
        pytest.skip(why)
    got, want = _run(name), EXPECTED[name]
    assert got["params"] == want["params"], f"{name}: parameters differ from the golden run"
    for seed, (g, w) in enumerate(zip(got["metrics"], want["metrics"], strict=True)):
        assert len(g) == len(w)
        for i, (gr, wr) in enumerate(zip(g, w, strict=True)):
            diff = {k: (gr.get(k), v) for k, v in wr.items() if gr.get(k) != v}
            assert not diff, f"{name} seed {seed} iteration {i + 1}: {diff}"


def test_resume_matches_straight_run():
    """Resume is exact, not a warm start: a run resumed from its checkpoint ends with the straight run's bytes."""
    assert EXPECTED["resume"]["params"][0] == EXPECTED["resume"]["params"][1]
    got = _run("resume")
    assert got["params"][0] == got["params"][1], "resumed run differs from the straight one on this machine"
