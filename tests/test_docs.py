"""The worked example of docs/proximity.md runs and does what it says."""

import math
import re
from pathlib import Path

DOC = Path(__file__).parents[1] / "docs" / "proximity.md"


def test_worked_example_registers_and_trains_a_new_statistic():
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) == 1
    namespace: dict = {}
    exec(compile(blocks[0], str(DOC), "exec"), namespace)
    metrics = namespace["result"].metrics[-1]
    assert math.isfinite(metrics["proximity/action_norm/distance"])
    assert metrics["proximity/action_norm/k"] == 0.1 or abs(metrics["proximity/action_norm/k"] - 0.1) < 1e-6
    from proxrl.proximity import statistics

    assert "action_norm" in statistics.REGISTRY
