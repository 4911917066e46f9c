"""JAX configuration used by jaxdrum: float64 and the persistent compilation cache."""

from __future__ import annotations

import os
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

_CACHE_ENABLED: str | None = None


def default_cache_dir() -> Path:
    """Directory of the persistent XLA compilation cache (``$JAXDRUM_CACHE_DIR`` or ~/.cache/jaxdrum/xla)."""
    env = os.environ.get("JAXDRUM_CACHE_DIR")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "jaxdrum" / "xla"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path:
    """Enable JAX's persistent compilation cache so that a second process skips XLA compiles.

    Every compiled program is cached (no minimum compile time or size). Safe to call more than once.
    Returns the cache directory.
    """
    global _CACHE_ENABLED
    cache = Path(path) if path is not None else default_cache_dir()
    if _CACHE_ENABLED == str(cache):
        return cache
    cache.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(cache))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    _CACHE_ENABLED = str(cache)
    return cache


def enabled_cache_dir() -> str | None:
    """The compilation-cache directory ``enable_compilation_cache`` enabled in this process, or None."""
    return _CACHE_ENABLED
