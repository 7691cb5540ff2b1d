"""Proximity statistics f: the registered ones of :mod:`proxrl.formulas.statistics` (written once for JAX
and PyTorch; the same functions as :mod:`proxrl.torch.statistics`).

``f(out)`` takes what ``policy_fn(params, obs)`` returned on a batch of states and gives a scalar,
a vector or a distribution. :func:`register` adds one to ``proxrl.registry.registry("statistic")``, the
one list of choices the trainer's config and CLI accept, so a statistic registered in a user's module
(``proxrl train --import mymodule``) is usable everywhere, in JAX and in PyTorch.
"""

from proxrl.formulas.statistics import (
    REGISTRY,
    Statistic,
    distribution,
    entropy,
    get,
    log_std,
    marginal_action_entropy,
    mean_action,
    register,
    std,
    value,
    value_variance,
)

__all__ = [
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


def __getattr__(name: str):  # a statistic registered later (a built-in file, a plugin): px.statistics.<name>
    if name in REGISTRY:
        return REGISTRY[name]
    raise AttributeError(name)
