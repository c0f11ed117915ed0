"""The run directory of ``vtolpc verify``: results are never lost, never half-written, never shared.

:func:`vtolpc.verify.run.run_verify` keeps its results in one folder (``manifest.json``,
``chunks/``, ``summary.json``, ``samples.csv``, the comparison files). This module holds the rules
that make that folder safe:

* **Atomic writes** (:func:`write_atomic`): every file is written to a temporary file in the same
  folder, flushed to disk, then renamed over its name (``os.replace``), so a reader (or a resumed
  run after a kill) sees the old file or the new one, never a part.
* **Checksummed chunks** (:func:`save_chunk`, :func:`load_chunk`): a chunk file records the
  SHA-256 of its arrays (names, dtypes, shapes and bytes); a file that cannot be read, lacks the
  checksum, does not match it or covers other samples is reported with a warning naming it and
  recomputed, never trusted.
* **One run per folder** (:class:`RunLock`): ``DIR/.lock`` is held with a non-blocking
  ``fcntl.flock`` for the whole run and released on exit (exceptions included; the kernel also
  releases it when the process dies), so a second concurrent run into the folder is refused.
* **No silent overwrite** (:func:`check_destination`): a folder holding another run's results is
  written into only with ``resume`` (continue the same run) or ``overwrite`` (replace it, which
  removes those results first with :func:`clear_results`).
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import secrets
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = [
    "OutputDirectoryError",
    "RunLock",
    "write_atomic",
    "save_chunk",
    "load_chunk",
    "chunk_sha256",
    "existing_results",
    "check_destination",
    "check_contents",
    "clear_results",
    "remove_stale_temporaries",
    "report_dirs",
    "samples_files",
    "MANIFEST",
    "REPORT_FILES",
]

MANIFEST = "manifest.json"
REPORT_FILES = ("summary.json", "samples.csv", "comparison.md", "comparison.csv")
"""Files of a finished run's report, at the top of the folder (and, per controller, ``DIR/<name>/``)."""
_CHECKSUM_KEY = "sha256"
_TMP_SUFFIX = ".tmp"


class OutputDirectoryError(ValueError):
    """The output folder cannot be used as asked (busy, holds another run, nothing to resume)."""


# ----------------------------------------------------------------------------- atomic writes
def write_atomic(path, write: Callable[[Path], object]) -> None:
    """Write ``path`` all at once: ``write(tmp)`` fills a temporary file of the same folder, which
    is flushed to disk and renamed over ``path`` (``os.replace``, atomic on POSIX).

    On any exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    while True:  # a fresh name; created with the usual permissions (0o666 less the umask)
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}{_TMP_SUFFIX}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            break
        except FileExistsError:  # pragma: no cover - 48 random bits
            continue
    try:
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def remove_stale_temporaries(out_dir) -> None:
    """Remove the temporary files :func:`write_atomic` left in the run folder ``out_dir`` when a
    process was killed mid-write (only those of the run's own files; call with the run's lock
    held, so that no other writer is active)."""
    out_dir = Path(out_dir)
    names = _manifest_controllers(out_dir)
    folders = {out_dir, *report_dirs(out_dir, names).values()} if names else {out_dir}
    stale = [p for d in folders for n in (MANIFEST, *REPORT_FILES) for p in d.glob(f".{n}.*{_TMP_SUFFIX}")]
    if (out_dir / "chunks").is_dir():
        stale += list((out_dir / "chunks").rglob(f".chunk_*.npz.*{_TMP_SUFFIX}"))
    for p in stale:
        p.unlink(missing_ok=True)


# ----------------------------------------------------------------------------- chunks
def chunk_sha256(arrays: dict) -> str:
    """SHA-256 of named arrays: every name (sorted), dtype, shape and bytes."""
    h = hashlib.sha256()
    for key in sorted(arrays):
        a = np.asarray(arrays[key])
        h.update(json.dumps([key, a.dtype.str, list(a.shape)]).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def save_chunk(path, arrays: dict) -> None:
    """Write one chunk's arrays to ``path`` (``.npz``) atomically, with their :func:`chunk_sha256`."""
    if _CHECKSUM_KEY in arrays:
        raise ValueError(f"a chunk array may not be named {_CHECKSUM_KEY!r} (it holds the checksum).")
    digest = chunk_sha256(arrays)

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **arrays, **{_CHECKSUM_KEY: np.asarray(digest)})

    write_atomic(path, write)


def load_chunk(path, lo: int, hi: int) -> dict | None:
    """The arrays of the chunk file ``path`` covering samples ``lo:hi``, or ``None`` when it is
    missing or cannot be trusted (unreadable, truncated, no or wrong checksum, other samples): a
    ``RuntimeWarning`` then names the file and why, and the chunk is to be recomputed."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        return _distrust(path, f"it cannot be read ({type(exc).__name__}: {exc})")
    recorded = arrays.pop(_CHECKSUM_KEY, None)
    if recorded is None:
        return _distrust(path, "it has no checksum")
    if str(recorded) != chunk_sha256(arrays):
        return _distrust(path, "its arrays do not match their SHA-256 checksum")
    if (int(arrays.get("lo", -1)), int(arrays.get("hi", -1))) != (lo, hi):
        return _distrust(path, f"it does not hold the samples {lo}:{hi}")
    return arrays


def _distrust(path: Path, why: str) -> dict | None:
    """Warn that the chunk file ``path`` is not trusted (``why``); ``None``, the missing chunk."""
    warnings.warn(f"verify: recomputing the chunk {path}: {why}.", RuntimeWarning, stacklevel=3)
    return None


# ----------------------------------------------------------------------------- the folder
class RunLock:
    """Hold ``DIR/.lock`` (exclusive, non-blocking ``fcntl.flock``) while a run writes into ``DIR``.

    A context manager: entering raises :class:`OutputDirectoryError` when another process holds
    the lock; leaving releases it (also on an exception). The lock file itself stays (deleting it
    would let two runs lock two different files of the same name).
    """

    NAME = ".lock"

    def __init__(self, out_dir):
        self.out_dir = Path(out_dir)
        self.path = self.out_dir / self.NAME
        self._fd: int | None = None

    def __enter__(self) -> RunLock:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputDirectoryError(
                f"{self.out_dir} is in use by another verify run (it holds {self.path}); "
                "wait for that run to finish or choose another --out."
            ) from None
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def _manifest_controllers(out_dir: Path) -> list:
    """The controller names of the manifest in ``out_dir`` (empty when there is none readable)."""
    try:
        names = json.loads((out_dir / MANIFEST).read_text()).get("controllers", [])
    except (OSError, ValueError, AttributeError):
        return []
    return [n for n in names if isinstance(n, str) and n and "/" not in n and not n.startswith(".")]


def report_dirs(out_dir, names) -> dict:
    """``{name: folder}`` of each controller's ``summary.json`` and ``samples.csv``: ``out_dir``
    itself for one controller, ``out_dir/<name>`` for each of several."""
    out_dir = Path(out_dir)
    names = list(names)
    return {names[0]: out_dir} if len(names) == 1 else {name: out_dir / name for name in names}


def samples_files(out_dir) -> dict:
    """``{controller name: samples.csv}`` of the finished run in ``out_dir`` (names from its manifest).

    Raises :class:`OutputDirectoryError` when the folder holds no finished run.
    """
    out_dir = Path(out_dir)
    names = _manifest_controllers(out_dir)
    files = {name: d / REPORT_FILES[1] for name, d in report_dirs(out_dir, names).items()} if names else {}
    if not files or not all(p.is_file() for p in files.values()):
        raise OutputDirectoryError(
            f"{str(out_dir)!r} holds no finished verify run (no {MANIFEST} or {REPORT_FILES[1]}); "
            "finish it with vtolpc verify --resume."
        )
    return files


def existing_results(out_dir) -> list:
    """The files of a verify run already in ``out_dir``: its manifest, chunk files and report
    files (top level and, for the controllers its manifest names, ``DIR/<name>/``)."""
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        return []
    found = [out_dir / n for n in (MANIFEST, *REPORT_FILES)]
    names = _manifest_controllers(out_dir)
    if len(names) > 1:
        found += [d / n for d in report_dirs(out_dir, names).values() for n in REPORT_FILES[:2]]
    found = [p for p in found if p.is_file()]
    chunks = out_dir / "chunks"
    if chunks.is_dir():
        found += sorted(chunks.rglob("chunk_*.npz"))
    return found


def check_destination(out_dir, *, resume: bool, overwrite: bool) -> None:
    """Refuse to start a run in ``out_dir`` that would lose results (:class:`OutputDirectoryError`).

    * ``resume`` and ``overwrite`` exclude each other;
    * no other run may hold the folder's lock (:class:`RunLock`);
    * ``resume`` needs the folder's ``manifest.json`` (the run to continue);
    * otherwise the folder must hold no run's results, unless ``overwrite``.

    Call :func:`check_contents` instead while holding the lock.
    """
    out_dir = Path(out_dir)
    _check_flags(out_dir, resume, overwrite)
    if (out_dir / RunLock.NAME).exists():
        with RunLock(out_dir):  # refuse now if a run holds the folder
            pass
    check_contents(out_dir, resume=resume, overwrite=overwrite)


def _check_flags(out_dir: Path, resume: bool, overwrite: bool) -> None:
    if resume and overwrite:
        raise OutputDirectoryError("--resume continues the run in --out and --overwrite replaces it: give one of them.")
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputDirectoryError(f"--out {str(out_dir)!r} is not a directory.")


def check_contents(out_dir, *, resume: bool, overwrite: bool) -> None:
    """:func:`check_destination` but for the lock (for the run that holds it)."""
    out_dir = Path(out_dir)
    _check_flags(out_dir, resume, overwrite)
    if resume:
        if not (out_dir / MANIFEST).is_file():
            raise OutputDirectoryError(
                f"--resume: {str(out_dir)!r} holds no verify run (no {MANIFEST}); run without --resume to start one."
            )
        return
    if not overwrite:
        found = existing_results(out_dir)
        if found:
            raise OutputDirectoryError(
                f"{str(out_dir)!r} holds the results of another verify run ({len(found)} file(s), e.g. "
                f"{found[0].relative_to(out_dir)}): continue that run with --resume (same settings) "
                "or replace it with --overwrite."
            )


def clear_results(out_dir) -> None:
    """Remove the results :func:`existing_results` finds in ``out_dir`` (before replacing a run),
    the manifest last (until it goes, the folder still reads as a run)."""
    out_dir = Path(out_dir)
    for p in sorted(existing_results(out_dir), key=lambda p: p.name == MANIFEST):
        p.unlink(missing_ok=True)
