"""JAX's persistent compilation cache for the command-line tool.

Compiling the closed-loop simulator takes seconds; the persistent cache stores the compiled
executables on disk so that running the same command again skips XLA compilation (only the
Python tracing and lowering remain). The cache lives in

* ``$VTOLPC_CACHE_DIR`` when set (``off`` or ``none`` disables the cache),
* else ``$XDG_CACHE_HOME/vtolpc/jax``,
* else ``~/.cache/vtolpc/jax``.

``VTOLPC_JAX_CACHE=off`` leaves JAX's cache off while keeping the native engine's kernel cache
(the test suite does this: jaxlib 0.10 can crash while writing an executable to the cache on
some AVX-512 CPUs, and a suite that compiles each program once per process gains little from it).

The native engine's compiled kernels live beside it (:func:`native_cache_dir`).

Every compilation is cached (``jax_persistent_cache_min_compile_time_secs = 0`` and no
minimum entry size). :func:`enable_compilation_cache` must be called before the first
compilation it should apply to; :func:`compilation_cache_disabled` turns it off temporarily
(used by the benchmark to time a cold compile).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import jax

__all__ = [
    "ENV_VAR",
    "JAX_ENV_VAR",
    "cache_dir",
    "native_cache_dir",
    "enable_compilation_cache",
    "compilation_cache_disabled",
]

ENV_VAR = "VTOLPC_CACHE_DIR"
JAX_ENV_VAR = "VTOLPC_JAX_CACHE"
_DISABLED = ("off", "none", "disabled")
_JAX_OFF = ("off", "none", "disabled", "0", "false", "no")


def cache_dir() -> Path | None:
    """The cache directory from the environment (``None`` when ``VTOLPC_CACHE_DIR=off``)."""
    override = os.environ.get(ENV_VAR, "").strip()
    if override:
        if override.lower() in _DISABLED:
            return None
        return Path(override).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "vtolpc" / "jax"


def native_cache_dir() -> Path | None:
    """Where the native engine keeps its compiled kernels (:mod:`vtolpc.engines.toolchain`).

    ``$VTOLPC_CACHE_DIR/native`` when that is set, else ``native`` beside the JAX cache
    (``~/.cache/vtolpc/native``); ``None`` with the cache off (the engine then uses a private
    temporary directory of the process).
    """
    override = os.environ.get(ENV_VAR, "").strip()
    base = cache_dir()
    if base is None:
        return None
    return base / "native" if override else base.parent / "native"


def _reset() -> None:
    # JAX decides once per process whether the cache is used (at the first compilation) and
    # latches the answer; resetting makes it look at the configuration again.
    try:
        from jax.experimental.compilation_cache import compilation_cache as cc

        cc.reset_cache()
    except Exception:  # pragma: no cover - private-ish API moved
        pass


def enable_compilation_cache(path=None) -> Path | None:
    """Turn on JAX's persistent compilation cache; returns its directory.

    Parameters
    ----------
    path : path-like, optional
        The directory; defaults to :func:`cache_dir`.

    Returns
    -------
    Path or None
        ``None`` (and the cache left off) when disabled by ``VTOLPC_CACHE_DIR=off`` (or, for the
        default directory, ``VTOLPC_JAX_CACHE=off``) or when the directory cannot be created: the
        cache is an optimisation, never a reason to fail.
    """
    if path is None and os.environ.get(JAX_ENV_VAR, "").strip().lower() in _JAX_OFF:
        return None
    path = cache_dir() if path is None else Path(path).expanduser()
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if not os.access(path, os.W_OK | os.X_OK):
        return None
    path = path.resolve()
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    # JAX treats 0 as "use the backend default" (currently 0 as well); -1 means no minimum.
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    _reset()
    return path


@contextlib.contextmanager
def compilation_cache_disabled():
    """Context in which compilations neither read nor write the persistent cache."""
    previous = bool(jax.config.jax_enable_compilation_cache)
    jax.config.update("jax_enable_compilation_cache", False)
    _reset()
    try:
        yield
    finally:
        jax.config.update("jax_enable_compilation_cache", previous)
        _reset()
