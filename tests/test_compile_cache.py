"""The persistent compilation cache covers every compile: a second identical run compiles nothing (issue 36)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

_RUN = """
import json
from jax import monitoring

counts = {"requests": 0, "hits": 0}


def on_event(name, **kwargs):
    if name == "/jax/compilation_cache/compile_requests_use_cache":
        counts["requests"] += 1
    elif name == "/jax/compilation_cache/cache_hits":
        counts["hits"] += 1


monitoring.register_event_listener(on_event)
from proxrl import PPOConfig, TrainConfig, train

ppo = PPOConfig(num_steps=64, num_minibatches=2, num_epochs=1)
train(TrainConfig(env="CartPole-v1", algo="pc-ppo", total_steps=256, num_envs=2, ppo=ppo, progress=False,
                  tensorboard=False))
print(json.dumps(counts))
"""


def _run(cache: Path) -> dict[str, int]:
    env = {**os.environ, "PROXRL_JAX_CACHE": str(cache)}
    root = Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(root), env.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", _RUN], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_second_identical_run_compiles_nothing(tmp_path):
    """The first process compiles and fills the cache; the second takes every executable from it."""
    first = _run(tmp_path / "cache")
    # the learner's initial state, the policy call, the update and a few key and noise ops (8 since the initial
    # state is one program, issue 36; some 60 before)
    assert first["requests"] >= 4 and first["hits"] == 0, first
    second = _run(tmp_path / "cache")
    assert second["requests"] == first["requests"] and second["hits"] == second["requests"], (first, second)


def test_default_cache_folder_is_per_cpu_kind(monkeypatch, tmp_path):
    """JAX's cache key does not hold the CPU, so the default folder does: another CPU kind gets another one."""
    import proxrl.provenance as prov
    from proxrl._jax_setup import default_cache_dir

    monkeypatch.setenv("HOME", str(tmp_path))
    here = default_cache_dir()
    assert here.parent == tmp_path / ".cache" / "proxrl" / "jax"
    # a CPU kind this machine cannot be (a made-up vendor and model), whatever CPU the test runs on
    m = prov.machine()
    other = dict(m, cpu=f"{m['cpu']} (another kind)", flags="sse4_2 avx", isa="avx", vendor="OtherVendor")
    monkeypatch.setattr(prov, "machine", lambda: other)
    assert default_cache_dir().name.startswith("OtherVendor-avx-") and default_cache_dir() != here


_LAPACK = """
import sys
import numpy as np
from proxrl._jax_setup import configure_jax, init_lapack

configure_jax()
init_lapack()
assert "scipy.linalg" not in sys.modules, "init_lapack imported all of scipy.linalg"
import jax
import jax.numpy as jnp

a = np.array([[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]], np.float32)
q, r = jnp.linalg.qr(jnp.asarray(a))  # LAPACK geqrf/orgqr through the pointers init_lapack gave jaxlib
np.testing.assert_allclose(np.asarray(q @ r), a, atol=1e-5)
np.testing.assert_allclose(np.sort(np.asarray(jnp.linalg.eigvalsh(a))), np.linalg.eigvalsh(a), rtol=1e-5)
np.testing.assert_allclose(np.asarray(jnp.linalg.solve(a, jnp.ones(3))), np.linalg.solve(a, np.ones(3)), rtol=1e-5)
import flax.linen as nn

w = nn.initializers.orthogonal()(jax.random.key(0), (6, 6))
np.testing.assert_allclose(np.asarray(w @ w.T), np.eye(6), atol=1e-5)
assert "scipy.linalg" not in sys.modules, "JAX's LAPACK calls imported scipy.linalg"
import scipy.linalg  # the full, ordinary module afterwards
import scipy.linalg.cython_lapack

np.testing.assert_allclose(scipy.linalg.qr(a)[1], np.linalg.qr(a)[1], rtol=1e-5)
assert hasattr(scipy.linalg.cython_lapack, "__pyx_capi__")
print("ok")
"""


def test_lapack_kernels_without_the_import_of_scipy_linalg():
    """proxrl._jax_setup.init_lapack (issue 36): JAX's CPU QR, eigh and solve are right, and the orthogonal
    initialisation orthogonal, with only SciPy's two LAPACK extension modules loaded; a later
    ``import scipy.linalg`` is the full module."""
    out = subprocess.run([sys.executable, "-c", _LAPACK], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-3000:]
