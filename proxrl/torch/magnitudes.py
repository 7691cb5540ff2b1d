"""Magnitudes k in PyTorch: ``init``/``update`` controllers with a small state holding the current ``k``.

The same controllers as :mod:`proxrl.proximity.magnitudes` (k is a float32 tensor, as there):

* :func:`constant`: k_n = k (the paper: k = 0.01);
* :func:`schedule`: k_n = fn(n) after n updates (any ``count -> k`` function);
* :func:`linear`: k_n = k_0 + (k_final - k_0) min(n / N, 1);
* :func:`exponential`: k_{n+1} = decay * k_n;
* :func:`adaptive`: k doubles when the mean distance exceeds 1.5 x target and halves below target / 1.5.

:func:`as_magnitude` turns a float, a callable or a :class:`Magnitude` into a controller.
``update(state, distance)`` receives the mean distance since the last update.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import torch

__all__ = [
    "Magnitude",
    "MagnitudeState",
    "as_magnitude",
    "constant",
    "schedule",
    "linear",
    "exponential",
    "adaptive",
]


class MagnitudeState(NamedTuple):
    """The current magnitude ``k`` (float32, 0-dim) and the number of updates so far (int32, 0-dim)."""

    k: torch.Tensor
    count: torch.Tensor


class Magnitude(NamedTuple):
    """A k controller: ``init() -> MagnitudeState``, ``update(state, distance) -> MagnitudeState``."""

    init: Callable[[], MagnitudeState]
    update: Callable[[MagnitudeState, Any], MagnitudeState]
    name: str = "custom"


def _f32(x: Any) -> torch.Tensor:
    return torch.as_tensor(x).detach().to(torch.float32).reshape(())


def _start(k0: float) -> Callable[[], MagnitudeState]:
    def init() -> MagnitudeState:
        return MagnitudeState(_f32(k0), torch.zeros((), dtype=torch.int32))

    return init


def _check_k(k: float, who: str) -> None:
    if not (isinstance(k, (int, float)) and 0.0 <= float(k) < float("inf")):
        raise ValueError(f"magnitudes.{who}: k={k!r} must be a finite number >= 0")


def constant(k: float) -> Magnitude:
    """k_n = k for every n."""
    _check_k(k, "constant")

    def update(state: MagnitudeState, distance: Any) -> MagnitudeState:
        del distance
        return state

    return Magnitude(_start(k), update, "constant")


def schedule(fn: Callable[[torch.Tensor], Any]) -> Magnitude:
    """k_n = fn(n) after n updates (``fn``: any ``count -> k`` function of an int32 tensor)."""

    def init() -> MagnitudeState:
        count = torch.zeros((), dtype=torch.int32)
        return MagnitudeState(_f32(fn(count)), count)

    def update(state: MagnitudeState, distance: Any) -> MagnitudeState:
        del distance
        count = state.count + 1
        return MagnitudeState(_f32(fn(count)), count)

    return Magnitude(init, update, "schedule")


def linear(k0: float, k_final: float, num_updates: int) -> Magnitude:
    """k_n = k_0 + (k_final - k_0) * min(n / num_updates, 1)."""
    _check_k(k0, "linear")
    _check_k(k_final, "linear")

    def update(state: MagnitudeState, distance: Any) -> MagnitudeState:
        del distance
        count = state.count + 1
        frac = torch.clamp(count.to(torch.float32) / num_updates, max=1.0)
        return MagnitudeState(_f32(k0 + (k_final - k0) * frac), count)

    return Magnitude(_start(k0), update, "linear")


def exponential(k0: float, decay: float) -> Magnitude:
    """k_{n+1} = decay * k_n."""
    _check_k(k0, "exponential")

    def update(state: MagnitudeState, distance: Any) -> MagnitudeState:
        del distance
        return MagnitudeState(state.k * decay, state.count + 1)

    return Magnitude(_start(k0), update, "exponential")


def adaptive(k0: float, target: float) -> Magnitude:
    """k_{n+1} = 2 k_n if distance > 1.5 target, k_n / 2 if distance < target / 1.5, else k_n."""
    _check_k(k0, "adaptive")
    if not target > 0:
        raise ValueError(f"magnitudes.adaptive: target={target!r} must be > 0")

    def update(state: MagnitudeState, distance: Any) -> MagnitudeState:
        d = float(distance)
        k = state.k
        k = k * 2.0 if d > 1.5 * target else (k * 0.5 if d < target / 1.5 else k)
        return MagnitudeState(k, state.count + 1)

    return Magnitude(_start(k0), update, "adaptive")


def as_magnitude(k: float | Callable[[torch.Tensor], Any] | Magnitude) -> Magnitude:
    """A float is :func:`constant`, a callable :func:`schedule`, a :class:`Magnitude` itself."""
    if isinstance(k, Magnitude):
        return k
    if isinstance(k, (int, float)) and not isinstance(k, bool):
        return constant(float(k))
    if callable(k):
        return schedule(k)
    raise TypeError(f"k={k!r}: pass a float, a schedule (count -> k) or a proxrl.torch.magnitudes.Magnitude")
