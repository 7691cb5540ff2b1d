"""Install sizes of proxrl's extras, measured in an installed environment: the bytes on disk of every file
(the RECORD of each distribution) in the dependency closure of ``proxrl`` and of ``proxrl[EXTRA]``, plus the
Python and pip of the virtual environment itself (what ``du -sh .venv`` of a fresh venv adds).

    .venv/bin/python bench/install_sizes.py core sb3 torch test
"""

from __future__ import annotations

import os
import re
import sys
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement


def _dist(name: str) -> metadata.Distribution | None:
    try:
        return metadata.distribution(name)
    except metadata.PackageNotFoundError:
        return None


def closure(name: str, extras: set[str]) -> set[str]:
    """Normalised names of ``name[extras]`` and everything it needs (markers evaluated here)."""
    seen: set[str] = set()
    todo = [(name, frozenset(extras))]
    while todo:
        n, ex = todo.pop()
        key = re.sub(r"[-_.]+", "-", n).lower()
        d = _dist(n)
        if d is None or (key in seen and not ex):
            continue
        seen.add(key)
        for spec in d.requires or []:
            r = Requirement(spec)
            envs = [{"extra": e} for e in ex] or [{"extra": ""}]
            if r.marker is None or any(r.marker.evaluate(e) for e in envs):
                todo.append((r.name, frozenset(r.extras)))
    return seen


def size(names: set[str]) -> int:
    total = 0
    for n in names:
        d = _dist(n)
        for f in d.files or [] if d else []:
            p = Path(d.locate_file(f))
            if p.is_file():
                total += p.stat().st_size
    return total


def base_venv() -> int:
    """Bytes of a fresh venv before any install (Python's links, pip)."""
    return size({"pip"}) + sum(p.stat().st_size for p in Path(sys.prefix, "bin").iterdir() if p.is_file())


def main(argv: list[str]) -> None:
    for what in argv or ["core", "sb3", "torch", "test"]:
        extras = set() if what == "core" else {what}
        names = closure("proxrl", extras)
        print(f"{what}: {len(names)} distributions, {(size(names) + base_venv()) / 1e9:.2f} GB", flush=True)
    os.environ.setdefault("PYTHONDONTWRITEBYTECODE", "1")


if __name__ == "__main__":
    main(sys.argv[1:])
