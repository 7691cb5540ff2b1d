"""The built wheel installs and runs without the source tree (issue #17), with complete metadata.

The wheel is built (python -m build, isolated as pip would) and installed with --no-deps into a fresh
venv whose only other packages are this environment's dependencies, reached through a .pth file (so
that no 1 GB download is needed, and the editable proxrl of this environment is not visible). Then,
from a folder outside the source tree: ``proxrl --help``, a tiny ``proxrl train`` and ``pip check``
(every dependency the wheel declares is satisfied).
"""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]


@pytest.mark.slow
def test_wheel_installs_in_a_fresh_venv_and_trains(tmp_path):
    pytest.importorskip("build", reason="pip install build (part of .[test])")
    dist = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "build", "--wheel", "--outdir", str(dist), str(ROOT)],
        check=True,
        capture_output=True,
        text=True,
    )
    (wheel,) = dist.glob("proxrl-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    purelib = subprocess.run(
        [py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], capture_output=True, text=True
    ).stdout.strip()
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"], *site.getsitepackages()}
    (Path(purelib) / "deps.pth").write_text("\n".join(sorted(deps)) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    run = lambda *a: subprocess.run(list(a), cwd=tmp_path, env=env, capture_output=True, text=True)  # noqa: E731
    p = run(str(py), "-m", "pip", "install", "--no-deps", "--no-index", str(wheel))
    assert p.returncode == 0, p.stderr
    p = run(str(py), "-c", "import proxrl, json; print(json.dumps(proxrl.__file__))")
    assert str(venv) in json.loads(p.stdout), p.stdout + p.stderr  # the wheel's copy, not the source tree
    p = run(str(venv / "bin" / "proxrl"), "--help")
    assert p.returncode == 0 and "train" in p.stdout and "reproduce" in p.stdout, p.stderr
    tiny = ["--env", "CartPole-v1", "--algo", "ppo", "--total-steps", "256", "--num-envs", "2"]
    tiny += ["--ppo.num-steps", "64", "--ppo.num-minibatches", "4", "--ppo.num-epochs", "1"]
    p = run(str(venv / "bin" / "proxrl"), "train", *tiny)
    assert p.returncode == 0 and "run saved in runs/ppo-CartPole-v1-s0-" in p.stdout, p.stderr
    p = run(str(py), "-m", "pip", "check")  # only proxrl's own requirements: the shared site may hold others
    assert not [line for line in p.stdout.splitlines() if line.startswith("proxrl ")], p.stdout + p.stderr
    code = (
        "import importlib.metadata as m, json; d = m.metadata('proxrl');"
        "print(json.dumps({k: d.get_all(k) for k in ('Name', 'Version', 'Summary', 'License-Expression',"
        " 'Requires-Python', 'Classifier', 'Provides-Extra', 'Requires-Dist', 'Author')}))"
    )
    meta = json.loads(run(str(py), "-c", code).stdout)
    assert meta["Name"] == ["proxrl"] and meta["License-Expression"] == ["MIT"] and meta["Summary"]
    assert meta["Requires-Python"] == [">=3.11"] and meta["Classifier"] and meta["Author"]
    assert {"wandb", "tensorboard", "video", "docs", "ray", "envpool", "test"} <= set(meta["Provides-Extra"])
