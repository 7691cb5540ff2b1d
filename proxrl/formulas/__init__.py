"""The proximity framework's formulas, written once for JAX and PyTorch, and their registry entries.

Statistics f, distances d, anchors theta~, magnitude rules k and the distributions they use are
written here against an array namespace (:mod:`proxrl.formulas.xp`) and registered in
:mod:`proxrl.registry`; :mod:`proxrl.proximity` (JAX) and :mod:`proxrl.torch` (PyTorch) are views of
them, and only what differs by nature stays per framework (the constraint's call of the policy at other
parameters, the exact update's solver). Importing this package imports no array library, and imports
every module in it, so a built-in extension is one file here (e.g. :mod:`proxrl.formulas.initial`).
"""

from __future__ import annotations

import importlib
import pkgutil

from proxrl.formulas import anchors, distances, distributions, magnitudes, outputs, statistics, xp

__all__ = ["anchors", "distances", "distributions", "magnitudes", "outputs", "statistics", "xp"]

for _m in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_m.name}")
