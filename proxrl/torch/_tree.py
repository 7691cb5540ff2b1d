"""A minimal tree map over what statistics return: a tensor, a PolicyOutput (None fields kept), tuples, dicts."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch

from proxrl.torch.outputs import PolicyOutput


def tree_map(fn: Callable[..., Any], tree: Any, *rest: Any) -> Any:
    """``fn`` applied leafwise to ``tree`` (and the matching leaves of ``rest``); ``None`` leaves stay ``None``."""
    if tree is None:
        return None
    if isinstance(tree, PolicyOutput):
        return PolicyOutput(*(tree_map(fn, *xs) for xs in zip(tree, *rest, strict=True)))
    if isinstance(tree, dict):
        return {k: tree_map(fn, tree[k], *(r[k] for r in rest)) for k in tree}
    if isinstance(tree, (tuple, list)):
        return type(tree)(tree_map(fn, *xs) for xs in zip(tree, *rest, strict=True))
    return fn(tree, *rest)


def tree_leaves(tree: Any) -> list[torch.Tensor]:
    """The tensors of ``tree`` in order (``None`` skipped)."""
    out: list[torch.Tensor] = []
    tree_map(lambda x: out.append(x), tree)
    return out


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
