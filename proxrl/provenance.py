"""Where a run's numbers came from: the CPU, its instruction set and XLA's flags.

XLA compiles for the CPU it runs on, so the float bits of a run can differ between CPU families (an AVX-512
machine and an AVX2 one, an Intel and an AMD one) even with the same releases. A run's ``config.json`` and
checkpoints record :func:`machine` beside the package versions, so a reader knows what "the same numbers"
can mean: bit for bit on the same CPU family and releases, the same statistics elsewhere
(docs/reliability.md, "Provenance"). This module is a leaf: it imports nothing of proxrl.
"""

from __future__ import annotations

import functools
import os
import platform

__all__ = ["ISA_FLAGS", "isa_level", "machine"]

ISA_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_vnni", "amx_tile")
"""The CPU flags (as /proc/cpuinfo names them) that decide which instructions XLA's CPU backend may use."""


@functools.cache
def _cpuinfo() -> dict[str, str]:
    """The first processor's fields of /proc/cpuinfo ({} where there is none, e.g. macOS)."""
    out: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if not line.strip():
                    if out:
                        break
                    continue
                key, sep, value = line.partition(":")
                if sep:
                    out.setdefault(key.strip(), value.strip())
    except OSError:
        return {}
    return out


def isa_level(flags: set[str] | frozenset[str]) -> str:
    """The highest x86 vector instruction set among ``flags``: ``avx512``, ``avx2``, ``avx``, ``sse4_2``, else
    ``other``."""
    for level, flag in (("avx512", "avx512f"), ("avx2", "avx2"), ("avx", "avx"), ("sse4_2", "sse4_2")):
        if flag in flags:
            return level
    return "other"


def machine() -> dict[str, str]:
    """The CPU that produced a run's numbers: ``arch``, ``cpu`` (model name), ``vendor``, ``isa`` (the highest
    vector instruction set, :func:`isa_level`), ``flags`` (those of :data:`ISA_FLAGS` present) and
    ``xla_flags`` (the ``XLA_FLAGS`` environment variable, e.g. ``--xla_cpu_max_isa=AVX2``, which caps the
    instruction set XLA uses)."""
    info = _cpuinfo()
    flags = frozenset(info.get("flags", "").split())
    return {
        "arch": platform.machine(),
        "cpu": info.get("model name") or platform.processor() or "unknown",
        "vendor": info.get("vendor_id", "unknown"),
        "isa": isa_level(flags) if flags else "unknown",
        "flags": " ".join(f for f in ISA_FLAGS if f in flags),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
