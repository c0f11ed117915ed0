"""What is in vtolpc's two caches, and clearing them (``vtolpc cache info | clear``).

The caches (:mod:`vtolpc.cache`):

* ``kernels``: the native engine's compiled kernels (:func:`vtolpc.cache.native_cache_dir`), an
  entry being a kernel and its SHA-256 record, bounded by ``$VTOLPC_NATIVE_CACHE_MAX_MB``
  (:mod:`vtolpc.engines.kernel_cache`);
* ``jax``: JAX's persistent compilation cache (:func:`vtolpc.cache.cache_dir`), an entry being a
  ``<key>-cache`` file (with its ``<key>-atime`` companion), bounded only by JAX's own
  ``jax_compilation_cache_max_size`` (unbounded by default).

Clearing removes only those files: the JAX directory may be ``$VTOLPC_CACHE_DIR`` itself, which
also holds ``native/`` and possibly files of the user's. A directory that belongs to another user
is refused (:func:`vtolpc.engines.toolchain.check_owned`); temporaries of a write in progress stay.
This module sits above :mod:`vtolpc.cache` and the engines, which do not import it.
"""

from __future__ import annotations

from pathlib import Path

import jax

from vtolpc.cache import cache_dir, native_cache_dir
from vtolpc.engines import kernel_cache
from vtolpc.engines.toolchain import check_owned

__all__ = ["CACHES", "cache_info", "clear_cache"]

CACHES = ("kernels", "jax")
_JAX_SUFFIXES = ("-cache", "-atime")  # jax._src.lru_cache: an entry and its access time


def _jax_files(directory: Path) -> list[Path]:
    try:
        return sorted(p for p in directory.iterdir() if p.is_file() and p.name.endswith(_JAX_SUFFIXES))
    except FileNotFoundError:
        return []


def _directories() -> dict:
    return {"kernels": native_cache_dir(), "jax": cache_dir()}


def _path(directory: Path | None) -> str | None:
    return None if directory is None else str(directory)


def _jax_bound() -> int | None:
    size = int(jax.config.jax_compilation_cache_max_size)
    return size if size >= 0 else None


def _kernels_info(directory: Path | None) -> dict:
    found = kernel_cache.entries(directory) if directory is not None else []
    return {
        "path": _path(directory),
        "entries": len(found),
        "bytes": sum(e.size for e in found),
        "max_bytes": kernel_cache.max_bytes(),
    }


def _jax_info(directory: Path | None) -> dict:
    files = _jax_files(directory) if directory is not None else []
    return {
        "path": _path(directory),
        "entries": sum(p.name.endswith(_JAX_SUFFIXES[0]) for p in files),
        "bytes": sum(p.stat().st_size for p in files),
        "max_bytes": _jax_bound(),
    }


def cache_info() -> dict:
    """Where each cache is, how many entries it holds, their total size and its bound.

    Returns
    -------
    dict
        ``{"kernels": {...}, "jax": {...}}``, each with ``path`` (``None`` when the cache is off,
        ``VTOLPC_CACHE_DIR=off``), ``entries``, ``bytes`` and ``max_bytes`` (``None``: unbounded).

    Raises
    ------
    ValueError
        When ``$VTOLPC_NATIVE_CACHE_MAX_MB`` is not a non-negative number.
    """
    dirs = _directories()
    return {"kernels": _kernels_info(dirs["kernels"]), "jax": _jax_info(dirs["jax"])}


def _clear_jax(directory: Path) -> list[Path]:
    files = _jax_files(directory)
    for path in files:
        path.unlink(missing_ok=True)
    return files


_CLEAR = {"kernels": kernel_cache.clear, "jax": _clear_jax}


def _refuse_foreign(directory: Path, name: str) -> bool:
    """Whether ``directory`` exists; :class:`~vtolpc.engines.toolchain.UnsafeKernelCache` when
    it is not a directory of this user."""
    if not directory.exists():
        return False
    check_owned(directory, what=f"the {name} cache", so="it is not cleared")
    return True


def clear_cache(which: str = "all") -> dict[str, dict]:
    """Remove the entries of one cache or both.

    Parameters
    ----------
    which : {"all", "kernels", "jax"}
        The cache to clear.

    Returns
    -------
    dict
        For each cache cleared, its ``path`` (``None`` when off) and the files ``removed`` (none
        for a cache that is off or absent).

    Raises
    ------
    ValueError
        For another ``which``.
    vtolpc.engines.toolchain.UnsafeKernelCache
        When a cache directory belongs to another user (nothing is removed then).
    """
    if which not in ("all", *CACHES):
        raise ValueError(f"which must be 'all', 'kernels' or 'jax', got {which!r}.")
    chosen = CACHES if which == "all" else (which,)
    dirs = _directories()
    present = {name: dirs[name] is not None and _refuse_foreign(dirs[name], name) for name in chosen}
    return {
        name: {
            "path": _path(dirs[name]),
            "removed": _CLEAR[name](dirs[name]) if present[name] else [],
        }
        for name in chosen
    }
