"""The records of a registered statistic and distance (kept for code that imported them from here).

The registries themselves are :mod:`proxrl.registry`'s, one per extension kind, serving JAX and PyTorch
alike; the formulas are written once in :mod:`proxrl.formulas`. This module imports no array library.
"""

from proxrl.formulas.distances import Distance
from proxrl.formulas.statistics import Kind, Statistic

__all__ = ["Distance", "Kind", "Statistic"]
