"""Distances d(a, b) between the anchor's statistic ``a = f(theta~)`` and the current ``b = f(theta)``: the
registered ones of :mod:`proxrl.formulas.distances` (written once for JAX and PyTorch; the same functions
as :mod:`proxrl.proximity.distances`).

``get(name, **params)`` is the distance with its parameters bound (``get("huber", delta=2.0)``);
:func:`register` adds one to ``proxrl.registry.registry("distance")``.
"""

from proxrl.formulas.distances import (
    REGISTRY,
    Distance,
    HuberParams,
    absolute,
    check_shapes,
    get,
    huber,
    inverse_huber,
    kl,
    register,
    squared,
)

__all__ = [
    "Distance",
    "HuberParams",
    "REGISTRY",
    "register",
    "get",
    "check_shapes",
    "squared",
    "absolute",
    "huber",
    "inverse_huber",
    "kl",
]


def __getattr__(name: str):  # a distance registered later (a built-in file, a plugin): px.distances.<name>
    if name in REGISTRY:
        return REGISTRY[name].fn
    raise AttributeError(name)
