"""JAX settings proxrl applies when it is imported (before any JAX array exists)."""

from __future__ import annotations

import os
from pathlib import Path

import jax

__all__ = ["configure_jax"]


def configure_jax() -> None:
    """Synchronous CPU dispatch and a persistent compilation cache.

    * ``jax_cpu_enable_async_dispatch = False`` cuts each small jitted call (the rollout's policy
      call per vector step) from ~55 us to ~23 us on this machine. JAX reads it when its CPU
      backend starts, so it must be set before the first array is made: proxrl does it at import.
      ``PROXRL_ASYNC_DISPATCH=1`` keeps JAX's default.
    * The persistent compilation cache (``$PROXRL_JAX_CACHE``, default ``~/.cache/proxrl/jax``;
      empty disables it) lets later processes skip every XLA compile: the update phase and the rollout's
      policy call, and also the ~60 small executables (parameter init, key splits, tree maps) that each
      compile in well under a second. JAX caches only compiles longer than
      ``jax_persistent_cache_min_compile_time_secs``; at 0.5 s those small ones (7.7 s together on a
      loaded 2-core machine) were compiled again by every process, so the threshold is 0 (the cache of
      a Hopper run is about 0.6 MB). ``tests/test_compile_cache.py`` checks that a second identical run
      compiles nothing.
    """
    if os.environ.get("PROXRL_ASYNC_DISPATCH", "") != "1":
        jax.config.update("jax_cpu_enable_async_dispatch", False)
    cache = os.environ.get("PROXRL_JAX_CACHE", str(Path.home() / ".cache" / "proxrl" / "jax"))
    if cache and jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
