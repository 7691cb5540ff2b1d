"""A minimal tree map over what statistics return: a tensor, a PolicyOutput (None fields kept), tuples, dicts."""

from __future__ import annotations

from typing import Any

from proxrl.formulas.xp import _torch_tree_leaves, _torch_tree_map
from proxrl.torch.outputs import PolicyOutput

tree_map = _torch_tree_map
"""``fn`` applied leafwise to ``tree`` (and the matching leaves of ``rest``); ``None`` leaves stay ``None``."""

tree_leaves = _torch_tree_leaves
"""The tensors of ``tree`` in order (``None`` skipped)."""


def to_plain(tree: Any) -> Any:
    """``tree`` with every PolicyOutput as a dict of its set fields (what ``torch.load(weights_only=True)`` reads)."""
    if isinstance(tree, PolicyOutput):
        return {"__policy_output__": {k: to_plain(v) for k, v in tree._asdict().items() if v is not None}}
    if isinstance(tree, dict):
        return {k: to_plain(v) for k, v in tree.items()}
    if isinstance(tree, (tuple, list)):
        return [to_plain(v) for v in tree]
    return tree


def from_plain(tree: Any) -> Any:
    """The inverse of :func:`to_plain` (lists come back as lists)."""
    if isinstance(tree, dict):
        if set(tree) == {"__policy_output__"}:
            return PolicyOutput(**{k: from_plain(v) for k, v in tree["__policy_output__"].items()})
        return {k: from_plain(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [from_plain(v) for v in tree]
    return tree
