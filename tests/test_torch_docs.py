"""The Python blocks of docs/pytorch.md run as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

DOC = Path(__file__).parents[1] / "docs" / "pytorch.md"
BLOCKS = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_doc_has_the_sb3_and_the_bare_example():
    assert len(BLOCKS) == 2


@pytest.mark.parametrize("i", range(len(BLOCKS)), ids=["sb3", "bare"])
def test_doc_block_runs(i, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(BLOCKS[i], str(DOC), "exec"), ns)
    if i == 0:
        assert "proximity/entropy/k" in ns["model"].logger.name_to_value
    else:
        assert set(ns["con"].metrics(ns["aux"])) >= {"proximity/entropy/penalty", "proximity/log_std/k"}
