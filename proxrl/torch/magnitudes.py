"""Magnitudes k: the rules of :mod:`proxrl.formulas.magnitudes` (written once for JAX and PyTorch), their
state created as tensors.

:func:`as_magnitude` turns what a user passes as ``k`` into a controller: a float is :func:`constant`,
an ``optax.Schedule`` (any ``count -> k`` function) :func:`schedule`, a :class:`Magnitude` itself.
Built in: :func:`constant`, :func:`exponential`, :func:`linear` and :func:`adaptive`;
:func:`register` adds one to ``proxrl.registry.registry("magnitude")``.
"""

from __future__ import annotations

from typing import Any

from proxrl.formulas import magnitudes as _rules
from proxrl.formulas.magnitudes import Magnitude, MagnitudeState, bound, register
from proxrl.formulas.xp import torch_namespace

__all__ = [
    "Magnitude",
    "MagnitudeState",
    "as_magnitude",
    "constant",
    "schedule",
    "linear",
    "exponential",
    "adaptive",
    "register",
]

constant = bound(_rules.constant, torch_namespace)
schedule = bound(_rules.schedule, torch_namespace)
linear = bound(_rules.linear, torch_namespace)
exponential = bound(_rules.exponential, torch_namespace)
adaptive = bound(_rules.adaptive, torch_namespace)


def as_magnitude(k: Any) -> Magnitude:
    """A float is :func:`constant`, a callable :func:`schedule`, a :class:`Magnitude` itself (tensors)."""
    return _rules.as_magnitude(k, torch_namespace())
