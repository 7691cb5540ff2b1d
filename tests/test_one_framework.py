"""Each formula is written once (issue 33): proxrl.proximity (JAX) and proxrl.torch (PyTorch) define no
statistic, distance, distribution, anchor or magnitude rule of their own; they re-export those of
proxrl.formulas, which one registry (proxrl.registry) serves to both frameworks."""

from __future__ import annotations

import ast
import inspect
import subprocess
import sys
from pathlib import Path

import pytest

import proxrl.proximity as px
from proxrl.registry import registry

torch = pytest.importorskip("torch")
import proxrl.torch as pxt  # noqa: E402

ROOT = Path(__file__).parents[1] / "proxrl"

# the per-framework views, and the only functions they may define: adapters, no formula
VIEWS = {
    "proximity/statistics.py": set(),
    "proximity/distances.py": set(),
    "proximity/anchors.py": set(),
    "proximity/magnitudes.py": {"as_magnitude"},  # binds the one rule to JAX arrays
    "proximity/outputs.py": set(),
    "distributions.py": {"gaussian_sample"},  # JAX's random keys: different by nature
    "torch/statistics.py": set(),
    "torch/distances.py": set(),
    "torch/anchors.py": set(),
    "torch/magnitudes.py": {"as_magnitude"},  # binds the one rule to tensors
    "torch/outputs.py": set(),
    "torch/distributions.py": set(),
}


@pytest.mark.parametrize("path", sorted(VIEWS))
def test_the_framework_modules_define_no_formula_of_their_own(path):
    tree = ast.parse((ROOT / path).read_text())
    defined = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.ClassDef)}
    defined |= {"<lambda>" for n in ast.walk(tree) if isinstance(n, ast.Lambda)}
    defined -= {"__getattr__"}  # a module's view of the entries registered later
    assert defined <= VIEWS[path], f"{path} defines {sorted(defined - VIEWS[path])}: write it in proxrl/formulas"


def test_one_registry_serves_both_frameworks_with_the_same_functions():
    for name in registry("statistic"):
        assert pxt.statistics.REGISTRY[name] == px.statistics.REGISTRY[name]
    for name in ("entropy", "mean_action", "log_std", "std", "distribution", "value", "value_variance"):
        assert getattr(pxt.statistics, name) is getattr(px.statistics, name)
    for name in ("squared", "absolute", "huber", "inverse_huber", "kl"):
        assert getattr(pxt.distances, name) is getattr(px.distances, name)
        assert pxt.distances.REGISTRY[name] == px.distances.REGISTRY[name]
    for name in ("ema", "previous", "ema_statistic", "initial"):
        assert getattr(pxt.anchors, name) is getattr(px.anchors, name)
        assert name in registry("anchor")
    for name in ("constant", "linear", "exponential", "adaptive", "schedule"):
        assert inspect.unwrap(getattr(pxt.magnitudes, name)) is inspect.unwrap(getattr(px.magnitudes, name))
    assert {"constant", "linear", "exponential", "adaptive"} <= set(registry("magnitude"))
    assert pxt.PolicyOutput is px.PolicyOutput
    from proxrl import distributions as jd
    from proxrl.torch import distributions as td

    for name in td.__all__:
        assert getattr(td, name) is getattr(jd, name)


def test_the_two_apis_name_the_exact_update_alike():
    assert callable(px.exact) and callable(pxt.exact)
    assert not inspect.ismodule(px.exact) and not inspect.ismodule(pxt.exact)
    for name in ("ExactInfo", "effective_step_size", "proximal_map"):
        assert hasattr(px, name) and hasattr(pxt, name)
    w = torch.nn.Parameter(torch.tensor([1.0, -2.0]))
    opt = pxt.exact(torch.optim.SGD([w], lr=0.1))
    (w**2).sum().backward()
    info = opt.step(lambda: 0.0 * (w**2).sum())  # no penalty: the optimizer's own step
    assert torch.allclose(w.detach(), torch.tensor([0.8, -1.6])) and info.residual < 1e-6


def test_the_formulas_import_no_array_library():
    code = "import sys, proxrl.formulas, proxrl.registry; print('jax' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
