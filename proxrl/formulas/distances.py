"""Distances d(a, b) between the anchor's statistic ``a = f(theta~)`` and the current ``b = f(theta)``,
written once for JAX and PyTorch.

Pure functions of two arrays of the same shape (a ``ValueError`` otherwise: (B,) against (B, 1)
would broadcast to (B, B) silently). Elementwise distances are averaged over the elements, so d is
a scalar. All satisfy d(a, a) = 0 with zero gradient in b at b = a. ``kl`` takes two distributions
(:class:`PolicyOutput` with mean/log-std or logits). A distance may take parameters (Huber's
``delta``): a frozen dataclass declares them, and the registry builds the distance with them bound.
:func:`register` adds one to ``proxrl.registry.registry("distance")``, which the trainer's config and
CLI, both frameworks and ``PCPPO(proximity=...)`` read.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from functools import partial
from typing import Any

from proxrl.formulas.distributions import categorical_kl, gaussian_kl
from proxrl.formulas.outputs import PolicyOutput
from proxrl.formulas.xp import namespace
from proxrl.registry import NoParams, registry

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


@dataclass(frozen=True)
class Distance:
    """A registered distance ``d(a, b) -> scalar``; ``fn`` is the function as written (parameters as
    keyword arguments); ``needs_distribution`` marks distances between distributions (KL)."""

    name: str
    fn: Callable[..., Any]
    needs_distribution: bool = False

    def __call__(self, a: Any, b: Any) -> Any:
        return self.fn(a, b)


def _params_of(name: str, fn: Callable) -> type:
    """The parameters dataclass of ``fn(a, b, p1=..., ...)``: one field per parameter after the two
    arguments, with its default (a distance registered without ``params=``)."""
    extra = list(inspect.signature(fn).parameters.values())[2:]
    if not extra:
        return NoParams
    fields = [(p.name, Any, dataclasses.field(default=p.default)) for p in extra]
    return dataclasses.make_dataclass(f"{name}_params", fields, frozen=True)


def register(name: str, needs_distribution: bool = False, params: type | None = None) -> Callable:
    """Decorator: register ``fn(a, b, **params) -> scalar`` as the distance ``name`` (an entry of
    ``registry("distance")``) with the parameters dataclass ``params`` (default: the keyword
    parameters of ``fn`` after ``a, b``, with their defaults). The function is returned as is."""

    def deco(fn: Callable) -> Callable:
        def build(**values: Any) -> Callable:
            return partial(fn, **values) if values else fn

        build.__doc__ = fn.__doc__
        registry("distance").register(
            name, params=params or _params_of(name, fn), needs_distribution=needs_distribution, fn=fn
        )(build)
        return fn

    return deco


class _Records(Mapping[str, Distance]):
    """``registry("distance")`` seen as name -> :class:`Distance` (what ``REGISTRY`` was)."""

    def __getitem__(self, name: str) -> Distance:
        spec = registry("distance")[name]
        return Distance(name, spec.info.get("fn") or spec(), spec.info.get("needs_distribution", False))

    def __iter__(self) -> Iterator[str]:
        return iter(registry("distance"))

    def __len__(self) -> int:
        return len(registry("distance"))

    def lookup(self, name: str) -> Distance:
        """The distance ``name``; a ``KeyError`` listing the registered ones otherwise."""
        if name not in registry("distance"):
            raise KeyError(f"unknown distance {name!r}; registered: {', '.join(sorted(registry('distance')))}")
        return self[name]


REGISTRY = _Records()
"""The registered distances, name -> :class:`Distance`: a view of ``proxrl.registry.registry("distance")``."""


def get(name: str, **params: Any) -> Callable[[Any, Any], Any]:
    """The registered distance ``name`` with its parameters bound (``get("huber", delta=2.0)``), parsed
    by its entry (an unknown parameter raises :class:`~proxrl.errors.ConfigError` naming it)."""
    record = REGISTRY.lookup(name)
    if not params and "fn" in registry("distance")[name].info:
        return record.fn
    return registry("distance").build(name, params)


def check_shapes(a: Any, b: Any, who: str) -> None:
    """Raise ``ValueError`` unless ``a`` and ``b`` have the same shape (no silent broadcasting)."""
    xp = namespace(a, b)
    sa, sb = xp.shape(a), xp.shape(b)
    if sa != sb:
        raise ValueError(f"distance {who}: the anchor's statistic has shape {sa} and the current one {sb}")


@register("squared")
def squared(a: Any, b: Any) -> Any:
    """d(a, b) = mean (a - b)^2."""
    check_shapes(a, b, "squared")
    return namespace(a, b).mean((a - b) ** 2)


def _abs(x: Any) -> Any:
    """|x| with derivative sign(x), i.e. 0 at x = 0 (jnp.abs has derivative 1 there)."""
    xp = namespace(x)
    return x * xp.stop_gradient(xp.sign(x))


@register("absolute")
def absolute(a: Any, b: Any) -> Any:
    """d(a, b) = mean |a - b|."""
    check_shapes(a, b, "absolute")
    return namespace(a, b).mean(_abs(a - b))


@dataclass(frozen=True)
class HuberParams:
    """The Huber distance's parameter."""

    delta: float = 1.0
    """Where h changes from quadratic to linear, > 0."""

    def __post_init__(self) -> None:
        if not self.delta > 0:
            raise ValueError(f"distance huber: delta={self.delta!r} must be > 0")


@register("huber", params=HuberParams)
def huber(a: Any, b: Any, delta: float = 1.0) -> Any:
    """d(a, b) = mean h(a - b), h(x) = x^2/2 for |x| <= delta, delta (|x| - delta/2) beyond."""
    check_shapes(a, b, "huber")
    xp = namespace(a, b)
    x = _abs(a - b)
    return xp.mean(xp.where(x <= delta, 0.5 * x**2, delta * (x - 0.5 * delta)))


@register("inverse_huber")
def inverse_huber(a: Any, b: Any) -> Any:
    """d(a, b) = mean g(a - b), g(x) = |x| for |x| <= 1, x^2/2 + 1/2 beyond (proximity VI's choice)."""
    check_shapes(a, b, "inverse_huber")
    xp = namespace(a, b)
    x = _abs(a - b)
    return xp.mean(xp.where(x <= 1.0, x, 0.5 * x**2 + 0.5))


@register("kl", needs_distribution=True)
def kl(a: PolicyOutput, b: PolicyOutput) -> Any:
    """d(a, b) = mean_s KL(pi_a(.|s) || pi_b(.|s)), for Gaussians (mean, log_std) or Categoricals (logits)."""
    if not (isinstance(a, PolicyOutput) and isinstance(b, PolicyOutput)):
        raise TypeError("distance kl takes two distributions (PolicyOutput), e.g. from statistics.distribution")
    if a.is_categorical and b.is_categorical:
        check_shapes(a.logits, b.logits, "kl")
        return namespace(a.logits).mean(categorical_kl(a.logits, b.logits))
    if not (a.is_gaussian and b.is_gaussian):
        raise ValueError("distance kl: both distributions must be Gaussian (mean, log_std) or Categorical (logits)")
    check_shapes(a.mean, b.mean, "kl")
    check_shapes(a.log_std, b.log_std, "kl")
    return namespace(a.mean).mean(gaussian_kl(a.mean, a.log_std, b.mean, b.log_std))
