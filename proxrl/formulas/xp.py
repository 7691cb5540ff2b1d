"""The array namespace the formulas are written against: a shim of the few operations they use.

Every statistic, distance, distribution, anchor and magnitude rule of proxrl is written once, against
an :class:`Namespace` ``xp``, and runs on JAX arrays and on PyTorch tensors alike. :func:`namespace`
gives the namespace of its arguments (PyTorch when a leaf is a ``torch.Tensor`` or an ``nn.Module``,
JAX otherwise), so a formula starts with ``xp = namespace(x)``::

    from proxrl.formulas.xp import namespace

    def action_norm(out):
        xp = namespace(out.mean)
        return xp.mean(xp.sum(out.mean**2, axis=-1))

Why a shim and not ``array-api-compat``: what the formulas need most is outside the array API standard
(``stop_gradient``, ``log_softmax``, a tree map over a parameter tree or a module, ``no_grad``); each
entry here is the very call the two frameworks made before (``jnp.var``, ``jax.nn.log_softmax``,
``torch.var(correction=0)``, ...), so the JAX results stay bit for bit what they were; and importing it
imports neither framework (``proxrl.torch`` must not import JAX). This module imports neither until a
namespace is asked for.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any

__all__ = ["Namespace", "jax_namespace", "namespace", "torch_namespace"]


class Namespace:
    """The operations of one framework, as attributes (see :func:`jax_namespace`, :func:`torch_namespace`).

    Array functions take ``axis`` (``dim`` in PyTorch) and follow NumPy's names. Tree functions map over
    what the framework calls a tree (a JAX pytree; nested tuples, NamedTuples, lists and dicts of tensors in
    PyTorch). Parameter functions take what the framework's constraint hands an anchor as ``params``
    (a JAX pytree; an ``nn.Module`` or a ``{name: tensor}`` dict in PyTorch).
    """

    name: str
    float32: Any
    int32: Any
    pi: float
    e: float

    def __init__(self, name: str, **ops: Any) -> None:
        self.name = name
        self.__dict__.update(ops)

    def __repr__(self) -> str:
        return f"<array namespace {self.name}>"


@functools.cache
def jax_namespace() -> Namespace:
    """JAX's namespace (``jax.numpy`` and friends)."""
    import jax
    import jax.numpy as jnp

    def shape(x: Any) -> tuple[int, ...]:
        return tuple(jnp.shape(x))

    def snapshot(params: Any) -> Any:
        return jax.tree.map(jnp.array, jax.lax.stop_gradient(params))

    def no_grad(fn: Callable[..., Any], *args: Any) -> Any:
        return jax.lax.stop_gradient(fn(*jax.lax.stop_gradient(args)))

    return Namespace(
        "jax",
        float32=jnp.float32,
        int32=jnp.int32,
        pi=jnp.pi,
        e=jnp.e,
        asarray=lambda x, dtype=None: jnp.asarray(x, dtype),
        astype=lambda x, dtype: x.astype(dtype),
        zeros=lambda shape, dtype=None: jnp.zeros(shape, dtype),
        zeros_like=jnp.zeros_like,
        shape=shape,
        is_floating=lambda x: bool(jnp.issubdtype(x.dtype, jnp.floating)),
        mean=lambda x, axis=None: jnp.mean(x, axis=axis),
        sum=lambda x, axis=None: jnp.sum(x, axis=axis),
        var=jnp.var,
        exp=jnp.exp,
        log=jnp.log,
        sign=jnp.sign,
        where=jnp.where,
        minimum=jnp.minimum,
        diag=jnp.diag,
        slogdet=jnp.linalg.slogdet,
        log_softmax=lambda x, axis=-1: jax.nn.log_softmax(x, axis=axis),
        take_along_axis=lambda x, idx, axis: jnp.take_along_axis(x, idx.astype(jnp.int32), axis=axis),
        stop_gradient=jax.lax.stop_gradient,
        stack=jnp.stack,
        like=lambda x, ref: x,
        tree_map=jax.tree.map,
        tree_leaves=jax.tree.leaves,
        params=jax.lax.stop_gradient,
        snapshot=snapshot,
        no_grad=no_grad,
    )


def _torch_tree_map(fn: Callable[..., Any], tree: Any, *rest: Any) -> Any:
    if tree is None:
        return None
    if isinstance(tree, tuple) and hasattr(tree, "_fields"):  # a NamedTuple (PolicyOutput, states)
        return type(tree)(*(_torch_tree_map(fn, *xs) for xs in zip(tree, *rest, strict=True)))
    if isinstance(tree, dict):
        return {k: _torch_tree_map(fn, tree[k], *(r[k] for r in rest)) for k in tree}
    if isinstance(tree, (tuple, list)):
        return type(tree)(_torch_tree_map(fn, *xs) for xs in zip(tree, *rest, strict=True))
    return fn(tree, *rest)


def _torch_tree_leaves(tree: Any) -> list[Any]:
    out: list[Any] = []
    _torch_tree_map(out.append, tree)
    return out


@functools.cache
def torch_namespace() -> Namespace:
    """PyTorch's namespace (``torch`` and friends; ``axis`` is ``dim``)."""
    import math

    import torch
    from torch import nn

    def named(params: Any) -> dict[str, Any]:
        items = params.named_parameters() if isinstance(params, nn.Module) else params.items()
        return {n: p.detach() for n, p in items}

    def snapshot(params: Any) -> dict[str, Any]:
        return {n: p.clone() for n, p in named(params).items()}

    def no_grad(fn: Callable[..., Any], *args: Any) -> Any:
        with torch.no_grad():
            return _torch_tree_map(torch.Tensor.detach, fn(*args))

    def asarray(x: Any, dtype: Any = None) -> Any:
        return torch.as_tensor(x, dtype=dtype).detach()

    def mean(x: Any, axis: int | None = None) -> Any:
        return torch.mean(x) if axis is None else torch.mean(x, dim=axis)

    def sum_(x: Any, axis: int | None = None) -> Any:
        return torch.sum(x) if axis is None else torch.sum(x, dim=axis)

    def minimum(x: Any, y: Any) -> Any:
        return torch.clamp(x, max=y) if isinstance(y, (int, float)) else torch.minimum(x, y)

    return Namespace(
        "torch",
        float32=torch.float32,
        int32=torch.int32,
        pi=math.pi,
        e=math.e,
        asarray=asarray,
        astype=lambda x, dtype: x.to(dtype),
        zeros=lambda shape, dtype=None: torch.zeros(shape, dtype=dtype),
        zeros_like=lambda x: torch.zeros_like(x.detach()),
        shape=lambda x: tuple(torch.as_tensor(x).shape),
        is_floating=lambda x: x.is_floating_point(),
        mean=mean,
        sum=sum_,
        var=lambda x: torch.var(x, correction=0),
        exp=torch.exp,
        log=torch.log,
        sign=torch.sign,
        where=torch.where,
        minimum=minimum,
        diag=torch.diag,
        slogdet=torch.linalg.slogdet,
        log_softmax=lambda x, axis=-1: torch.log_softmax(x, dim=axis),
        take_along_axis=lambda x, idx, axis: torch.gather(x, axis, idx.long()),
        stop_gradient=lambda x: x.detach(),
        stack=torch.stack,
        like=lambda x, ref: x.to(ref.device),
        tree_map=_torch_tree_map,
        tree_leaves=_torch_tree_leaves,
        params=named,
        snapshot=snapshot,
        no_grad=no_grad,
    )


def _is_torch(x: Any) -> bool:
    torch = sys.modules.get("torch")
    if torch is None:
        return False
    if isinstance(x, (torch.Tensor, torch.nn.Module)):
        return True
    if isinstance(x, dict):
        return any(_is_torch(v) for v in x.values())
    if isinstance(x, (tuple, list)):
        return any(_is_torch(v) for v in x)
    return False


def namespace(*xs: Any) -> Namespace:
    """The namespace of ``xs``: PyTorch's when one of them (or a leaf of one) is a ``torch.Tensor`` or an
    ``nn.Module``, JAX's otherwise (JAX arrays, tracers, NumPy arrays and Python numbers)."""
    return torch_namespace() if _is_torch(xs) else jax_namespace()
