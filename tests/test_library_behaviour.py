"""vtolpc behaves as a library: importing it changes no JAX setting, and float64 is asked for, not assumed.

The suite's own process has float64 on (``conftest.py``), so each check runs in a fresh
interpreter with ``JAX_ENABLE_X64`` removed from its environment unless the check sets it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest


def _run(code: str, **env_updates: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_ENABLE_X64", "JAX_CPU_ENABLE_ASYNC_DISPATCH")}
    env.update(env_updates)
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=env, timeout=600
    )


def _ok(code: str, **env_updates: str) -> str:
    proc = _run(code, **env_updates)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_import_does_not_import_jax():
    out = _ok("""
        import sys
        import vtolpc
        print('jax' in sys.modules, vtolpc.__version__)
    """)
    assert out.split()[0] == "False"


def test_importing_every_module_computes_nothing():
    """No module builds an array when imported: JAX's backend is still uninitialised after every
    module of the package is imported (a module-level ``jnp.array`` would initialise it)."""
    out = _ok("""
        import importlib, pkgutil
        import vtolpc
        names = [m.name for m in pkgutil.walk_packages(vtolpc.__path__, "vtolpc.") if m.name != "vtolpc.__main__"]
        for name in names:
            importlib.import_module(name)
        from jax._src import xla_bridge
        print(len(names), xla_bridge.backends_are_initialized())
    """)
    count, initialised = out.split()
    assert int(count) > 50 and initialised == "False"


def test_import_and_first_use_change_no_jax_option():
    out = _ok("""
        import jax
        options = ("jax_enable_x64", "jax_cpu_enable_async_dispatch")
        before = [jax.config.read(o) for o in options]
        import vtolpc
        vtolpc.Vehicle, vtolpc.simulate, vtolpc.compile_feedback  # first use imports the subpackages
        after = [jax.config.read(o) for o in options]
        print(before == after, before)
    """)
    assert out.startswith("True")


@pytest.mark.parametrize("build", ["vtolpc.Vehicle.paper()", "vtolpc.Target()"])
def test_float32_is_refused_with_the_fix(build):
    proc = _run(f"import vtolpc\n{build}\n")
    assert proc.returncode != 0
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("RuntimeError: vtolpc computes in float64")
    assert "jax.config.update('jax_enable_x64', True)" in last
    assert "JAX_ENABLE_X64=1" in last


def test_compile_feedback_refuses_float32():
    # a controller built under a scoped float64 is accepted there and refused outside it
    proc = _run("""
        import jax
        import vtolpc
        with jax.enable_x64(True):
            controller = vtolpc.get_scenario("paper-case1").build_controller()
        vtolpc.compile_feedback(controller, engine="xla")
    """)
    assert proc.returncode != 0
    assert "RuntimeError: vtolpc computes in float64" in proc.stderr
    assert "a compiled feedback" in proc.stderr


def test_environment_variable_enables_float64():
    out = _ok(
        """
        import vtolpc
        vehicle = vtolpc.Vehicle.paper()
        print(vehicle.mass.dtype, vtolpc.Target().position.dtype)
        """,
        JAX_ENABLE_X64="1",
    )
    assert out.split() == ["float64", "float64"]
