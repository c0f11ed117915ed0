"""The native engine's kernel cache (:mod:`vtolpc.engines.toolchain`) is safe to load from.

What must hold:

* kernels live in a private directory (created 0700); one that belongs to another user or that
  group or others can write is refused with the path and what to do; with the cache off, a fresh
  private directory of the process is used;
* a kernel is loaded only when its SHA-256 matches the record written when it was built; a
  tampered kernel is rebuilt (with a warning), never loaded;
* builds are atomic: a failing or timed-out compiler leaves no temporary file or directory;
* the compiler runs with ``-Wall`` and ``-ffp-contract=off``, its warnings surface (or fail the
  build with ``VTOLPC_CXX_WERROR``), and the engine's report names the toolchain;
* :func:`build_cache_disabled` applies to its own thread and nests;
* without a compiler (none on ``PATH``, or a ``$CXX`` naming no executable) nothing is built or
  loaded, ``auto`` runs XLA and says why, and ``native`` is refused in one line. On such a machine
  the directory checks and these refusals run; the tests that build a kernel skip, saying so.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re
import stat
import tempfile
import threading
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import vtolpc.engines.toolchain as tc
from vtolpc.engines import (
    EngineReport,
    NativeLoop,
    NativeUnsupported,
    build_cache_disabled,
    clear_loop_cache,
    run_engine,
)

HAVE_CXX = tc.native_available()[0]
#: the tests that build a kernel; the directory checks, the time-limit parsing and the
#: no-compiler refusals run on every machine
needs_cxx = pytest.mark.skipif(not HAVE_CXX, reason="no working C++ compiler: no kernel is built, so none is loaded")

ANSWER = 'extern "C" int vtolpc_answer() { return 42; }\n'


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh cache (``$VTOLPC_CACHE_DIR``) and a private temporary directory to watch for leftovers."""
    monkeypatch.setenv("VTOLPC_CACHE_DIR", str(tmp_path / "cache"))
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    return tmp_path / "cache" / "native", scratch


def _answer(source=ANSWER):
    lib, path = tc.load_kernel(source)
    lib.vtolpc_answer.restype = ctypes.c_int
    return lib, path


def _plant(path: Path, data: bytes) -> None:
    """Put ``data`` at ``path`` as a new file (rewriting a loaded library in place would crash
    this process, which has it mapped)."""
    new = path.with_name("planted")
    new.write_bytes(data)
    os.replace(new, path)


@needs_cxx
def test_the_cache_directory_is_created_private(cache):
    root, scratch = cache
    lib, path = _answer()
    assert lib.vtolpc_answer() == 42 and path.parent == root
    assert stat.S_IMODE(os.stat(root).st_mode) == 0o700
    assert sorted(p.suffix for p in root.iterdir()) == [".sha256", ".so"]
    assert list(scratch.iterdir()) == []  # the build directory is gone


def test_a_directory_of_another_user_is_refused(cache, monkeypatch):
    root, _ = cache
    root.mkdir(parents=True, mode=0o700)
    owner = os.stat(root).st_uid
    monkeypatch.setattr(os, "getuid", lambda: owner + 1)
    with pytest.raises(tc.UnsafeKernelCache, match=f"{root} belongs to another user .*VTOLPC_CACHE_DIR") as e:
        tc.load_kernel(ANSWER)
    assert "\n" not in str(e.value)
    assert list(root.iterdir()) == []  # nothing built there either


def test_a_group_writable_directory_is_refused(cache):
    root, _ = cache
    root.mkdir(parents=True)
    os.chmod(root, 0o770)
    with pytest.raises(tc.UnsafeKernelCache, match=f"{root} is writable by group or others .*chmod 700 {root}"):
        tc.load_kernel(ANSWER)
    os.chmod(root, 0o755)  # readable by others is fine: only writing lets them plant a kernel
    if HAVE_CXX:
        assert _answer()[0].vtolpc_answer() == 42
    else:  # past the directory check, the missing compiler is the reason
        with pytest.raises(NativeUnsupported, match=r"C\+\+ compiler|\$CXX"):
            tc.load_kernel(ANSWER)


def test_an_unsafe_cache_is_the_reason_auto_runs_xla(cache):
    root, _ = cache
    root.mkdir(parents=True)
    os.chmod(root, 0o777)

    def native():
        tc.load_kernel(ANSWER)

    result, report = run_engine("auto", native, lambda: "xla ran")
    assert result == "xla ran" and report.engine == "xla" and "writable by group or others" in report.note
    with pytest.raises(ValueError, match="engine='native' cannot run this loop: the native kernel cache"):
        run_engine("native", native, lambda: None)


@needs_cxx
def test_a_tampered_kernel_is_rebuilt_not_loaded(cache, monkeypatch):
    _, path = _answer()
    good = path.read_bytes()
    bad = good[:-1] + bytes([good[-1] ^ 0xFF])  # one byte changed
    _plant(path, bad)
    loaded = []
    real = tc.ctypes.CDLL
    monkeypatch.setattr(
        tc.ctypes,
        "CDLL",
        lambda p, *a, **k: (loaded.append(hashlib.sha256(Path(p).read_bytes()).hexdigest()), real(p, *a, **k))[1],
    )
    with pytest.warns(tc.CompilerWarning, match="does not match the SHA-256 recorded when it was built: rebuilding it"):
        tc.load_kernel(ANSWER)
    record = path.with_suffix(".sha256").read_text().strip()
    assert loaded == [record] == [hashlib.sha256(path.read_bytes()).hexdigest()]
    assert path.read_bytes() != bad


@needs_cxx
def test_a_kernel_without_its_record_is_rebuilt(cache):
    _, path = _answer()
    path.with_suffix(".sha256").unlink()
    _plant(path, b"not a shared library")
    assert _answer()[0].vtolpc_answer() == 42
    assert path.with_suffix(".sha256").read_text().strip() == hashlib.sha256(path.read_bytes()).hexdigest()


@needs_cxx
def test_a_failed_build_leaves_nothing_behind(cache):
    root, scratch = cache
    with pytest.raises(NativeUnsupported, match="the C\\+\\+ compiler failed"):
        tc.load_kernel("this is not C++\n")
    assert list(root.iterdir()) == [] and list(scratch.iterdir()) == []


def test_a_compiler_that_hangs_times_out(cache, monkeypatch, tmp_path):
    root, scratch = cache
    slow = tmp_path / "slow-cxx"
    slow.write_text("#!/bin/sh\nexec /bin/sleep 30\n")  # a compiler of its own: runs without one on PATH
    slow.chmod(0o755)
    monkeypatch.setenv("CXX", str(slow))
    monkeypatch.setenv(tc.TIMEOUT_ENV, "0.5")
    with pytest.raises(
        NativeUnsupported, match=f"{slow} did not finish a kernel within 0.5 s; set VTOLPC_CXX_TIMEOUT"
    ) as e:
        tc.load_kernel(ANSWER)
    assert "\n" not in str(e.value)
    assert list(root.iterdir()) == [] and list(scratch.iterdir()) == []


@pytest.mark.parametrize("raw", ["soon", "0", "-3"])
def test_a_bad_timeout_is_named(monkeypatch, raw):
    monkeypatch.setenv(tc.TIMEOUT_ENV, raw)
    with pytest.raises(ValueError, match=f"VTOLPC_CXX_TIMEOUT must be a positive number of seconds, got '{raw}'"):
        tc._timeout_s()


@needs_cxx
def test_with_the_cache_off_kernels_live_in_a_private_directory_of_the_process(cache, monkeypatch):
    _, scratch = cache
    monkeypatch.setenv("VTOLPC_CACHE_DIR", "off")
    monkeypatch.setattr(tc, "_process_dir", [])
    _, a = _answer()
    _, b = _answer(ANSWER + "// another kernel\n")
    assert a.parent == b.parent and a.parent.parent == scratch and a.parent.name.startswith("vtolpc-native-")
    assert a.parent.name != f"vtolpc-native-{os.getuid()}"
    assert stat.S_IMODE(os.stat(a.parent).st_mode) == 0o700


@needs_cxx
def test_cold_builds_leave_no_directory_behind(cache):
    root, scratch = cache
    with build_cache_disabled():
        lib, path = _answer()
    assert lib.vtolpc_answer() == 42 and not path.exists()
    assert list(scratch.iterdir()) == [] and not root.exists()


def test_build_cache_disabled_is_per_thread_and_nests():
    seen = []
    with build_cache_disabled():
        with build_cache_disabled():
            pass
        seen.append(tc._cold.get())  # the inner exit does not re-enable the cache
        t = threading.Thread(target=lambda: seen.append(tc._cold.get()))
        t.start()
        t.join()
    seen.append(tc._cold.get())
    assert seen == [True, False, False]


@needs_cxx
def test_compiler_warnings_surface_and_can_fail_the_build(cache, monkeypatch):
    source = 'extern "C" int vtolpc_answer() { int unused = 1; return 42; }\n'
    with pytest.warns(tc.CompilerWarning, match="unused"):
        _answer(source)
    monkeypatch.setenv(tc.WERROR_ENV, "1")
    with pytest.raises(NativeUnsupported, match="unused"):
        _answer(source + "// rebuilt\n")


@needs_cxx
def test_generated_kernels_compile_without_warnings(cache, monkeypatch):
    """Dead statements, unused parameters and an all-float carry emit nothing the compiler warns about."""
    monkeypatch.setenv(tc.WERROR_ENV, "1")

    def body(p, c):
        unused = jnp.tanh(c * p[1])  # noqa: F841 - a dead statement that reads a parameter
        return c * p[0] + 1.0

    loop = NativeLoop(body, np.zeros(3), np.float64, params=np.asarray([0.5, 2.0]))
    out = loop(np.ones((5, 3)), 2, params=np.asarray([0.5, 3.0]))
    np.testing.assert_allclose(out, np.full((5, 3), 1.75))


@needs_cxx
def test_the_report_names_the_toolchain():
    _, report = run_engine("native", lambda: 1, lambda: 0)
    rec = report.toolchain
    assert rec["cxx"] and rec["version"] and "-Wall" in rec["flags"] and "-ffp-contract=fast" in rec["flags"]
    assert rec["isa"] in ("generic", "avx2", "avx512") and rec["lanes"]["float32"] == 2 * rec["lanes"]["float64"]
    assert report.as_dict() == {"engine": "native", "engine_toolchain": rec}
    assert EngineReport("xla", "why").as_dict() == {"engine": "xla", "engine_note": "why"}


@pytest.fixture
def without_a_compiler(monkeypatch, tmp_path):
    """A machine without a C++ compiler, as the toolchain finds it: nothing on ``PATH``, and the
    toolchain probed afresh (no loop compiled earlier in this process is reused)."""
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.delenv("CXX", raising=False)
    monkeypatch.setattr(tc, "_toolchain", {})
    clear_loop_cache()
    yield
    clear_loop_cache()


@pytest.mark.parametrize("cxx", [None, "missing-g++"])
def test_without_a_compiler_nothing_is_built_or_loaded_and_auto_says_why(cache, without_a_compiler, monkeypatch, cxx):
    """No compiler on ``PATH``, or a ``$CXX`` that names no executable (never replaced by another
    compiler): the engine is unavailable with that reason, a kernel is refused before anything is
    built or loaded, ``auto`` runs XLA and says why, ``native`` is refused in one line."""
    root, scratch = cache
    if cxx is not None:
        monkeypatch.setenv("CXX", cxx)
    why = tc.NO_COMPILER if cxx is None else f"$CXX ({cxx}) is not an executable; set CXX"
    ok, reason = tc.native_available()
    assert not ok and reason.startswith(why)
    loaded = []
    monkeypatch.setattr(tc.ctypes, "CDLL", lambda *a, **k: loaded.append(a))
    with pytest.raises(NativeUnsupported, match=re.escape(why)):
        tc.load_kernel(ANSWER)
    with pytest.raises(NativeUnsupported, match=re.escape(why)):
        NativeLoop(lambda c: c + 1.0, np.zeros(2), np.float64)
    assert loaded == [] and list(scratch.iterdir()) == [] and (not root.exists() or list(root.iterdir()) == [])

    def native():
        return NativeLoop(lambda c: c + 1.0, np.zeros(2), np.float64)

    result, report = run_engine("auto", native, lambda: "xla ran")
    assert result == "xla ran" and report.engine == "xla" and why in report.note
    with pytest.raises(ValueError, match="engine='native' cannot run this loop: " + re.escape(why)) as e:
        run_engine("native", native, lambda: None)
    assert "\n" not in str(e.value)
