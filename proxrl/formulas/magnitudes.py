"""Magnitudes k, written once for JAX and PyTorch: ``init``/``update`` controllers with a small state
holding the current ``k``.

Built in: :func:`constant` (the paper: k = 0.01), :func:`exponential` (k_{n+1} = k_decay * k_n),
:func:`linear` (k_n = k_0 + (k_final - k_0) min(n / N, 1), N the run's number of k-updates) and
:func:`adaptive` (k doubles when the mean distance exceeds 1.5 x target and halves below target / 1.5,
the KL-penalty PPO rule of Schulman et al. 2017); :func:`schedule` (k_n = fn(n)) for the Python API.
``update(state, distance)`` receives the mean distance since the last update (the penalty's
``ConstraintAux.distance``); when it is called is the caller's choice (proxrl's trainer: once per
iteration).

``init(xp)`` takes the array namespace to create the state in (:mod:`proxrl.formulas.xp`); a
framework's :func:`bind` fixes it, so that ``proxrl.proximity.magnitudes.constant(0.01).init()`` gives
JAX arrays and ``proxrl.torch.magnitudes.constant(0.01).init()`` tensors. ``update`` takes the namespace
of ``state.k``. :func:`register` adds a magnitude to ``proxrl.registry.registry("magnitude")``; its
builder may ask for build-time context by keyword (``num_updates``: the run's number of k-updates).
"""

from __future__ import annotations

import functools
import inspect
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

from proxrl.formulas.xp import Namespace, namespace
from proxrl.registry import registry

__all__ = [
    "AdaptiveParams",
    "ConstantParams",
    "ExponentialParams",
    "LinearParams",
    "Magnitude",
    "MagnitudeState",
    "adaptive",
    "as_magnitude",
    "bind",
    "constant",
    "exponential",
    "linear",
    "register",
    "schedule",
]


class MagnitudeState(NamedTuple):
    """The current magnitude ``k`` (float32, 0-dim) and the number of updates so far (int32, 0-dim)."""

    k: Any
    count: Any


class Magnitude(NamedTuple):
    """A k controller: ``init(xp) -> MagnitudeState`` (``init()`` once bound to a framework by
    :func:`bind`), ``update(state, distance) -> MagnitudeState``."""

    init: Callable[..., MagnitudeState]
    update: Callable[[MagnitudeState, Any], MagnitudeState]
    name: str = "custom"


@functools.cache
def _takes_namespace(init: Callable) -> bool:
    try:
        params = inspect.signature(init).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(
        p.default is inspect.Parameter.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) for p in params
    )


def bind(magnitude: Magnitude, xp: Namespace) -> Magnitude:
    """``magnitude`` with its ``init`` creating the state in ``xp`` (a magnitude whose ``init`` takes no
    argument, e.g. a user's ``Magnitude(lambda: ..., ...)``, is returned as it is)."""
    if not _takes_namespace(magnitude.init):
        return magnitude
    return magnitude._replace(init=functools.partial(magnitude.init, xp))


def register(name: str, *, params: type, **info: Any) -> Callable:
    """Decorator: register ``build(**params, [num_updates=...]) -> Magnitude`` as the magnitude ``name`` of
    ``registry("magnitude")``. ``info`` may hold ``zero_forever(params) -> bool`` (default: k == 0): when
    true the constraint is inactive and left out, so that k = 0 trains the plain algorithm bit for bit."""
    return registry("magnitude").register(name, params=params, **info)


def _start(k0: float) -> Callable[[Namespace], MagnitudeState]:
    def init(xp: Namespace) -> MagnitudeState:
        return MagnitudeState(xp.asarray(k0, xp.float32), xp.zeros((), xp.int32))

    return init


def _check_k(k: float, who: str) -> None:
    if not (isinstance(k, numbers.Real) and not isinstance(k, bool) and 0.0 <= float(k) < float("inf")):
        raise ValueError(f"magnitudes.{who}: k={k!r} must be a finite number >= 0")


@dataclass(frozen=True)
class ConstantParams:
    """k."""

    k: float = 0.01
    """The magnitude k, >= 0 (the paper: 0.01)."""


@register("constant", params=ConstantParams)
def constant(k: float) -> Magnitude:
    """k_n = k for every n."""
    _check_k(k, "constant")

    def update(state: MagnitudeState, distance: Any) -> MagnitudeState:
        del distance
        return state

    return Magnitude(_start(k), update, "constant")


def schedule(fn: Callable[[Any], Any]) -> Magnitude:
    """k_n = fn(n) after n updates (``fn``: an ``optax.Schedule`` or any ``count -> k`` function)."""

    def init(xp: Namespace) -> MagnitudeState:
        count = xp.zeros((), xp.int32)
        return MagnitudeState(xp.asarray(fn(count), xp.float32).reshape(()), count)

    def update(state: MagnitudeState, distance: Any) -> MagnitudeState:
        del distance
        xp = namespace(state.k)
        count = state.count + 1
        return MagnitudeState(xp.asarray(fn(count), state.k.dtype).reshape(()), count)

    return Magnitude(init, update, "schedule")


@dataclass(frozen=True)
class LinearParams:
    """k_0 and k_final of the linear schedule."""

    k: float = 0.01
    """The first k, >= 0."""
    k_final: float = 0.0
    """The last k (reached after the run's number of k-updates), >= 0."""


@register("linear", params=LinearParams, zero_forever=lambda p: p.k == 0 and p.k_final == 0)
def linear(k: float, k_final: float, num_updates: int) -> Magnitude:
    """k_n = k_0 + (k_final - k_0) * min(n / num_updates, 1) (``num_updates``: the run's number of k-updates)."""
    k0 = k
    _check_k(k0, "linear")
    _check_k(k_final, "linear")

    def update(state: MagnitudeState, distance: Any) -> MagnitudeState:
        del distance
        xp = namespace(state.k)
        count = state.count + 1
        frac = xp.minimum(xp.astype(count, xp.float32) / num_updates, 1.0)
        return MagnitudeState(xp.asarray(k0 + (k_final - k0) * frac, state.k.dtype), count)

    return Magnitude(_start(k0), update, "linear")


@dataclass(frozen=True)
class ExponentialParams:
    """k_0 and the per-update factor of the exponential schedule."""

    k: float = 0.01
    """The first k, >= 0."""
    k_decay: float = 0.999
    """The factor applied at every k-update, in [0, 1]."""


@register("exponential", params=ExponentialParams)
def exponential(k: float, k_decay: float) -> Magnitude:
    """k_{n+1} = k_decay * k_n."""
    _check_k(k, "exponential")

    def update(state: MagnitudeState, distance: Any) -> MagnitudeState:
        del distance
        return MagnitudeState(state.k * k_decay, state.count + 1)

    return Magnitude(_start(k), update, "exponential")


@dataclass(frozen=True)
class AdaptiveParams:
    """k_0 and the target distance of the adaptive rule."""

    k: float = 0.01
    """The first k, >= 0."""
    target: float = 0.01
    """The target distance, > 0 (k doubles above 1.5 x target, halves below target / 1.5)."""


@register("adaptive", params=AdaptiveParams)
def adaptive(k: float, target: float) -> Magnitude:
    """k_{n+1} = 2 k_n if distance > 1.5 target, k_n / 2 if distance < target / 1.5, else k_n."""
    _check_k(k, "adaptive")
    if not target > 0:
        raise ValueError(f"magnitudes.adaptive: target={target!r} must be > 0")

    def update(state: MagnitudeState, distance: Any) -> MagnitudeState:
        xp = namespace(state.k)
        k = state.k
        distance = xp.asarray(distance)
        up = distance > 1.5 * target
        down = distance < target / 1.5
        return MagnitudeState(xp.where(up, k * 2.0, xp.where(down, k * 0.5, k)), state.count + 1)

    return Magnitude(_start(k), update, "adaptive")


def as_magnitude(k: float | Callable[[Any], Any] | Magnitude, xp: Namespace) -> Magnitude:
    """A float is :func:`constant`, a callable :func:`schedule`, a :class:`Magnitude` itself; bound to ``xp``."""
    if isinstance(k, Magnitude):
        return bind(k, xp)
    if isinstance(k, numbers.Real) and not isinstance(k, bool):
        return bind(constant(float(k)), xp)
    if callable(k):
        return bind(schedule(k), xp)
    raise TypeError(f"k={k!r}: pass a float, a schedule (count -> k) or a Magnitude (proxrl.proximity.magnitudes)")


def bound(builder: Callable[..., Magnitude], xp: Callable[[], Namespace]) -> Callable[..., Magnitude]:
    """``builder`` whose magnitudes are bound to the namespace ``xp()`` (a framework's view of a rule)."""

    @functools.wraps(builder)
    def build(*args: Any, **kwargs: Any) -> Magnitude:
        return bind(builder(*args, **kwargs), xp())

    return build
