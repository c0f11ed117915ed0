"""The C++ toolchain of the native engine: compiler discovery, flags, builds and the kernel cache.

A kernel is compiled once with the system's C++ compiler (``$CXX``, else ``g++``, ``c++`` or
``clang++``) into a cache directory (:func:`vtolpc.cache.native_cache_dir`) under a name keyed
by its source, the flags, the compiler and the CPU, and loaded with :mod:`ctypes`
(:func:`load_kernel`).
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np

from vtolpc.cache import native_cache_dir
from vtolpc.engines.errors import NativeUnsupported

__all__ = ["build_cache_disabled", "load_kernel", "native_available", "toolchain_info"]

_CXXFLAGS = ("-O2", "-std=c++17", "-shared", "-fPIC", "-fno-math-errno", "-march=native", "-w")
_lock = threading.Lock()
_toolchain: dict = {}


def _compiler() -> str | None:
    for cand in (os.environ.get("CXX", ""), "g++", "c++", "clang++"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    return None


def _cache_root() -> Path:
    root = native_cache_dir()
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError:  # an unwritable cache: build in a fresh temporary directory instead
        root = Path(tempfile.mkdtemp(prefix="vtolpc-native-"))
    return root


def _cpu_signature() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    return hashlib.sha256(line.encode()).hexdigest()[:16]
    except OSError:  # pragma: no cover - not Linux
        pass
    return platform.processor() or platform.machine()


_DISK_CACHE = [True]


@contextlib.contextmanager
def build_cache_disabled():
    """Build kernels afresh (not from the disk cache) inside this context (``vtolpc bench``'s cold compile)."""
    _DISK_CACHE[0] = False
    try:
        yield
    finally:
        _DISK_CACHE[0] = True


def _build(source: str, out: Path, extra=()) -> tuple[bool, str]:
    cxx = _compiler()
    if cxx is None:
        return False, "no C++ compiler found (set $CXX, or install g++)"
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "k.cpp"
        src.write_text(source)
        lib = Path(tmp) / "k.so"
        r = subprocess.run([cxx, *_CXXFLAGS, str(src), "-o", str(lib), *extra], capture_output=True, text=True)
        if r.returncode != 0:
            return False, r.stderr[-2000:]
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp_out = out.with_name(out.name + f".{os.getpid()}.{threading.get_ident()}.tmp")
        shutil.copyfile(lib, tmp_out)
        os.replace(tmp_out, out)
    return True, ""


def toolchain_info() -> dict:
    """Compiler, and whether glibc's AVX2 vector math (libmvec) links; probed once per process."""
    with _lock:
        if _toolchain:
            return _toolchain
        cxx = _compiler()
        info = {"cxx": cxx, "mvec": False, "ok": False, "why": ""}
        if cxx is None:
            info["why"] = "no C++ compiler found (set $CXX, or install g++)"
        else:
            with tempfile.TemporaryDirectory() as tmp:
                ok, why = _build("extern \"C\" int vtolpc_probe() { return 1; }\n", Path(tmp) / "p.so")
                info["ok"], info["why"] = ok, why
                if ok:
                    probe = (
                        "#ifndef __AVX2__\n#error no AVX2\n#endif\n"
                        "typedef float V __attribute__((vector_size(32)));\n"
                        "extern \"C\" V _ZGVdN8v_tanhf(V);\n"
                        "extern \"C\" float vtolpc_probe(float x) { V v = {x}; return _ZGVdN8v_tanhf(v)[0]; }\n"
                    )
                    ok2, _ = _build(probe, Path(tmp) / "m.so", ("-lmvec",))
                    if ok2:
                        try:
                            lib = ctypes.CDLL(str(Path(tmp) / "m.so"))
                            lib.vtolpc_probe.restype = ctypes.c_float
                            lib.vtolpc_probe.argtypes = [ctypes.c_float]
                            info["mvec"] = abs(lib.vtolpc_probe(0.5) - np.tanh(0.5)) < 1e-6
                        except OSError:
                            info["mvec"] = False
        _toolchain.update(info)
        return _toolchain


def native_available() -> tuple[bool, str]:
    """Whether the native engine can compile here, and if not why."""
    info = toolchain_info()
    return bool(info["ok"]), info["why"]


def load_kernel(source: str, extra=()) -> tuple[ctypes.CDLL, Path]:
    """The compiled ``source`` (built, or found in the kernel cache) loaded; and its path.

    ``extra``: further arguments of the compiler (libraries to link). Raises
    :class:`NativeUnsupported` when the compiler fails.
    """
    info = toolchain_info()
    key = hashlib.sha256("\n".join([source, " ".join(_CXXFLAGS), str(info["cxx"]), _cpu_signature()]).encode()).hexdigest()[:24]
    path = _cache_root() / f"loop-{key}.so"
    if not _DISK_CACHE[0]:
        path = Path(tempfile.mkdtemp(prefix="vtolpc-cold-")) / path.name
    if not path.exists():
        ok, why = _build(source, path, extra)
        if not ok:
            raise NativeUnsupported(f"the C++ compiler failed: {why}")
    return ctypes.CDLL(str(path)), path
