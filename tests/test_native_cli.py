"""The CLI says on stderr when ``--engine auto`` ran a loop on XLA, and why (one line per reason).

Perturbed loops run on the native engine too; here the native engine is made unavailable (no C++
compiler), so ``auto`` falls back to XLA for every run.
"""

from __future__ import annotations

import pytest

import vtolpc.engines.native as _native
import vtolpc.engines.toolchain as _toolchain
from _cli_support import cache_dir, invoke  # noqa: F401  (cache_dir: an autouse fixture)

NOTE = "vtolpc: note: ran on XLA: native engine unavailable: no C++ compiler"


@pytest.fixture
def no_compiler(monkeypatch):
    """No C++ compiler (and no loop compiled earlier in this process)."""
    monkeypatch.setattr(_toolchain, "_compiler", lambda: None)
    monkeypatch.setattr(_toolchain, "_toolchain", {})
    _native.clear_loop_cache()
    yield
    _native.clear_loop_cache()


def _notes(stderr):
    return [line for line in stderr.splitlines() if line.startswith("vtolpc: note: ran on XLA")]


def test_simulate_says_a_perturbed_run_went_to_xla(tmp_path, no_compiler):
    result = invoke("simulate", "paper-case1-disturbed", "--t-final", "0.05", "--out", tmp_path / "run.npz")
    assert result.exit_code == 0, result.output
    assert len(_notes(result.stderr)) == 1 and _notes(result.stderr)[0].startswith(NOTE)
    assert NOTE not in result.stdout


def _says_nothing(tmp_path, *args):
    result = invoke("simulate", *args, "--t-final", "0.05", "--out", tmp_path / "run.npz")
    assert result.exit_code == 0, result.output
    assert "vtolpc: note:" not in result.stderr


def test_an_explicit_xla_engine_says_nothing(tmp_path):
    _says_nothing(tmp_path, "paper-case1-disturbed", "--engine", "xla")


@pytest.mark.skipif(not _native.native_available()[0], reason="no working C++ compiler: auto runs XLA and says so")
@pytest.mark.parametrize("scenario", ["paper-case1", "paper-case1-disturbed"])
def test_a_native_run_says_nothing(tmp_path, scenario):
    _says_nothing(tmp_path, scenario)


def test_verify_says_a_perturbed_run_went_to_xla(tmp_path, no_compiler):
    result = invoke(
        "verify",
        "paper-case1-disturbed",
        "--samples",
        "4",
        "--t-final",
        "0.1",
        "--t-hold",
        "0.05",
        "--no-plots",
        "--out",
        tmp_path / "v",
    )
    assert result.exit_code == 0, result.output
    assert len(_notes(result.stderr)) == 1 and _notes(result.stderr)[0].startswith(NOTE)


def test_compare_says_it_once_for_all_its_perturbed_runs(tmp_path, no_compiler):
    result = invoke(
        "compare",
        "-c",
        "paper",
        "-c",
        "px4",
        "-s",
        "paper-case1-disturbed",
        "--t-final",
        "0.05",
        "--no-plots",
        "--out",
        tmp_path / "c",
    )
    assert result.exit_code == 0, result.output
    assert len(_notes(result.stderr)) == 1 and _notes(result.stderr)[0].startswith(NOTE)
