"""The one mapping from a constraint's settings to its parts: statistic, distance, anchor and magnitude.

``proxrl train`` (a :class:`~proxrl.config.ConstraintConfig`), ``PCPPO(proximity=dict(...))`` and a
sweep spec all describe a constraint by the same names: ``statistic``, ``distance``, ``anchor`` and
``magnitude``, each a registered name (:mod:`proxrl.registry`), and its parameters. :func:`resolve`
turns them into a :class:`Resolved` constraint, built from the registry, which each framework wraps
(``px.constraint(*r.parts, name=r.name)``, ``pxt.constraint(...)``).

**Where a parameter comes from.** For the entry ``name`` of kind ``K`` (``statistic``, ``distance``,
``anchor``, ``magnitude``) each field ``p`` of its parameters dataclass takes, in this order:

1. ``<K>_params[p]`` (e.g. ``anchor_params={"rate": 0.5}``; on the command line
   ``--proximity.anchor-params rate=0.5``);
2. the setting ``<name>_<p>`` (``huber_delta`` for Huber's ``delta``);
3. the setting ``p`` (``decay`` for an EMA anchor's ``decay``, ``k``, ``k_decay``, ``k_final``, ``target``
   for the magnitudes);
4. the dataclass's default.

The same rule holds for the built-ins and for a plugin's entries, so nothing is special-cased. The
number of k-updates of the run (``num_updates``) is build-time context, not a setting: a magnitude's
builder names it as a keyword parameter to receive it. This module imports no array library.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from proxrl.errors import ConfigError
from proxrl.formulas.anchors import Anchor
from proxrl.formulas.magnitudes import Magnitude
from proxrl.formulas.statistics import Statistic
from proxrl.formulas.statistics import get as get_statistic
from proxrl.registry import Spec, registry

__all__ = ["KINDS", "Resolved", "params_of", "resolve"]

KINDS = ("statistic", "distance", "anchor", "magnitude")
"""The parts of a constraint, each a registry kind and a setting of that name."""


@dataclass(frozen=True)
class Resolved:
    """A constraint's parts, built from the registry, and what its callers check.

    ``params`` holds each part's parsed parameters (``params["anchor"].decay``); ``inactive`` is True
    when k is 0 for ever (the caller leaves the constraint out); ``follows_params`` when the anchor,
    moved at every step, is the current parameters (the fast update's penalty then has zero gradient).
    """

    statistic: Statistic
    distance: Any
    anchor: Anchor
    magnitude: Magnitude
    name: str | None
    params: Mapping[str, Any]
    inactive: bool
    follows_params: bool

    @property
    def parts(self) -> tuple[Statistic, Any, Anchor, Magnitude]:
        """``(statistic, distance, anchor, magnitude)``, the arguments of a framework's ``constraint``."""
        return self.statistic, self.distance, self.anchor, self.magnitude


def _settings(values: Any) -> Mapping[str, Any]:
    if isinstance(values, Mapping):
        return values
    if dataclasses.is_dataclass(values):
        return {f.name: getattr(values, f.name) for f in dataclasses.fields(values)}
    raise TypeError(f"constraint settings: a mapping or a dataclass, got {type(values).__name__}")


def params_of(spec: Spec, settings: Mapping[str, Any], prefix: str) -> Any:
    """The parsed parameters of ``spec`` from ``settings``, by the rule of the module docstring."""
    kind = spec.kind
    given = settings.get(f"{kind}_params") or {}
    if not isinstance(given, Mapping):
        raise ConfigError(f"{prefix}.{kind}_params", given, "must be a mapping of parameter names to values")
    fields = {f.name for f in dataclasses.fields(spec.params)}
    unknown = sorted(set(given) - fields)
    if unknown:  # Spec.parse names the field and lists the allowed ones
        spec.parse(given, where=f"{prefix}.{kind}_params")
    values: dict[str, Any] = {}
    for p in fields:
        for source in (f"{spec.name}_{p}", p):
            if source in settings and source not in KINDS:
                values[p] = settings[source]
                break
    try:
        return spec.parse({**values, **given}, where=f"{prefix}.{kind}_params" if given else prefix)
    except ValueError as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(f"{prefix}.{kind}", spec.name, str(e)) from None


def _build(spec: Spec, params: Any, prefix: str, **context: Any) -> Any:
    try:
        return spec.make(params, **context)
    except ConfigError:
        raise
    except ValueError as e:
        raise ConfigError(f"{prefix}.{spec.kind}", spec.name, str(e)) from None


def resolve(settings: Any, *, num_updates: int | None = None, prefix: str = "proximity") -> Resolved:
    """The constraint that ``settings`` describe (a mapping or a dataclass such as
    :class:`~proxrl.config.ConstraintConfig` with the keys ``statistic``, ``distance``, ``anchor``,
    ``magnitude``, their parameters and optionally ``name``), built from the registry.

    ``num_updates`` (the run's number of k-updates) is passed to a magnitude that asks for it. Every
    error is a :class:`~proxrl.errors.ConfigError` naming ``<prefix>.<setting>``: an unknown name (with
    the registered ones), an unknown or ill-typed parameter, a value its builder refuses, and a
    statistic, distance and anchor that do not go together.
    """
    s = _settings(settings)
    specs = {kind: registry(kind).lookup(str(s.get(kind)), f"{prefix}.{kind}") for kind in KINDS}
    params = {kind: params_of(spec, s, prefix) for kind, spec in specs.items()}
    context = {} if num_updates is None else {"num_updates": int(num_updates)}
    stat_spec, dist_spec, anchor_spec, mag_spec = specs.values()
    if dataclasses.fields(params["statistic"]):
        fn = _build(stat_spec, params["statistic"], prefix)
        info = stat_spec.info
        statistic = Statistic(
            stat_spec.name,
            fn,
            info.get("kind", "scalar"),
            info.get("per_state", False),
            info.get("needs_gaussian", False),
        )
    else:
        statistic = get_statistic(stat_spec.name)
    distance = _build(dist_spec, params["distance"], prefix)
    needs_distribution = dist_spec.info.get("needs_distribution", False)
    if needs_distribution and statistic.kind != "distribution":
        raise ConfigError(
            f"{prefix}.distance",
            dist_spec.name,
            f"the KL distance needs a distribution statistic (e.g. 'distribution'), not "
            f"'{statistic.name}' ({statistic.kind})",
        )
    if statistic.kind == "distribution" and not needs_distribution:
        raise ConfigError(
            f"{prefix}.distance", dist_spec.name, f"statistic '{statistic.name}' is a distribution: use distance 'kl'"
        )
    if not anchor_spec.info.get("tracks_params", True) and statistic.per_state:
        raise ConfigError(
            f"{prefix}.anchor",
            anchor_spec.name,
            f"statistic '{statistic.name}' is per state, an EMA of it across batches is meaningless; "
            "use 'ema' or 'previous'",
        )
    anchor = _build(anchor_spec, params["anchor"], prefix)
    magnitude = _build(mag_spec, params["magnitude"], prefix, **context)
    zero_forever = mag_spec.info.get("zero_forever")
    mp = params["magnitude"]
    inactive = bool(zero_forever(mp)) if zero_forever else getattr(mp, "k", None) == 0
    follows = anchor_spec.info.get("follows_params")
    return Resolved(
        statistic,
        distance,
        anchor,
        magnitude,
        s.get("name"),
        params,
        inactive,
        bool(follows(params["anchor"])) if follows else False,
    )
