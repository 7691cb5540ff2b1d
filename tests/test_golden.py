"""The trainer reproduces the golden runs recorded before the 0.2 refactor, bit for bit.

Each case (PPO, PC-PPO fast and exact, SGD and RMSprop, several constraints with every anchor and
magnitude, A2C, a Categorical policy, a state-dependent std with an entropy bonus, two seeds in one
process, resume) must give the same parameter bytes and the same metric values as
``tests/golden/golden.json`` (metrics added later may appear beside them). Regenerate it only for a
change meant to alter the numbers:
``python -m tests.golden.cases --record`` (and say so in the CHANGELOG).
"""

import json

import pytest

from tests.golden.cases import GOLDEN, names, run

EXPECTED = json.loads(GOLDEN.read_text())


@pytest.mark.parametrize("name", names())
def test_golden_run_is_bit_identical(name):
    got = run(name)
    want = EXPECTED[name]
    assert got["params"] == want["params"], f"{name}: parameters differ from the golden run"
    for seed, (g, w) in enumerate(zip(got["metrics"], want["metrics"], strict=True)):
        assert len(g) == len(w)
        for i, (gr, wr) in enumerate(zip(g, w, strict=True)):
            # every recorded metric is reproduced; metrics added since (e.g. the exact update's residual) may appear
            diff = {k: (gr.get(k), v) for k, v in wr.items() if gr.get(k) != v}
            assert not diff, f"{name} seed {seed} iteration {i + 1}: {diff}"


def test_resume_matches_straight_run():
    assert EXPECTED["resume"]["params"][0] == EXPECTED["resume"]["params"][1]
