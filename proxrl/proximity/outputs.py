"""What a policy network hands to the proximity core: :class:`PolicyOutput` (:mod:`proxrl.formulas.outputs`,
the same class as :class:`proxrl.torch.PolicyOutput`)."""

from proxrl.formulas.outputs import PolicyOutput, require

__all__ = ["PolicyOutput", "require"]
