"""One registry mechanism for every extension kind: statistic, distance, anchor, magnitude, algorithm, env backend.

An entry is a :class:`Spec`: its kind and name, a small frozen dataclass of its parameters (with their
defaults), the function that builds it from those parameters, and a few facts a caller needs (a
statistic's ``kind``, whether it needs a Gaussian policy, ...). Every entry point goes through the same
call, so the command line, ``config.json``, a sweep spec and ``PCPPO(proximity=dict(...))`` all build an
extension the same way, and a plugin module loaded with ``--import`` is a first-class choice everywhere::

    from dataclasses import dataclass
    from proxrl.registry import registry

    @dataclass(frozen=True)
    class SlowParams:
        decay: float = 0.999

    @registry("anchor").register("slow_ema", params=SlowParams)
    def slow_ema(decay: float):
        ...  # return the anchor

    registry("anchor").build("slow_ema", decay=0.9999)

This module is a leaf: it imports nothing of proxrl but :mod:`proxrl.errors`, and no array library.
"""

from __future__ import annotations

import dataclasses
import inspect
import types
import typing
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from proxrl.errors import ConfigError, closest

__all__ = ["KINDS", "NoParams", "Registry", "Spec", "registry"]

KINDS = ("statistic", "distance", "anchor", "magnitude", "algorithm", "env_backend")
"""The extension kinds, each with one :class:`Registry` (:func:`registry`)."""


@dataclass(frozen=True)
class NoParams:
    """The parameters of an entry that takes none."""


def _check_value(where: str, name: str, value: Any, hint: Any) -> Any:
    """``value`` converted to the field's type where that loses nothing (an int for a float field, an
    integer-valued float for an int field); a :class:`ConfigError` naming the field otherwise."""
    origin = typing.get_origin(hint)
    if hint is Any or (origin is None and not isinstance(hint, type)):
        return value
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(hint):
            try:
                return _check_value(where, name, value, option)
            except ConfigError:
                continue
        raise ConfigError(f"{where}.{name}", value, f"must be {hint}")
    if origin is typing.Literal:
        if value in typing.get_args(hint):
            return value
        raise ConfigError(f"{where}.{name}", value, f"must be one of {', '.join(map(repr, typing.get_args(hint)))}")
    if origin is not None:  # tuple[...], list[...]: checked by the entry's own build
        return value
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}.{name}", value, "must be true or false")
    if hint is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise ConfigError(f"{where}.{name}", value, "must be a number")
    if hint is int:
        if isinstance(value, bool):
            raise ConfigError(f"{where}.{name}", value, "must be an integer")
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ConfigError(f"{where}.{name}", value, "must be an integer")
    if isinstance(value, hint):
        return value
    raise ConfigError(f"{where}.{name}", value, f"must be a {hint.__name__}")


@dataclass(frozen=True)
class Spec:
    """A registered extension: ``build(**params)`` makes it; ``params`` is a frozen dataclass of its
    parameters with their defaults (:class:`NoParams` when it takes none); ``info`` holds facts about
    it that callers read (e.g. a statistic's ``kind`` and ``per_state``)."""

    kind: str
    name: str
    build: Callable[..., Any]
    params: type = NoParams
    info: Mapping[str, Any] = field(default_factory=dict)

    @property
    def doc(self) -> str:
        """The first line of the builder's docstring."""
        return (self.build.__doc__ or "").strip().split("\n")[0]

    def defaults(self) -> dict[str, Any]:
        """The parameters' defaults, ``{name: value}``."""
        return dataclasses.asdict(self.params())

    def parse(self, values: Mapping[str, Any] | None = None, where: str | None = None) -> Any:
        """The parameters ``values`` as an instance of :attr:`params`, checked once: an unknown name or a
        value of the wrong type raises :class:`ConfigError` naming ``<where>.<param>`` (``where``
        defaults to ``<kind> <name>``). An instance of :attr:`params` is returned as it is."""
        if isinstance(values, self.params):
            return values
        where = where or f"{self.kind} {self.name}"
        values = dict(values or {})
        hints = typing.get_type_hints(self.params)
        fields = {f.name for f in dataclasses.fields(self.params)}
        for key in values:
            if key not in fields:
                allowed = ", ".join(sorted(fields)) or "none"
                raise ConfigError(
                    f"{where}.{key}",
                    values[key],
                    f"is not a parameter of {self.kind} {self.name!r} "
                    f"(its parameters: {allowed}){closest(key, sorted(fields))}",
                )
        checked = {k: _check_value(where, k, v, hints.get(k, Any)) for k, v in values.items()}
        return self.params(**checked)

    def __call__(self, params: Any = None, /, **values: Any) -> Any:
        """Build the entry from a :attr:`params` instance, a mapping, or keyword values."""
        p = self.parse(params if params is not None else values)
        return self.build(**{f.name: getattr(p, f.name) for f in dataclasses.fields(p)})

    def make(self, params: Any = None, /, **context: Any) -> Any:
        """Build the entry from ``params`` (as :meth:`parse` takes them) and the build-time ``context``: the
        facts of the run that are no user's setting (a linear magnitude's ``num_updates``). The builder gets
        the context entries it names as keyword parameters (all of them if it takes ``**kwargs``); one it
        needs and the caller lacks raises a :class:`ConfigError`."""
        p = self.parse(params)
        kwargs = {f.name: getattr(p, f.name) for f in dataclasses.fields(p)}
        sig = inspect.signature(self.build).parameters
        if any(q.kind is q.VAR_KEYWORD for q in sig.values()):
            kwargs |= context
        else:
            kwargs |= {k: v for k, v in context.items() if k in sig and k not in kwargs}
        missing = [
            n
            for n, q in sig.items()
            if q.default is q.empty and q.kind in (q.KEYWORD_ONLY, q.POSITIONAL_OR_KEYWORD) and n not in kwargs
        ]
        if missing:
            raise ConfigError(
                f"{self.kind} {self.name}",
                self.name,
                f"needs the build-time context {', '.join(missing)}, which the caller did not give",
            )
        return self.build(**kwargs)


class Registry(Mapping[str, Spec]):
    """Name -> :class:`Spec` for one extension kind. ``register`` adds an entry (as a decorator of its
    builder); ``lookup`` gives a :class:`ConfigError` that lists the registered names; ``build(name,
    **params)`` parses the parameters and builds the entry."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._specs: dict[str, Spec] = {}

    def __getitem__(self, name: str) -> Spec:
        return self._specs[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._specs)

    def __len__(self) -> int:
        return len(self._specs)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}: {', '.join(self._specs)})"

    def add(self, spec: Spec) -> Spec:
        """Register ``spec`` under its name (a later registration of the same name replaces it)."""
        if not isinstance(spec.name, str) or not spec.name.strip() or spec.name != spec.name.strip():
            raise ValueError(f"{self.kind} name {spec.name!r} is invalid: a non-empty string without outer spaces")
        if not (dataclasses.is_dataclass(spec.params) and isinstance(spec.params, type)):
            raise TypeError(f"{self.kind} {spec.name!r}: params must be a dataclass type, got {spec.params!r}")
        self._specs[spec.name] = spec
        return spec

    def register(self, name: str, *, params: type = NoParams, **info: Any) -> Callable[[Callable], Callable]:
        """Decorator: register ``build(**params) -> entry`` as ``name`` with the parameters dataclass
        ``params`` and the facts ``info``; the builder is returned as it is."""

        def deco(build: Callable) -> Callable:
            self.add(Spec(self.kind, name, build, params, dict(info)))
            return build

        return deco

    def lookup(self, name: str, field_name: str | None = None) -> Spec:
        """The entry ``name``; a :class:`ConfigError` on ``field_name`` (default: the kind) listing the
        registered names otherwise."""
        if name not in self._specs:
            names = sorted(self._specs)
            raise ConfigError(
                field_name or self.kind,
                name,
                f"must be a registered {self.kind}: {', '.join(names)}{closest(str(name), names)} "
                "(a plugin module registers more; load it with --import MODULE)",
            )
        return self._specs[name]

    def build(self, name: str, params: Any = None, /, **values: Any) -> Any:
        """``lookup(name)`` built from ``params`` (a mapping or a params instance) or keyword values."""
        return self.lookup(name)(params if params is not None else values)

    def names(self) -> tuple[str, ...]:
        """The registered names, in registration order."""
        return tuple(self._specs)


_REGISTRIES: dict[str, Registry] = {kind: Registry(kind) for kind in KINDS}


def registry(kind: str) -> Registry:
    """The one :class:`Registry` of ``kind`` (one of :data:`KINDS`)."""
    if kind not in _REGISTRIES:
        raise ValueError(f"unknown extension kind {kind!r}; the kinds: {', '.join(KINDS)}")
    return _REGISTRIES[kind]
