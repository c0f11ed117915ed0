"""The caches' size bound and their administration (``vtolpc cache info | clear``).

What must hold:

* :func:`vtolpc.engines.kernel_cache.evict` removes the least recently used kernels (by the
  modification time :func:`~vtolpc.engines.kernel_cache.touch` sets on each load) until the
  cache fits its bound, each kernel with its SHA-256 record; it never touches a temporary of a
  write in progress, a kernel whose record is not yet written, or a kernel it is told to keep;
* ``$VTOLPC_NATIVE_CACHE_MAX_MB`` is a non-negative number of megabytes, else a one-line error;
* a build holds the cache to the bound, and a load marks its kernel as used;
* ``vtolpc cache info`` reports both caches (path, entries, size, bound; ``--json``);
  ``vtolpc cache clear`` removes only cache files, of one cache or both, and refuses a directory
  of another user.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

import vtolpc.engines.kernel_cache as kc
import vtolpc.engines.toolchain as tc
from _cli_support import assert_one_line_error, invoke
from vtolpc.cache_admin import cache_info, clear_cache

MB = 2**20


def _kernel(directory: Path, key: str, size: int, used: float, record=True) -> Path:
    """A fake kernel ``loop-KEY.so`` of ``size`` bytes (and its 8-byte record), last used at ``used``."""
    directory.mkdir(parents=True, exist_ok=True)
    kernel = directory / f"loop-{key}.so"
    kernel.write_bytes(b"k" * size)
    if record:
        kernel.with_suffix(".sha256").write_bytes(b"r" * 8)
    os.utime(kernel, (used, used))
    return kernel


def _names(paths) -> list[str]:
    return [Path(p).name for p in paths]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """``$VTOLPC_CACHE_DIR`` in a temporary folder; returns (JAX directory, kernel directory)."""
    root = tmp_path / "cache"
    monkeypatch.setenv("VTOLPC_CACHE_DIR", str(root))
    monkeypatch.delenv(kc.MAX_MB_ENV, raising=False)
    return root, root / "native"


# ----------------------------------------------------------------------------- eviction
def test_evict_removes_least_recently_used_pairs_first(tmp_path):
    for key, used in (("c", 3000.0), ("a", 1000.0), ("d", 4000.0), ("b", 2000.0)):
        _kernel(tmp_path, key, 100, used)
    removed = kc.evict(tmp_path, 2 * 108)  # room for two entries of 100 + 8 bytes
    assert _names(removed) == ["loop-a.so", "loop-b.so"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["loop-c.sha256", "loop-c.so", "loop-d.sha256", "loop-d.so"]
    assert [e.kernel.name for e in kc.entries(tmp_path)] == ["loop-c.so", "loop-d.so"]
    assert kc.evict(tmp_path, 2 * 108) == []  # already within the bound


def test_touch_makes_a_kernel_the_most_recently_used(tmp_path):
    old = _kernel(tmp_path, "old", 100, 1000.0)
    _kernel(tmp_path, "new", 100, 2000.0)
    kc.touch(old)
    assert _names(kc.evict(tmp_path, 108)) == ["loop-new.so"]


def test_evict_leaves_writes_in_progress_and_kept_kernels(tmp_path):
    kept = _kernel(tmp_path, "kept", 100, 1000.0)
    _kernel(tmp_path, "unrecorded", 100, 500.0, record=False)  # renamed into place, record still to come
    (tmp_path / ".loop-x.so.abc123.tmp").write_bytes(b"t" * 100)  # a compiler output being written
    _kernel(tmp_path, "other", 100, 2000.0)
    assert _names(kc.evict(tmp_path, 0, keep=[kept])) == ["loop-other.so"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        ".loop-x.so.abc123.tmp",
        "loop-kept.sha256",
        "loop-kept.so",
        "loop-unrecorded.so",
    ]


def test_evict_of_a_missing_directory_removes_nothing(tmp_path):
    assert kc.evict(tmp_path / "absent", 0) == []
    with pytest.raises(ValueError, match="max_bytes must be non-negative"):
        kc.evict(tmp_path, -1)


@pytest.mark.parametrize(("raw", "expected"), [("", 512 * MB), ("0", 0), ("1.5", int(1.5 * MB)), (" 64 ", 64 * MB)])
def test_the_bound_from_the_environment(monkeypatch, raw, expected):
    monkeypatch.setenv(kc.MAX_MB_ENV, raw)
    assert kc.max_bytes() == expected


@pytest.mark.parametrize("raw", ["abc", "-1", "nan", "inf", "1e3MB"])
def test_a_bad_bound_is_one_clear_error(monkeypatch, raw):
    monkeypatch.setenv(kc.MAX_MB_ENV, raw)
    with pytest.raises(
        ValueError, match=f"{kc.MAX_MB_ENV} must be a non-negative number of megabytes, got '{raw}'"
    ) as e:
        kc.max_bytes()
    assert "\n" not in str(e.value)


@pytest.mark.skipif(not tc.native_available()[0], reason="no working C++ compiler")
def test_a_build_holds_the_cache_to_its_bound(cache, monkeypatch):
    _, kernels = cache
    stale = _kernel(kernels, "stale", 1000, 1000.0)
    os.chmod(kernels, 0o700)
    monkeypatch.setenv(kc.MAX_MB_ENV, "0")  # keep only what is loaded
    _, first = tc.load_kernel('extern "C" int vtolpc_answer() { return 1; }\n')
    assert not stale.exists() and not stale.with_suffix(".sha256").exists()
    assert [e.kernel for e in kc.entries(kernels)] == [first]  # never the kernel just built
    os.utime(first, (1000.0, 1000.0))
    tc.load_kernel('extern "C" int vtolpc_answer() { return 1; }\n')  # from the cache: marked used
    assert os.stat(first).st_mtime > 1000.0


@pytest.mark.skipif(not tc.native_available()[0], reason="no working C++ compiler")
def test_a_bad_bound_fails_a_load_before_building(cache, monkeypatch):
    monkeypatch.setenv(kc.MAX_MB_ENV, "lots")
    with pytest.raises(ValueError, match=kc.MAX_MB_ENV):
        tc.load_kernel('extern "C" int vtolpc_answer() { return 2; }\n')
    assert kc.entries(cache[1]) == []


# ----------------------------------------------------------------------------- info and clear
def _fill(cache) -> None:
    jax_dir, kernels = cache
    _kernel(kernels, "a", 1000, 1000.0)
    _kernel(kernels, "b", 2000, 2000.0)
    (kernels / ".loop-c.so.xyz.tmp").write_bytes(b"t")
    for key, size in (("jit_f-0a1b", 300), ("jit_g-2c3d", 500)):
        (jax_dir / f"{key}-cache").write_bytes(b"x" * size)
        (jax_dir / f"{key}-atime").write_bytes(b"y" * 8)
    (jax_dir / "notes.txt").write_text("a file of the user's")


def test_cache_info_reports_both_caches(cache):
    _fill(cache)
    info = cache_info()
    assert info["kernels"] == {"path": str(cache[1]), "entries": 2, "bytes": 3016, "max_bytes": 512 * MB}
    assert info["jax"] == {"path": str(cache[0]), "entries": 2, "bytes": 816, "max_bytes": None}


def test_cache_info_command(cache, monkeypatch):
    _fill(cache)
    result = invoke("cache", "info", "--json")
    assert result.exit_code == 0, result.output
    rows = {r["name"]: r for r in json.loads(result.stdout)}
    assert rows["kernels"]["entries"] == 2 and rows["jax"]["bytes"] == 816
    plain = invoke("cache", "info")
    assert plain.exit_code == 0 and str(cache[1]) in plain.stdout and "512.0 MB" in plain.stdout
    monkeypatch.setenv(kc.MAX_MB_ENV, "-5")
    assert_one_line_error(invoke("cache", "info"), 2, kc.MAX_MB_ENV, "'-5'")


def test_cache_info_with_the_cache_off(monkeypatch):
    monkeypatch.setenv("VTOLPC_CACHE_DIR", "off")
    assert {c["path"] for c in cache_info().values()} == {None}
    result = invoke("cache", "clear")
    assert result.exit_code == 0 and result.stdout.count("nothing removed") == 2


@pytest.mark.parametrize(
    ("options", "kernels_left", "jax_left"),
    [
        (["--kernels"], [".loop-c.so.xyz.tmp"], None),
        (["--jax"], None, ["native", "notes.txt"]),
        ([], [".loop-c.so.xyz.tmp"], ["native", "notes.txt"]),
        (["--all"], [".loop-c.so.xyz.tmp"], ["native", "notes.txt"]),
    ],
)
def test_cache_clear_removes_only_cache_files(cache, options, kernels_left, jax_left):
    _fill(cache)
    jax_dir, kernels = cache
    before = {d: sorted(p.name for p in d.iterdir()) for d in cache}
    result = invoke("cache", "clear", *options)
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in kernels.iterdir()) == (kernels_left or before[kernels])
    assert sorted(p.name for p in jax_dir.iterdir()) == (jax_left or before[jax_dir])
    if kernels_left:
        assert f"kernels: removed 4 files from {kernels}" in result.stdout and "loop-a.so" in result.stdout
    if jax_left:
        assert f"jax: removed 4 files from {jax_dir}" in result.stdout and "jit_f-0a1b-cache" in result.stdout


def test_cache_clear_refuses_a_directory_of_another_user(cache, monkeypatch):
    _fill(cache)
    owner = os.stat(cache[0]).st_uid
    with monkeypatch.context() as m:
        m.setattr(os, "getuid", lambda: owner + 1)
        result = invoke("cache", "clear")
    assert_one_line_error(
        result, 2, f"the kernels cache {cache[1]} belongs to another user", "it is not cleared", "VTOLPC_CACHE_DIR"
    )
    assert {c["entries"] for c in cache_info().values()} == {2}  # nothing removed
    with pytest.raises(ValueError, match="which must be 'all', 'kernels' or 'jax'"):
        clear_cache("both")
