"""The size bound of the native kernel cache: least-recently-used eviction.

An entry of the cache (:mod:`vtolpc.engines.toolchain`) is a pair of files: a kernel
``loop-<key>.so`` and its SHA-256 record ``loop-<key>.sha256``. The pairs are listed, measured and
removed together, never one file without the other. The last use of an entry is its kernel's
modification time, which :func:`touch` sets on every load (access times are unreliable: file
systems are often mounted ``noatime`` or ``relatime``).

After each build the cache is held to ``$VTOLPC_NATIVE_CACHE_MAX_MB`` megabytes (2^20 bytes,
:data:`DEFAULT_MAX_MB` by default) by :func:`evict`, least recently used first. Files another
process is writing are left alone: the temporaries of an atomic write (``.loop-<key>.so.XXXX.tmp``,
hidden, see :func:`vtolpc.engines.toolchain.load_kernel`) and a kernel whose record is not yet
written. This module uses only the standard library.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "MAX_MB_ENV",
    "DEFAULT_MAX_MB",
    "Entry",
    "max_bytes",
    "entries",
    "touch",
    "evict",
    "clear",
]

MAX_MB_ENV = "VTOLPC_NATIVE_CACHE_MAX_MB"
DEFAULT_MAX_MB = 512.0
_MB = 2**20
_KERNEL_SUFFIX = ".so"
_RECORD_SUFFIX = ".sha256"


@dataclass(frozen=True)
class Entry:
    """One cached kernel: its files, their size together (bytes) and its last use (epoch s)."""

    kernel: Path
    record: Path
    size: int
    used: float


def max_bytes() -> int:
    """The bound of the kernel cache in bytes, from ``$VTOLPC_NATIVE_CACHE_MAX_MB``.

    Returns
    -------
    int
        ``MAX_MB * 2**20``; :data:`DEFAULT_MAX_MB` when the variable is unset or empty.

    Raises
    ------
    ValueError
        When the variable is not a finite number or is negative (one line, naming it).
    """
    raw = os.environ.get(MAX_MB_ENV, "").strip()
    if not raw:
        return int(DEFAULT_MAX_MB * _MB)
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(
            f"{MAX_MB_ENV} must be a non-negative number of megabytes, got {raw!r}; unset it for {DEFAULT_MAX_MB:g} MB."
        )
    return int(value * _MB)


def _is_entry_file(path: Path) -> bool:
    # "loop-<key>.so" / "loop-<key>.sha256"; a temporary of an atomic write is hidden (".loop-...tmp").
    return path.name.startswith("loop-") and path.suffix in (_KERNEL_SUFFIX, _RECORD_SUFFIX)


def entries(directory) -> list[Entry]:
    """The complete entries (kernel and record both present) of ``directory``, least recently used first.

    A missing directory has none. A kernel without its record (being written by another process,
    or left by an interrupted build) is not an entry; neither is a temporary file.
    """
    found = []
    try:
        kernels = sorted(Path(directory).glob(f"loop-*{_KERNEL_SUFFIX}"))
    except OSError:
        return []
    for kernel in kernels:
        record = kernel.with_suffix(_RECORD_SUFFIX)
        try:
            st_kernel, st_record = kernel.stat(), record.stat()
        except OSError:  # not yet recorded, or removed meanwhile
            continue
        found.append(Entry(kernel, record, st_kernel.st_size + st_record.st_size, st_kernel.st_mtime))
    found.sort(key=lambda e: (e.used, e.kernel.name))
    return found


def touch(kernel) -> None:
    """Mark ``kernel`` as used now (its modification time); a failure is ignored (the bound is a hint)."""
    try:
        os.utime(kernel)
    except OSError:
        pass


def _remove(entry: Entry) -> None:
    # The kernel first: a record left alone by a crash makes the next load rebuild, silently.
    entry.kernel.unlink(missing_ok=True)
    entry.record.unlink(missing_ok=True)


def evict(directory, max_bytes: int, keep=()) -> list[Path]:
    """Remove the least recently used entries of ``directory`` until they total at most ``max_bytes``.

    Parameters
    ----------
    directory : path-like
        The kernel cache directory.
    max_bytes : int
        The bound (bytes), e.g. :func:`max_bytes`.
    keep : iterable of path-like, optional
        Kernels never removed (the one just built, about to be loaded), even when they alone
        exceed the bound.

    Returns
    -------
    list of Path
        The kernels removed (each with its record), least recently used first.
    """
    if max_bytes < 0:
        raise ValueError(f"max_bytes must be non-negative, got {max_bytes}.")
    keep = {Path(k) for k in keep}
    found = entries(directory)
    total = sum(e.size for e in found)
    removed = []
    for entry in found:
        if total <= max_bytes:
            break
        if entry.kernel in keep:
            continue
        _remove(entry)
        total -= entry.size
        removed.append(entry.kernel)
    return removed


def clear(directory) -> list[Path]:
    """Remove every kernel and record of ``directory`` (a stray one too), and the warm-start
    entries of ``directory/warm`` (:mod:`vtolpc.engines.warm`); temporaries stay.

    Returns
    -------
    list of Path
        The files removed, in name order.
    """
    try:
        files = sorted(p for p in Path(directory).iterdir() if _is_entry_file(p))
    except FileNotFoundError:
        return []
    try:
        files += sorted(p for p in (Path(directory) / "warm").iterdir() if p.suffix in (".pkl", _RECORD_SUFFIX))
    except FileNotFoundError:
        pass
    for path in files:
        path.unlink(missing_ok=True)
    return files
