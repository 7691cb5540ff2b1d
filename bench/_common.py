"""Small helpers shared by the benchmark scripts (standard library only: also imported from the SB3 venv)."""

from __future__ import annotations

import json
import os
import resource
import sys
from typing import Any


def peak_rss_mib() -> float:
    """Peak resident set size of this process in MiB (Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def loadavg() -> tuple[float, float, float]:
    return os.getloadavg()


def emit(record: dict[str, Any]) -> None:
    """Print one JSON line (the last line of stdout is what bench/run.py reads)."""
    sys.stdout.write(json.dumps(record) + "\n")
    sys.stdout.flush()


def rates(steps: int, wall: float, cpu: float) -> dict[str, float]:
    """The throughput fields every contender reports: steps/s on the wall clock and per CPU-second."""
    return {
        "steps": steps,
        "wall_s": wall,
        "sps": steps / wall,
        "cpu_s": cpu,
        "sps_cpu": steps / cpu,
        "cores_used": cpu / wall,
    }
