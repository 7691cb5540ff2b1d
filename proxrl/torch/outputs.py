"""What a PyTorch policy hands to :mod:`proxrl.torch`: :class:`PolicyOutput` (the JAX core's contract).

The contract between a network and the proximity core is one function

    policy_fn(module, *inputs) -> PolicyOutput

that returns, for a batch of states, the parameters of the action distribution and (optionally)
the value: ``mean`` and ``log_std`` for a diagonal Gaussian (``(B, A)``, or ``(A,)`` for a
state-independent log-std), ``logits`` for a Categorical (``(B, n)``), ``value`` of shape ``(B,)``.
Fields a policy does not have stay ``None``; a statistic that needs a missing one raises ``ValueError``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch

__all__ = ["PolicyOutput", "require"]


class PolicyOutput(NamedTuple):
    """A policy's outputs on a batch of states (``None`` fields are empty).

    Attributes:
        mean: Gaussian mean mu(s), ``(B, A)``.
        log_std: Gaussian log sigma(s), ``(B, A)`` or ``(A,)``.
        logits: Categorical unnormalised log-probabilities, ``(B, n)``.
        value: state value V(s), ``(B,)``.
    """

    mean: torch.Tensor | None = None
    log_std: torch.Tensor | None = None
    logits: torch.Tensor | None = None
    value: torch.Tensor | None = None

    @property
    def is_gaussian(self) -> bool:
        """True when the output describes a diagonal Gaussian (``mean`` and ``log_std`` set)."""
        return self.mean is not None and self.log_std is not None

    @property
    def is_categorical(self) -> bool:
        """True when the output describes a Categorical distribution (``logits`` set)."""
        return self.logits is not None

    def detach(self) -> PolicyOutput:
        """The same outputs with every tensor detached from the graph."""
        return PolicyOutput(*(None if v is None else v.detach() for v in self))


def require(out: Any, *fields: str, who: str) -> None:
    """Raise ``ValueError`` unless ``out`` is a :class:`PolicyOutput` with every field of ``fields`` set."""
    if not isinstance(out, PolicyOutput):
        raise TypeError(f"{who} takes a proxrl.torch.PolicyOutput, got {type(out).__name__}")
    missing = [f for f in fields if getattr(out, f) is None]
    if missing:
        raise ValueError(
            f"{who} needs PolicyOutput.{', PolicyOutput.'.join(missing)}; the policy returned "
            f"{', '.join(f for f in PolicyOutput._fields if getattr(out, f) is not None) or 'nothing'}"
        )
