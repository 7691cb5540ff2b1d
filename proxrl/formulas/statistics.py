"""Proximity statistics f, written once for JAX and PyTorch: small pure functions of a :class:`PolicyOutput`.

``f(out)`` takes what ``policy_fn(params, obs)`` returned on a batch of states and gives a scalar,
a vector or a distribution. :func:`register` adds one to ``proxrl.registry.registry("statistic")``,
the one list of choices that the trainer's config and CLI, :mod:`proxrl.proximity`, :mod:`proxrl.torch`
and ``PCPPO(proximity=...)`` accept, so a statistic registered in a user's module (``proxrl train
--import mymodule``) is usable everywhere.

Each statistic declares its ``kind`` (``scalar``, ``vector`` or ``distribution``: which distances
apply), whether it is ``per_state`` (one value per state of the batch, so an EMA of it across
batches is meaningless) and whether it needs a Gaussian policy.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from proxrl.formulas import distributions as D
from proxrl.formulas.outputs import PolicyOutput, require
from proxrl.formulas.xp import namespace
from proxrl.registry import registry

__all__ = [
    "Kind",
    "Statistic",
    "REGISTRY",
    "register",
    "get",
    "entropy",
    "mean_action",
    "log_std",
    "std",
    "distribution",
    "value",
    "value_variance",
    "marginal_action_entropy",
]

Kind = Literal["scalar", "vector", "distribution"]


@dataclass(frozen=True)
class Statistic:
    """A proximity statistic f with what a caller needs to know about it; ``stat(out)`` is ``fn(out)``.

    ``kind`` says which distances apply (``scalar``, ``vector`` or ``distribution``), ``per_state``
    whether it has one value per state of the batch (an EMA of it across batches is then
    meaningless), ``needs_gaussian`` whether it needs a Gaussian policy.
    """

    name: str
    fn: Callable[[Any], Any]
    kind: Kind
    per_state: bool
    needs_gaussian: bool = False

    def __call__(self, out: Any) -> Any:
        return self.fn(out)


def _record(name: str) -> Statistic:
    spec = registry("statistic").lookup(name)
    fn = spec()
    if isinstance(fn, Statistic):
        return fn
    info = spec.info
    return Statistic(
        name, fn, info.get("kind", "scalar"), info.get("per_state", False), info.get("needs_gaussian", False)
    )


class _Records(Mapping[str, Statistic]):
    """``registry("statistic")`` seen as name -> :class:`Statistic` (what ``REGISTRY`` was)."""

    def __getitem__(self, name: str) -> Statistic:
        if name not in registry("statistic"):
            raise KeyError(name)
        return _record(name)

    def __iter__(self) -> Iterator[str]:
        return iter(registry("statistic"))

    def __len__(self) -> int:
        return len(registry("statistic"))

    def lookup(self, name: str) -> Statistic:
        """The statistic ``name``; a ``KeyError`` listing the registered ones otherwise."""
        if name not in registry("statistic"):
            raise KeyError(f"unknown statistic {name!r}; registered: {', '.join(sorted(registry('statistic')))}")
        return _record(name)


REGISTRY = _Records()
"""The registered statistics, name -> :class:`Statistic`: a view of ``proxrl.registry.registry("statistic")``."""


def register(name: str, kind: Kind, per_state: bool, needs_gaussian: bool = False) -> Callable:
    """Decorator: register ``fn(out: PolicyOutput) -> statistic`` as the statistic ``name`` (an entry of
    ``registry("statistic")`` without parameters) and return its :class:`Statistic`."""

    def deco(fn: Callable) -> Statistic:
        stat = Statistic(name, fn, kind, per_state, needs_gaussian)
        registry("statistic").register(name, kind=kind, per_state=per_state, needs_gaussian=needs_gaussian)(
            lambda: stat
        )
        return stat

    return deco


def get(name: str) -> Statistic:
    """The registered statistic ``name`` (``KeyError`` listing the registered ones)."""
    return REGISTRY.lookup(name)


def _entropies(out: PolicyOutput) -> Any:
    require(out, who="entropy")  # the TypeError for a non-PolicyOutput comes first
    if out.is_categorical:
        return D.categorical_entropy(out.logits)
    require(out, "log_std", who="entropy")
    return D.gaussian_entropy(out.log_std)


@register("entropy", "scalar", per_state=False)
def entropy(out: PolicyOutput) -> Any:
    """f = (1/B) sum_s H(pi(.|s)); for a Gaussian mean_s sum_i [log sigma_i(s) + log(2 pi e)/2].

    With a state-independent std this does not depend on the states.
    """
    ent = _entropies(out)
    return namespace(ent).mean(ent)


@register("mean_action", "vector", per_state=True, needs_gaussian=True)
def mean_action(out: PolicyOutput) -> Any:
    """f = mu(s) for every state s of the batch, shape (B, A)."""
    require(out, "mean", who="mean_action")
    return out.mean


def _log_std_rows(out: PolicyOutput, who: str) -> Any:
    require(out, "log_std", who=who)
    return out.log_std.reshape(-1, out.log_std.shape[-1])


@register("log_std", "vector", per_state=False, needs_gaussian=True)
def log_std(out: PolicyOutput) -> Any:
    """f = mean_s log sigma(s), shape (A,)."""
    rows = _log_std_rows(out, "log_std")
    return namespace(rows).mean(rows, axis=0)


@register("std", "vector", per_state=False, needs_gaussian=True)
def std(out: PolicyOutput) -> Any:
    """f = mean_s sigma(s), shape (A,)."""
    rows = _log_std_rows(out, "std")
    xp = namespace(rows)
    return xp.mean(xp.exp(rows), axis=0)


@register("distribution", "distribution", per_state=True)
def distribution(out: PolicyOutput) -> PolicyOutput:
    """f = pi(.|s) as its parameters per state (mean and log-std, or logits); pair it with d = KL."""
    require(out, who="distribution")
    if out.is_categorical:
        return PolicyOutput(logits=out.logits)
    require(out, "mean", "log_std", who="distribution")
    return PolicyOutput(mean=out.mean, log_std=out.log_std)


@register("value", "vector", per_state=True)
def value(out: PolicyOutput) -> Any:
    """f = V(s) for every state of the batch, shape (B,)."""
    require(out, "value", who="value")
    return out.value


@register("value_variance", "scalar", per_state=False)
def value_variance(out: PolicyOutput) -> Any:
    """f = Var_s[V(s)] = mean_s (V(s) - mean V)^2 over the batch's states (the population variance; the
    paper's "variance of expected reward")."""
    require(out, "value", who="value_variance")
    return namespace(out.value).var(out.value)


@register("marginal_action_entropy", "scalar", per_state=False, needs_gaussian=True)
def marginal_action_entropy(out: PolicyOutput) -> Any:
    """Entropy of the action marginal under the batch's state occupancy, p(a) = E_s[pi(a|s)].

    Approximated by the Gaussian with p's covariance, Sigma = Cov_s[mu(s)] + E_s[diag sigma(s)^2]:
    f = 1/2 log det(2 pi e Sigma). It grows when the policy acts differently in different
    visited states or more noisily in them (a state-occupancy-weighted exploration statistic).
    """
    require(out, "mean", "log_std", who="marginal_action_entropy")
    xp = namespace(out.mean, out.log_std)
    mu, ls = out.mean, out.log_std
    mu = mu.reshape(-1, mu.shape[-1])
    centred = mu - xp.mean(mu, axis=0)
    cov = centred.T @ centred / mu.shape[0] + xp.diag(xp.mean(xp.exp(2.0 * ls.reshape(-1, ls.shape[-1])), axis=0))
    _, logdet = xp.slogdet(cov)
    d = mu.shape[-1]
    return 0.5 * (logdet + d * xp.log(xp.asarray(2.0 * xp.pi * xp.e)))
