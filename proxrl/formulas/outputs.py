"""What a policy network hands to the proximity core: :class:`PolicyOutput`, the same class for JAX and PyTorch.

The whole contract between a user's network and the core is a function

    policy_fn(params, *inputs) -> PolicyOutput          # proxrl.proximity (params: a pytree)
    policy_fn(module, *inputs) -> PolicyOutput          # proxrl.torch (module: an nn.Module)

that returns, for a batch of states, the parameters of the action distribution and (optionally)
the value. A diagonal-Gaussian policy fills ``mean`` and ``log_std`` (shape ``(B, A)``; a
state-independent log-std broadcast to it, or of shape ``(A,)``); a Categorical policy fills
``logits`` (``(B, n)``); ``value`` is ``V(s)`` of shape ``(B,)``. Fields a policy does not have stay
``None``; a statistic that needs a missing field raises a ``ValueError`` naming it. A NamedTuple, so a
JAX pytree; this module imports no array library.
"""

from __future__ import annotations

from typing import Any, NamedTuple

__all__ = ["PolicyOutput", "require"]


class PolicyOutput(NamedTuple):
    """A policy's outputs on a batch of states (a pytree; ``None`` fields are empty).

    Attributes:
        mean: Gaussian mean mu(s), ``(B, A)``.
        log_std: Gaussian log sigma(s), ``(B, A)`` or ``(A,)``.
        logits: Categorical unnormalised log-probabilities, ``(B, n)``.
        value: state value V(s), ``(B,)``.
    """

    mean: Any = None
    log_std: Any = None
    logits: Any = None
    value: Any = None

    @property
    def is_gaussian(self) -> bool:
        """True when the output describes a diagonal Gaussian (``mean`` and ``log_std`` set)."""
        return self.mean is not None and self.log_std is not None

    @property
    def is_categorical(self) -> bool:
        """True when the output describes a Categorical distribution (``logits`` set)."""
        return self.logits is not None

    def detach(self) -> PolicyOutput:
        """The same outputs with every tensor detached from the graph (PyTorch)."""
        return PolicyOutput(*(None if v is None else v.detach() for v in self))


def require(out: Any, *fields: str, who: str) -> None:
    """Raise ``ValueError`` unless ``out`` is a :class:`PolicyOutput` with every field of ``fields`` set."""
    if not isinstance(out, PolicyOutput):
        raise TypeError(
            f"{who} takes a proxrl PolicyOutput (proxrl.proximity / proxrl.torch), got {type(out).__name__}"
        )
    missing = [f for f in fields if getattr(out, f) is None]
    if missing:
        raise ValueError(
            f"{who} needs PolicyOutput.{', PolicyOutput.'.join(missing)}; the policy returned "
            f"{', '.join(f for f in PolicyOutput._fields if getattr(out, f) is not None) or 'nothing'}"
        )
