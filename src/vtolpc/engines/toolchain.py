"""The C++ toolchain of the native engine: compiler discovery, flags, builds and the kernel cache.

A kernel is compiled with the system's C++ compiler (``$CXX``, else ``g++``, ``c++`` or
``clang++``) into a cache directory (:func:`vtolpc.cache.native_cache_dir`), under a name keyed
by its source, the flags, the compiler and its ``--version``, and the CPU; it is loaded with
:mod:`ctypes` (:func:`load_kernel`). Loading a shared library runs its code, so the cache is
held to a loader's standard:

* the directory is private: created with mode 0700, and refused (:class:`UnsafeKernelCache`)
  when it belongs to another user or is writable by group or others; with
  ``VTOLPC_CACHE_DIR=off``, a fresh private directory of this process
  (:func:`tempfile.mkdtemp`, removed at exit);
* a build goes to a temporary file in that directory and is renamed into place
  (:func:`os.replace`), so no one loads a half-written kernel; its SHA-256 is recorded beside it
  (``loop-<key>.sha256``, written the same way), and a kernel is loaded only when its SHA-256
  still matches the record; otherwise it is rebuilt, with a warning;
* the compiler runs with ``-Wall`` (its warnings are re-issued as :class:`CompilerWarning`;
  ``VTOLPC_CXX_WERROR=1`` adds ``-Werror``), within a time limit (``VTOLPC_CXX_TIMEOUT``
  seconds, 120 by default), and with floating-point contraction pinned on
  (``-ffp-contract=fast``: the compiler may fuse a multiply and an add into one FMA, rounded
  once). That is the one place the kernel rounds differently from XLA's CPU code: measured over
  every registered controller, native and XLA summaries differ by at most 2e-12 (1.6e-12 with
  contraction off), and the tests hold them to 1e-9; contraction off costs about 10 % of the
  batch throughput. Its temporary directories are removed whether it succeeds or fails.

The kernel's instruction set and lane width follow the machine (:func:`kernel_target`):
AVX-512 (``avx512f`` in ``/proc/cpuinfo``) gives 8 float64 / 16 float32 lanes and libmvec's
AVX-512 functions (``_ZGVeN8v_tanh``), AVX2 4 / 8 lanes and its AVX2 functions
(``_ZGVdN4v_tanh``), anything else a generic path: 16-byte GCC vectors (2 / 4 lanes) compiled
for the baseline of the architecture (no ``-march=native``) and the scalar libm.
``VTOLPC_NATIVE_ISA=generic|avx2|avx512`` forces one (an error if this machine cannot run it).
The ISA, the lane width and the flags are part of the kernel's cache key and of its record.
"""

from __future__ import annotations

import atexit
import contextlib
import contextvars
import ctypes
import hashlib
import os
import platform
import shutil
import stat
import subprocess
import tempfile
import threading
import warnings
from pathlib import Path

import numpy as np

from vtolpc.cache import native_cache_dir
from vtolpc.engines import kernel_cache
from vtolpc.engines.errors import NativeUnsupported

__all__ = [
    "TIMEOUT_ENV",
    "WERROR_ENV",
    "ISAS",
    "ISA_ENV",
    "CompilerWarning",
    "UnsafeKernelCache",
    "build_cache_disabled",
    "check_owned",
    "check_private",
    "forced_isa",
    "kernel_target",
    "machine_isas",
    "selected_isa",
    "load_kernel",
    "native_available",
    "toolchain_info",
    "toolchain_record",
    "probe_record",
    "adopt_probes",
]

ISA_ENV = "VTOLPC_NATIVE_ISA"
ISAS = ("generic", "avx2", "avx512")
TIMEOUT_ENV = "VTOLPC_CXX_TIMEOUT"
WERROR_ENV = "VTOLPC_CXX_WERROR"
DEFAULT_TIMEOUT_S = 120.0
NO_COMPILER = "no C++ compiler found (set $CXX, or install g++)"

_CXXFLAGS = ("-O2", "-std=c++17", "-shared", "-fPIC", "-fno-math-errno", "-ffp-contract=fast", "-fwrapv", "-Wall")
_ISA_FLAGS = {"generic": (), "avx2": ("-march=native",), "avx512": ("-march=native",)}
_ISA_BYTES = {"generic": 16, "avx2": 32, "avx512": 64}  # the SIMD vector's size
_ISA_MVEC = {"generic": None, "avx2": "d", "avx512": "e"}  # glibc's vector-function ISA letter
_MVEC = ("-lmvec",)
_lock = threading.Lock()
_toolchain: dict = {}
_process_dir: list = []  # this process's private kernel directory, when the disk cache is off
_cold = contextvars.ContextVar("vtolpc_native_cold_build", default=False)


class UnsafeKernelCache(NativeUnsupported):
    """The kernel cache directory is not private (another user's, or writable by group or others)."""


class CompilerWarning(UserWarning):
    """The C++ compiler warned while building a native kernel, or a cached kernel was rebuilt."""


# ---------------------------------------------------------------------------------------------
# The compiler
# ---------------------------------------------------------------------------------------------
def _compiler() -> str | None:
    """``$CXX`` when set (``None`` if it names no executable: another compiler is not silently
    substituted), else the first of ``g++``, ``c++``, ``clang++`` on ``PATH``."""
    chosen = os.environ.get("CXX", "").strip()
    for cand in (chosen,) if chosen else ("g++", "c++", "clang++"):
        if shutil.which(cand):
            return shutil.which(cand)
    return None


def _no_compiler() -> str:
    """Why :func:`_compiler` found none."""
    chosen = os.environ.get("CXX", "").strip()
    if chosen:
        return (
            f"$CXX ({chosen}) is not an executable; set CXX to a C++ compiler, or unset it to use g++, c++ or clang++"
        )
    return NO_COMPILER


def _timeout_s() -> float:
    raw = os.environ.get(TIMEOUT_ENV, "").strip()
    if not raw:
        return DEFAULT_TIMEOUT_S
    try:
        value = float(raw)
    except ValueError:
        value = -1.0
    if not value > 0:
        raise ValueError(
            f"{TIMEOUT_ENV} must be a positive number of seconds, got {raw!r}; unset it for {DEFAULT_TIMEOUT_S:g} s."
        )
    return value


def _flags() -> list[str]:
    """The compiler's common flags: ``-Werror`` added when ``VTOLPC_CXX_WERROR`` is set (it does
    not change a kernel, so it is not part of the cache key)."""
    werror = os.environ.get(WERROR_ENV, "").strip().lower() not in ("", "0", "no", "false", "off")
    return [*_CXXFLAGS, *(["-Werror"] if werror else [])]


# ---------------------------------------------------------------------------------------------
# The instruction set and the lane width
# ---------------------------------------------------------------------------------------------
def _cpu_flags() -> frozenset:
    """The CPU's feature flags (``/proc/cpuinfo``), empty where it cannot be read."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    return frozenset(line.split(":", 1)[1].split())
    except OSError:  # pragma: no cover - not Linux
        pass
    return frozenset()


def machine_isas() -> tuple[str, ...]:
    """The kernel ISAs this machine runs, widest last (``generic`` always)."""
    flags = _cpu_flags() if platform.machine().lower() in ("x86_64", "amd64") else frozenset()
    isas = ["generic"]
    if {"avx2", "fma"} <= flags:
        isas.append("avx2")
        if {"avx512f", "avx512dq"} <= flags:
            isas.append("avx512")
    return tuple(isas)


def selected_isa() -> str:
    """The ISA of the kernels: ``VTOLPC_NATIVE_ISA`` when set, else the machine's widest.
    ``ValueError`` for an unknown name, or one this machine cannot run."""
    raw = os.environ.get(ISA_ENV, "").strip().lower()
    have = machine_isas()
    if not raw:
        return have[-1]
    if raw not in ISAS:
        raise ValueError(
            f"{ISA_ENV} must be one of {', '.join(ISAS)}, got {raw!r}; unset it to use this machine's widest."
        )
    if raw not in have:
        raise ValueError(
            f"{ISA_ENV}={raw}: this machine cannot run {raw} kernels (it runs {', '.join(have)}); unset it or choose one of those."
        )
    return raw


@contextlib.contextmanager
def forced_isa(isa: str):
    """Build kernels for ``isa`` inside this context (``VTOLPC_NATIVE_ISA`` set, then restored):
    ``vtolpc bench`` times the AVX2 width beside the machine's own."""
    saved = os.environ.get(ISA_ENV)
    os.environ[ISA_ENV] = isa
    try:
        selected_isa()  # the clear error, before anything is built
        yield
    finally:
        if saved is None:
            os.environ.pop(ISA_ENV, None)
        else:
            os.environ[ISA_ENV] = saved


def kernel_target(float_dtype, isa: str | None = None) -> dict:
    """How kernels of ``float_dtype`` are built: ``isa``, ``lanes`` (``L``), ``mvec`` (glibc's
    vector-function ISA letter, or ``None``: libmvec is not used) and the ISA's ``flags``.
    ``isa`` defaults to :func:`selected_isa`."""
    isa = selected_isa() if isa is None else isa
    lanes = _ISA_BYTES[isa] // np.dtype(float_dtype).itemsize
    mvec = _ISA_MVEC[isa] if _mvec_links(isa) else None
    return {"isa": isa, "lanes": lanes, "mvec": mvec, "flags": list(_ISA_FLAGS[isa])}


def _run_compiler(args: list[str], what: str) -> subprocess.CompletedProcess:
    timeout = _timeout_s()
    try:
        return subprocess.run(args, capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        raise NativeUnsupported(
            f"the C++ compiler {args[0]} did not finish {what} within {timeout:g} s; set {TIMEOUT_ENV} to allow longer (seconds)"
        ) from None
    except OSError as e:
        raise NativeUnsupported(f"the C++ compiler {args[0]} could not be run: {e}") from None


def _compile(source: str, out: Path, extra=()) -> None:
    """Compile ``source`` into the shared library ``out``; :class:`NativeUnsupported` if that fails.

    The source is written to a temporary directory, removed whatever happens; the compiler's
    warnings are re-issued as :class:`CompilerWarning`.
    """
    cxx = _compiler()
    if cxx is None:
        raise NativeUnsupported(_no_compiler())
    with tempfile.TemporaryDirectory(prefix="vtolpc-build-") as tmp:
        src = Path(tmp) / "kernel.cpp"
        src.write_text(source)
        r = _run_compiler([cxx, *_flags(), str(src), "-o", str(out), *extra], "a kernel")
    if r.returncode != 0:
        raise NativeUnsupported(f"the C++ compiler failed: {r.stderr[-2000:]}")
    if r.stderr.strip():
        warnings.warn(
            f"the C++ compiler warned building {out.name}: {r.stderr.strip()[-2000:]}", CompilerWarning, stacklevel=4
        )


def _version(cxx: str) -> str:
    r = _run_compiler([cxx, "--version"], "--version")
    return r.stdout.strip() if r.returncode == 0 else ""


_PROBE_MVEC = (
    "typedef float V __attribute__((vector_size(@B@)));\n"
    'extern "C" V _ZGV@X@N@L@v_tanhf(V);\n'
    'extern "C" float vtolpc_probe(float x) { V v = {x}; return _ZGV@X@N@L@v_tanhf(v)[0]; }\n'
)
_mvec_probed: dict = {}


def _mvec_links(isa: str) -> bool:
    """Whether glibc's vector math (libmvec) of ``isa`` links and computes ``tanh`` (probed once)."""
    letter = _ISA_MVEC[isa]
    if letter is None or not toolchain_info()["ok"]:
        return False
    with _lock:
        if isa not in _mvec_probed:
            nbytes = _ISA_BYTES[isa]
            src = _PROBE_MVEC.replace("@B@", str(nbytes)).replace("@X@", letter).replace("@L@", str(nbytes // 4))
            with tempfile.TemporaryDirectory(prefix="vtolpc-probe-") as tmp:
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", CompilerWarning)
                        _compile(src, Path(tmp) / "m.so", (*_ISA_FLAGS[isa], *_MVEC))
                    lib = ctypes.CDLL(str(Path(tmp) / "m.so"))
                    lib.vtolpc_probe.restype = ctypes.c_float
                    lib.vtolpc_probe.argtypes = [ctypes.c_float]
                    ok = bool(abs(lib.vtolpc_probe(0.5) - np.tanh(0.5)) < 1e-6)
                except (NativeUnsupported, OSError):
                    ok = False
            _mvec_probed[isa] = ok
        return _mvec_probed[isa]


def toolchain_info() -> dict:
    """The compiler (``cxx``, its ``version``) and whether it builds (``ok``, else ``why``);
    probed once per process."""
    with _lock:
        if _toolchain:
            return _toolchain
        cxx = _compiler()
        info = {"cxx": cxx, "version": "", "ok": False, "why": ""}
        if cxx is None:
            info["why"] = _no_compiler()
        else:
            with tempfile.TemporaryDirectory(prefix="vtolpc-probe-") as tmp:
                try:
                    info["version"] = _version(cxx)
                    _compile('extern "C" int vtolpc_probe() { return 1; }\n', Path(tmp) / "p.so")
                    info["ok"] = True
                except NativeUnsupported as e:
                    info["why"] = str(e)
        _toolchain.update(info)
        return _toolchain


def _identity() -> str | None:
    """What the probes of :func:`toolchain_info` and :func:`_mvec_links` depend on: the compiler
    (its resolved path, size and modification time), the C library and the CPU; ``None`` without
    a compiler."""
    cxx = _compiler()
    if cxx is None:
        return None
    try:
        real = os.path.realpath(cxx)
        st = os.stat(real)
    except OSError:
        return None
    return "|".join((real, str(st.st_size), str(st.st_mtime_ns), *platform.libc_ver(), _cpu_signature()))


def probe_record() -> dict:
    """The results of this process's toolchain probes, for :func:`adopt_probes` in a later process
    (kept with a warm-start entry, :mod:`vtolpc.engines.warm`): probing runs the compiler twice."""
    info = toolchain_info()
    with _lock:
        return {"identity": _identity(), "info": dict(info), "mvec": dict(_mvec_probed)}


def adopt_probes(record) -> bool:
    """Take the probe results of :func:`probe_record` when they are of this very toolchain (the
    same compiler file, C library and CPU) and this process has not probed yet; whether taken."""
    try:
        identity, info, mvec = record["identity"], dict(record["info"]), dict(record["mvec"])
    except (KeyError, TypeError, ValueError):
        return False
    if identity is None or identity != _identity() or not info.get("ok"):
        return False
    with _lock:
        if _toolchain:
            return False
        _toolchain.update(info)
        for isa, ok in mvec.items():
            _mvec_probed.setdefault(isa, bool(ok))
    return True


def native_available() -> tuple[bool, str]:
    """Whether the native engine can compile here, and if not why."""
    info = toolchain_info()
    return bool(info["ok"]), info["why"]


def _extra(target: dict) -> tuple[str, ...]:
    """The flags of ``target`` (:func:`kernel_target`) after the common ones."""
    return (*target["flags"], *(_MVEC if target["mvec"] else ()))


def toolchain_record() -> dict:
    """What builds the kernels, for a run's record (``EngineReport.toolchain``): the compiler's
    path and first ``--version`` line, the flags, whether libmvec is linked, the ISA and the
    lane width of each float type (``lanes``: ``{"float64": ..., "float32": ...}``)."""
    info = toolchain_info()
    target = kernel_target(np.float64)
    version = info["version"].splitlines()
    return {
        "cxx": info["cxx"],
        "version": version[0] if version else "",
        "flags": [*_CXXFLAGS, *_extra(target)],
        "mvec": bool(target["mvec"]),
        "isa": target["isa"],
        "lanes": {"float64": target["lanes"], "float32": kernel_target(np.float32, target["isa"])["lanes"]},
    }


# ---------------------------------------------------------------------------------------------
# The kernel cache
# ---------------------------------------------------------------------------------------------
def _cpu_signature() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    return hashlib.sha256(line.encode()).hexdigest()[:16]
    except OSError:  # pragma: no cover - not Linux
        pass
    return platform.processor() or platform.machine()


def _private_process_dir() -> Path:
    """A private directory of this process (mode 0700, removed at exit)."""
    with _lock:
        if not _process_dir:
            path = Path(tempfile.mkdtemp(prefix="vtolpc-native-"))
            atexit.register(shutil.rmtree, path, True)
            _process_dir.append(path)
        return _process_dir[0]


_UNSAFE_FIX = "or set VTOLPC_CACHE_DIR to a directory of your own (or to 'off' for a private temporary one)"


def check_owned(
    path: Path, what: str = "the native kernel cache", so: str = "its kernels are not loaded"
) -> os.stat_result:
    """The status of ``path`` if it is a directory of this user, else :class:`UnsafeKernelCache`
    naming it (``what``), the consequence (``so``) and what to do."""
    st = os.stat(path)
    if not stat.S_ISDIR(st.st_mode):
        raise UnsafeKernelCache(f"{what} {path} is not a directory: remove it, {_UNSAFE_FIX}.")
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        raise UnsafeKernelCache(
            f"{what} {path} belongs to another user (uid {st.st_uid}), so {so}: remove it, {_UNSAFE_FIX}."
        )
    return st


def check_private(path: Path) -> Path:
    """``path`` if it is a directory of this user (:func:`check_owned`) that group and others
    cannot write, else :class:`UnsafeKernelCache` naming it and what to do."""
    st = check_owned(path)
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise UnsafeKernelCache(
            f"the native kernel cache {path} is writable by group or others (mode {stat.S_IMODE(st.st_mode):o}), so its "
            f"kernels are not loaded: run 'chmod 700 {path}', {_UNSAFE_FIX}."
        )
    return path


def _cache_root() -> Path:
    """The kernel directory: the configured cache (created 0700, checked private), else, when
    the cache is off or cannot be created, this process's private temporary directory."""
    root = native_cache_dir()
    if root is None:
        return _private_process_dir()
    try:
        root.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError:  # an unwritable cache: build in this process's private directory instead
        return _private_process_dir()
    return check_private(root)


def _sha256(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _record_path(kernel: Path) -> Path:
    return kernel.with_suffix(".sha256")


def _temporary_beside(path: Path) -> Path:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    return Path(tmp)


def _replace_atomically(path: Path, write) -> None:
    """``write(tmp)`` to a temporary file beside ``path``, then rename it to ``path``; the
    temporary file is removed if anything fails."""
    tmp = _temporary_beside(path)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _verified(kernel: Path) -> bool:
    """Whether ``kernel`` exists and matches the SHA-256 recorded when it was built. A kernel
    or a record missing (an interrupted build) is rebuilt silently; one that does not match its
    record, with a :class:`CompilerWarning`."""
    try:
        recorded = _record_path(kernel).read_text().strip()
        actual = _sha256(kernel)
    except OSError:
        return False
    if recorded == actual:
        return True
    warnings.warn(
        f"the native kernel {kernel} does not match the SHA-256 recorded when it was built: rebuilding it",
        CompilerWarning,
        stacklevel=4,
    )
    return False


def _build(source: str, kernel: Path, extra) -> None:
    """Build ``kernel`` and its SHA-256 record, each renamed into place when complete."""
    digest = []

    def compile_to(tmp):
        _compile(source, tmp, extra)
        digest.append(_sha256(tmp))

    _replace_atomically(kernel, compile_to)
    _replace_atomically(_record_path(kernel), lambda tmp: tmp.write_text(digest[0] + "\n"))


def _key(source: str, info: dict, target: dict) -> str:
    parts = [
        source,
        " ".join(_CXXFLAGS),
        " ".join(_extra(target)),
        target["isa"],
        str(target["lanes"]),
        str(info["cxx"]),
        info["version"],
        _cpu_signature(),
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:24]


@contextlib.contextmanager
def build_cache_disabled():
    """Build kernels afresh (not from the disk cache) inside this context (``vtolpc bench``'s
    cold compile). It applies to the calling thread's context only: other threads keep the cache."""
    token = _cold.set(True)
    try:
        yield
    finally:
        _cold.reset(token)


def load_kernel(source: str, target: dict | None = None) -> tuple[ctypes.CDLL, Path]:
    """The kernel compiled from ``source`` for ``target`` (:func:`kernel_target`, by default that
    of float64 kernels; found in the
    kernel cache, else built), loaded; and its path (a removed temporary file inside
    :func:`build_cache_disabled`).

    Raises :class:`NativeUnsupported` when the compiler fails or times out, and
    :class:`UnsafeKernelCache` when the cache directory is not private.
    """
    info = toolchain_info()
    target = kernel_target(np.float64) if target is None else target
    extra = _extra(target)
    name = f"loop-{_key(source, info, target)}.so"
    if _cold.get():
        with tempfile.TemporaryDirectory(prefix="vtolpc-cold-") as tmp:
            kernel = Path(tmp) / name
            _compile(source, kernel, extra)
            return ctypes.CDLL(str(kernel)), kernel  # the loaded library outlives its file
    bound = kernel_cache.max_bytes()  # checked before a build, not after
    kernel = _cache_root() / name
    if not _verified(kernel):
        _build(source, kernel, extra)
        kernel_cache.evict(kernel.parent, bound, keep=(kernel,))
    kernel_cache.touch(kernel)
    return ctypes.CDLL(str(kernel)), kernel
