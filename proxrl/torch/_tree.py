"""A minimal tree map over what statistics return (a tensor, a PolicyOutput with None fields kept, tuples,
dicts), and the plain form of a state for ``torch.save``: :mod:`proxrl.formulas`'s."""

from proxrl.formulas.constraint import from_plain, to_plain
from proxrl.formulas.xp import _torch_tree_leaves as tree_leaves
from proxrl.formulas.xp import _torch_tree_map as tree_map

__all__ = ["from_plain", "to_plain", "tree_leaves", "tree_map"]
