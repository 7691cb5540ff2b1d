"""JAX settings proxrl applies when it is imported (before any JAX array exists)."""

from __future__ import annotations

import functools
import hashlib
import os
import re
from pathlib import Path

import jax

__all__ = ["configure_jax", "default_cache_dir", "init_lapack"]


def default_cache_dir() -> Path:
    """``~/.cache/proxrl/jax/<vendor>-<isa>-<hash>``: one folder per CPU kind.

    XLA compiles for the CPU it runs on, and JAX's cache key holds ``XLA_FLAGS`` but not the CPU, so a home
    folder shared by machines of different CPUs (a cluster's network home) would hand AVX-512 code to an
    AVX2 machine. The folder's name is the CPU's vendor, its highest vector instruction set and a hash of
    its model and flags (:func:`proxrl.provenance.machine`)."""
    from proxrl.provenance import machine

    m = machine()
    digest = hashlib.sha256(f"{m['arch']} {m['cpu']} {m['flags']}".encode()).hexdigest()[:10]
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", f"{m['vendor']}-{m['isa']}-{digest}")
    return Path.home() / ".cache" / "proxrl" / "jax" / name


def configure_jax() -> None:
    """Synchronous CPU dispatch and a persistent compilation cache.

    * ``jax_cpu_enable_async_dispatch = False`` cuts each small jitted call (the rollout's policy
      call per vector step) from ~55 us to ~23 us on this machine. JAX reads it when its CPU
      backend starts, so it must be set before the first array is made: proxrl does it at import.
      ``PROXRL_ASYNC_DISPATCH=1`` keeps JAX's default.
    * The persistent compilation cache (``$PROXRL_JAX_CACHE``, default :func:`default_cache_dir`, one
      folder per CPU kind; empty disables it) lets later processes skip every XLA compile: the update
      phase, the rollout's policy call, and the ~60 small executables (parameter init, key splits, tree
      maps) that each compile in well under a second. JAX caches only compiles longer than
      ``jax_persistent_cache_min_compile_time_secs``; at 0.5 s those small ones (7.7 s together on a
      loaded 2-core machine) were compiled again by every process, so the threshold is 0 (the cache of
      a Hopper run is about 0.6 MB). ``tests/test_compile_cache.py`` checks that a second identical run
      compiles nothing. Its ``programs`` subfolder holds :mod:`proxrl.aot`'s saved programs (the update
      and the initial state, traced and lowered once).
    """
    if os.environ.get("PROXRL_ASYNC_DISPATCH", "") != "1":
        jax.config.update("jax_cpu_enable_async_dispatch", False)
    cache = os.environ.get("PROXRL_JAX_CACHE", str(default_cache_dir()))
    if cache and jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


@functools.cache
def init_lapack() -> None:
    """Give jaxlib's CPU LAPACK kernels their function pointers now, importing only the two modules that hold them.

    jaxlib takes LAPACK from SciPy: the first LAPACK call of a process (the QR of the orthogonal
    initialisation, in every proxrl run) makes it import ``scipy.linalg.cython_blas`` and ``cython_lapack``,
    and importing those runs ``scipy/linalg/__init__.py``, which imports most of SciPy and NumPy's f2py,
    strings and polynomial modules: 0.3-0.45 s of a 4.4 s warm start on the 2-core machine (issue 36). Here
    the two extension modules are loaded under a stand-in ``scipy.linalg`` package that runs no ``__init__``,
    jaxlib reads their pointers (``jaxlib.cpu._lapack.initialize``), and the stand-in and both modules are
    then removed from ``sys.modules``, so that a later ``import scipy.linalg`` is the full, ordinary one.
    Where anything of this is missing (another jaxlib, no SciPy), nothing is done and jaxlib imports SciPy
    itself, as before. Once per process, called where the learner is built (:func:`proxrl.learner.build_learner`;
    ``proxrl eval`` needs no LAPACK); ``tests/test_compile_cache.py`` checks JAX's QR and SciPy after it."""
    import importlib.util
    import sys

    names = ("scipy.linalg", "scipy.linalg.cython_blas", "scipy.linalg.cython_lapack")
    if names[0] in sys.modules:  # SciPy's linalg is loaded already: jaxlib finds it there
        return
    try:
        import scipy
        from jaxlib.cpu import _lapack

        spec = importlib.util.find_spec(names[0])
        if spec is None or not hasattr(_lapack, "initialize"):
            return
        sys.modules[names[0]] = importlib.util.module_from_spec(spec)
        try:
            _lapack.initialize()
        finally:
            for name in names:
                sys.modules.pop(name, None)
            if "linalg" in vars(scipy) and not hasattr(vars(scipy)["linalg"], "qr"):
                del scipy.linalg  # the stand-in, if the import of its submodules bound it (SciPy's module
                # __getattr__ imports a missing submodule in full, so only its __dict__ is read here)
    except Exception:  # noqa: BLE001 - an optimisation only: jaxlib imports SciPy itself when it needs it
        return
