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


def test_custom_network_example_of_docs_extending_trains():
    doc = Path(__file__).parents[1] / "docs" / "extending.md"
    (block,) = [b for b in re.findall(r"```python\n(.*?)```", doc.read_text(), flags=re.S) if "register_network" in b]
    namespace: dict = {}
    exec(compile(block, str(doc), "exec"), namespace)
    result = namespace["result"]
    assert "LayerNorm_0" in result.params["actor"]["params"]["NormedMLP_0"]
    assert math.isfinite(result.metrics[-1]["losses/total"])
    assert "charts/log_std" in result.metrics[-1]  # the log-std parameter is where proxrl reads it
    from proxrl.nets import NETWORKS

    assert "normed" in NETWORKS


def test_plugin_example_of_docs_extending_works_in_both_frameworks_and_trains():
    """docs/extending.md's anchor, magnitude and distance with parameters: one registration, used by
    proxrl.proximity, proxrl.torch and the trainer (issue 33)."""
    doc = Path(__file__).parents[1] / "docs" / "extending.md"
    (block,) = [b for b in re.findall(r"```python\n(.*?)```", doc.read_text(), flags=re.S) if '"halfway"' in b]
    namespace: dict = {}
    exec(compile(block, str(doc), "exec"), namespace)
    ks = [m["proximity/log_std/k"] for m in namespace["result"].metrics]
    assert all(abs(k - 0.05 * 1.5**i) < 1e-6 * 1.5**i for i, k in enumerate(ks)) and len(ks) == 2
    assert namespace["jax_constraint"].anchor.name == namespace["torch_constraint"].anchor.name == "halfway"
    assert namespace["torch_constraint"].magnitude.init().k.dtype.__str__() == "torch.float32"
