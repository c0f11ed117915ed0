"""Shared helpers of the command-line tests: running the CLI in-process and checking its errors."""

from __future__ import annotations

import jax
import pytest
from typer.testing import CliRunner

import vtolpc.cache as _cache
from vtolpc.cli.main import app

runner = CliRunner()

_CACHE_OPTIONS = (
    "jax_compilation_cache_dir",
    "jax_enable_compilation_cache",
    "jax_persistent_cache_min_compile_time_secs",
    "jax_persistent_cache_min_entry_size_bytes",
)


@pytest.fixture(autouse=True)
def cache_dir(tmp_path_factory, monkeypatch):
    """Point the CLI's cache at a temporary folder and restore JAX's cache settings after."""
    saved = {k: getattr(jax.config, k) for k in _CACHE_OPTIONS}
    path = tmp_path_factory.getbasetemp() / "vtolpc-jax-cache"
    monkeypatch.setenv(_cache.ENV_VAR, str(path))
    yield path
    for k, v in saved.items():
        jax.config.update(k, v)
    _cache._reset()


def invoke(*args):
    """Run ``vtolpc ARGS...`` in-process (arguments are turned into strings)."""
    return runner.invoke(app, [str(a) for a in args])


def assert_one_line_error(result, code, *words):
    """The CLI failed with ``code``: one ``vtolpc: error:`` line on stderr mentioning ``words``, no traceback."""
    assert result.exit_code == code, (result.exit_code, result.output)
    assert "Traceback" not in result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("vtolpc: error: ")
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert result.stdout == ""
