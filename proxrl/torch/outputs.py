"""What a PyTorch policy hands to :mod:`proxrl.torch`: :class:`PolicyOutput`, the very class of the JAX
core (:mod:`proxrl.formulas.outputs`), with ``detach()`` for tensors."""

from proxrl.formulas.outputs import PolicyOutput, require

__all__ = ["PolicyOutput", "require"]
