"""Saved programs: a jitted function whose tracing and lowering are kept on disk between processes.

JAX's persistent compilation cache saves XLA's compile, but every process still traces the Python function to
a jaxpr and lowers it to StableHLO before the cache can even be asked (its key is computed from the lowered
module). For the update and the initial learner state that was 2-4 s of every warm start on the 2-core machine
(issue 36). :func:`jit` keeps the lowered program itself with :mod:`jax.export`: the first process traces,
lowers and writes it (``<compilation cache>/programs/<key>.bin``); later ones read it back and hand it to XLA,
whose own cache then serves the executable. The same lowered module reaches XLA either way, so the outputs are
the same bits (tests/test_aot.py checks a PC-PPO run against plain ``jax.jit``).

The file's name is a hash of what decides the program: the caller's ``key`` (for the trainer: every setting
that the update and the initial state are built from, :func:`program_key`), the arguments' tree, shapes and
dtypes, the source of the ``proxrl`` package and the versions of JAX, jaxlib, Flax, Optax and NumPy, JAX's
tracing options and the backend. A run that uses code from outside proxrl (a plugin module, a registered
network or extension) is not saved: its source is not in the key. Nor is a function of proxrl replaced while
the process runs (a monkeypatch): to trace such code, switch the cache off (``PROXRL_JAX_CACHE=``).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax

__all__ = ["jit", "program_key", "programs_dir"]

_PACKAGE = Path(__file__).resolve().parent
_SOURCE: list[str] = []


_OPTIONS = (
    "jax_enable_x64",
    "jax_default_matmul_precision",
    "jax_default_prng_impl",
    "jax_threefry_partitionable",
    "jax_numpy_rank_promotion",
    "jax_debug_nans",
    "jax_debug_infs",
)
"""JAX's options that change what a trace gives (part of every saved program's key)."""


def programs_dir() -> Path | None:
    """``<JAX's compilation cache folder>/programs``, or ``None`` where the compilation cache is off."""
    cache = jax.config.jax_compilation_cache_dir
    return Path(cache) / "programs" if cache else None


def _source_digest() -> str:
    """SHA-256 of every ``.py`` file of the proxrl package (its path and bytes), once per process."""
    if not _SOURCE:
        h = hashlib.sha256()
        for f in sorted(_PACKAGE.rglob("*.py")):
            h.update(str(f.relative_to(_PACKAGE)).encode() + b"\0" + f.read_bytes() + b"\0")
        _SOURCE.append(h.hexdigest())
    return _SOURCE[0]


def _versions() -> dict[str, str]:
    from importlib.metadata import version

    return {p: version(p) for p in ("jax", "jaxlib", "flax", "optax", "numpy")}


def _external_code() -> bool:
    """Whether an extension or a network from outside proxrl is registered (its source is not in the key)."""
    from proxrl.plugins import NETWORKS
    from proxrl.registry import KINDS, registry

    builders = [spec.build for kind in KINDS for spec in registry(kind).values()] + list(NETWORKS.values())
    return any(not (getattr(b, "__module__", None) or "").startswith("proxrl") for b in builders)


def program_key(cfg: Any, model: Any, obs_dim: int, act_dim: int) -> str | None:
    """What the trainer's update and initial state are built from, as one string; ``None`` when they must not be
    saved (plugin modules in ``cfg.imports``, or any extension or network registered from outside proxrl).

    Every setting of ``cfg`` is in it except those that cannot change a program: the seed (the initial state's
    key is an argument), the run directory, the env processes, checkpointing, TensorBoard and the progress bar.
    A setting left in that does not matter only costs a saved program more."""
    from proxrl.config import to_dict

    if cfg.imports or _external_code():
        return None
    settings = to_dict(cfg)
    for name in (
        "seed",
        "run_dir",
        "env_processes",
        "checkpoint_every",
        "checkpoint_seconds",
        "keep_checkpoints",
        "tensorboard",
        "progress",
    ):
        settings.pop(name, None)
    model_name = f"{type(model).__module__}.{type(model).__qualname__}"
    if not model_name.startswith("proxrl"):
        return None
    return json.dumps(
        {"settings": settings, "model": [model_name, repr(model)], "dims": [obs_dim, act_dim]},
        sort_keys=True,
        default=str,
    )


def _encode(tree: Any) -> Any:
    """A pytree's structure as JSON (dicts, lists, tuples, named tuples, ``None``; ``"*"`` a leaf), or raise
    TypeError for any other node type."""
    if isinstance(tree, dict):
        if not all(isinstance(k, str) for k in tree):
            return _no(tree)
        return {"dict": {k: _encode(v) for k, v in tree.items()}}
    if isinstance(tree, tuple) and hasattr(type(tree), "_fields"):
        cls = type(tree)
        return {"namedtuple": [cls.__module__, cls.__qualname__], "children": [_encode(c) for c in tree]}
    if isinstance(tree, (tuple, list)):
        return {type(tree).__name__: [_encode(c) for c in tree]}
    if tree is None:
        return {"none": 0}
    if isinstance(tree, jax.ShapeDtypeStruct | jax.Array) or hasattr(tree, "dtype"):
        return "*"
    return _no(tree)


def _no(tree: Any) -> Any:
    raise TypeError(f"no saved program for a tree with a {type(tree).__qualname__} node")


def _decode(enc: Any) -> Any:
    """The skeleton of :func:`_encode`'s tree, with ``0`` for each leaf (its structure is what is wanted)."""
    if enc == "*":
        return 0
    (kind, body), *rest = enc.items()
    if kind == "dict":
        return {k: _decode(v) for k, v in body.items()}
    if kind == "namedtuple":
        module, name = body
        cls: Any = importlib.import_module(module)
        for part in name.split("."):
            cls = getattr(cls, part)
        return cls(*[_decode(c) for c in rest[0][1]])
    if kind in ("tuple", "list"):
        return (tuple if kind == "tuple" else list)(_decode(c) for c in body)
    return None


def _write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (a temporary file beside it, then a rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class _Saved:
    """The callable :func:`jit` returns; see there."""

    def __init__(self, fn: Callable, name: str, key: str, donate_argnums: Sequence[int]) -> None:
        self.fn, self.name, self.key, self.donate = fn, name, key, tuple(donate_argnums)
        self.plain = jax.jit(fn, donate_argnums=self.donate)
        self.compiled: Callable | None = None
        self.out_tree: Any = None
        self.in_tree: Any = None
        self.source = ""  # "saved" (read from disk), "new" (traced and written) or "plain" (not saved)

    def _file(self, leaves: list[Any], in_tree: Any) -> Path | None:
        where = programs_dir()
        if where is None:
            return None
        avals = [[list(x.shape), str(x.dtype), bool(getattr(x, "weak_type", False))] for x in leaves]
        material = json.dumps(
            {
                "name": self.name,
                "key": self.key,
                "tree": str(in_tree),
                "avals": avals,
                "donate": self.donate,
                "proxrl": _source_digest(),
                "versions": _versions(),
                "options": {o: str(getattr(jax.config, o, None)) for o in _OPTIONS},
                "backend": [jax.default_backend(), jax.devices()[0].device_kind],
            },
            sort_keys=True,
        )
        return where / f"{self.name}-{hashlib.sha256(material.encode()).hexdigest()[:32]}.bin"

    def _prepare(self, args: tuple[Any, ...]) -> None:
        leaves, in_tree = jax.tree.flatten(args)
        self.in_tree = in_tree
        try:
            path = self._file(leaves, in_tree)
            _encode(args)  # only trees that can be written
        except TypeError:
            path = None
        if path is None:
            self.source = "plain"
            return
        exported = None
        if path.exists():
            try:
                blob = path.read_bytes()
                meta_len = int.from_bytes(blob[:8], "little")
                meta = json.loads(blob[8 : 8 + meta_len])
                exported = jax.export.deserialize(bytearray(blob[8 + meta_len :]))
                self.out_tree = jax.tree.structure(_decode(meta["out"]))
                self.source = "saved"
            except Exception:  # a damaged or foreign file: trace again and write it anew
                exported = None
        if exported is None:
            out: list[Any] = []

            def flat(*xs: Any) -> list[Any]:
                result = self.fn(*jax.tree.unflatten(in_tree, xs))
                out.append(result)
                return jax.tree.leaves(result)

            specs = [jax.ShapeDtypeStruct(x.shape, x.dtype, weak_type=getattr(x, "weak_type", False)) for x in leaves]
            try:
                exported = jax.export.export(jax.jit(flat))(*specs)
                enc = _encode(out[0])
            except Exception:  # something jax.export does not take (a host callback, say): the plain jit
                self.source = "plain"
                return
            self.out_tree = jax.tree.structure(out[0])
            meta = json.dumps({"out": enc}).encode()
            _write(path, len(meta).to_bytes(8, "little") + meta + bytes(exported.serialize()))
            self.source = "new"
        sizes = [len(jax.tree.leaves(a)) for a in args]
        starts = [sum(sizes[:i]) for i in range(len(args))]
        donated = tuple(j for i in self.donate for j in range(starts[i], starts[i] + sizes[i]))
        self.compiled = jax.jit(exported.call, donate_argnums=donated)
        self.device = jax.devices()[0]

    def __call__(self, *args: Any) -> Any:
        leaves, in_tree = jax.tree.flatten(args)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):  # inside another jit: part of its program
            return self.fn(*args)
        if not self.source:
            self._prepare(args)
        if self.compiled is None:
            return self.plain(*args)
        if in_tree != self.in_tree:
            raise TypeError(f"{self.name}: called with a tree unlike its first call's: {in_tree} vs {self.in_tree}")
        # the same device (placement) on every call, so that XLA sees one signature and compiles once
        leaves = [x if getattr(x, "committed", False) else jax.device_put(x, self.device) for x in leaves]
        return jax.tree.unflatten(self.out_tree, self.compiled(*leaves))


def jit(fn: Callable, name: str, key: str | None, donate_argnums: Sequence[int] = ()) -> Callable:
    """``jax.jit(fn, donate_argnums=...)``, with its tracing and lowering saved between processes under
    ``name`` and ``key`` (see the module's docstring). ``key=None``, the compilation cache switched off
    (``PROXRL_JAX_CACHE=``), a tree of other node types than dicts, lists, tuples and named tuples, or a
    function :mod:`jax.export` cannot take: the plain ``jax.jit``. ``key`` must hold everything ``fn`` is built
    from that is not an argument.

    Every call must pass arguments of the first call's tree, shapes and dtypes (as the trainer's do)."""
    if key is None:
        return jax.jit(fn, donate_argnums=tuple(donate_argnums))
    return _Saved(fn, name, key, donate_argnums)
