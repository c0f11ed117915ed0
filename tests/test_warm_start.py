"""The native engine's warm start (:mod:`vtolpc.engines.warm`) never runs a stale kernel.

What must hold:

* a warm process (the structure key found on disk) neither traces nor scalarises the loop, and
  its trajectory is bit-identical to the traced run's, final sample included;
* editing the source file of a module class gives the new answer in the next process, never the
  kernel of the old source (and the process after that runs the new source warm);
* a class whose source cannot be found, or a source file modified after the process started,
  gives no structure key (the loop is traced as before);
* a corrupted entry is ignored (with a warning when it does not match its record) and rebuilt;
* the integrator's constant generators are ``hat(e_i)``, and simulating a named scenario reads
  no scenario file: the file reader (pydantic models) is not imported.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import textwrap
import time
import types

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vtolpc
import vtolpc.engines.native as native
import vtolpc.engines.warm as warm
from vtolpc.engines.toolchain import CompilerWarning, native_available
from vtolpc.sim.spec import Timing

pytestmark = pytest.mark.skipif(not native_available()[0], reason="no working C++ compiler")

_FIELDS = ("x", "v", "R", "w", "u", "tau")


def _simulate(scenario, **kw):
    ctl = scenario.build_controller()
    return vtolpc.simulate(
        ctl,
        scenario.initial,
        timing=Timing(t_final=0.05, dt=1e-3, control="digital", control_rate=500.0),
        engine="native",
        **kw,
    )


def _same(a, b) -> bool:
    """Bit-identical trajectories: the states, inputs, every part of the controller state and the diagnostics."""
    za, zb = jax.tree_util.tree_flatten(a.z), jax.tree_util.tree_flatten(b.z)
    return (
        all(np.array_equal(getattr(a, f), getattr(b, f)) for f in _FIELDS)
        and za[1] == zb[1]
        and all(np.array_equal(p, q) for p, q in zip(za[0], zb[0]))
        and a.diagnostics.keys() == b.diagnostics.keys()
        and all(np.array_equal(a.diagnostics[k], b.diagnostics[k]) for k in a.diagnostics)
    )


def _no_tracing(monkeypatch):
    """Make tracing the loop body fail: what a warm start must not need."""

    def refuse(*args, **kwargs):
        raise AssertionError("the loop body was scalarised on a warm start")

    monkeypatch.setattr(native, "scalarize", refuse)


@pytest.fixture(scope="module")
def traced(scenario1):
    """The run traced from scratch (warm start off), then once more to store its entry."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(warm.DISABLE_ENV, "0")
        native.clear_loop_cache()
        cold = _simulate(scenario1)
    native.clear_loop_cache()
    _simulate(scenario1)  # stores the entry if an earlier run has not
    native.clear_loop_cache()
    return cold


def test_a_warm_start_neither_traces_nor_changes_a_bit(traced, scenario1, monkeypatch):
    _no_tracing(monkeypatch)
    warm_run = _simulate(scenario1)
    native.clear_loop_cache()
    assert warm_run.meta["engine"] == "native"
    assert _same(warm_run, traced)


def test_a_corrupted_entry_is_ignored_and_rebuilt(traced, scenario1):
    _simulate(scenario1)
    (loop, _keep), *_ = native._LOOPS.values()
    path = warm.entry_path(loop.warm_digest)
    new = path.with_name("planted")
    new.write_bytes(b"not a pickle")
    os.replace(new, path)
    native.clear_loop_cache()
    with pytest.warns(CompilerWarning, match="warm-start entry .* does not match its SHA-256 record"):
        again = _simulate(scenario1)
    assert _same(again, traced)
    assert warm.load_entry(loop.warm_digest) is not None  # rewritten, and whole


def test_an_unreadable_entry_with_a_matching_record_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("VTOLPC_CACHE_DIR", str(tmp_path))
    assert warm.store_entry("0" * 32, {"loop": {}})
    path = warm.entry_path("0" * 32)
    path.write_bytes(path.read_bytes()[:-5])  # truncated
    path.with_suffix(".sha256").write_text(hashlib.sha256(path.read_bytes()).hexdigest())
    assert warm.load_entry("0" * 32) is None


def test_no_key_without_a_source_file(monkeypatch):
    typed_in = types.ModuleType("typed_in")  # a module without a file, as a REPL's
    monkeypatch.setitem(sys.modules, "typed_in", typed_in)
    exec("import equinox as eqx\nclass Typed(eqx.Module):\n    k: float = 1.0\n", typed_in.__dict__)
    typed = typed_in.Typed()
    assert warm.structure_digest((typed, np.zeros(3)), ("k",), np.float64) is None
    assert warm.structure_digest((np.ones(2), np.zeros(3)), ("k",), np.float64) is not None


def test_no_key_for_a_source_modified_after_the_process_started(tmp_path, monkeypatch):
    module = tmp_path / "fresh_module.py"
    module.write_text("import equinox as eqx\nclass Fresh(eqx.Module):\n    k: float = 1.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import fresh_module

    assert warm.structure_digest((fresh_module.Fresh(), np.zeros(3)), ("k",), np.float64) is None
    os.utime(module, (time.time() - 3600,) * 2)  # as if written before the process started
    warm._file_digests.clear()
    assert warm.structure_digest((fresh_module.Fresh(), np.zeros(3)), ("k",), np.float64) is not None


_USER_MODULE = """
import jax.numpy as jnp
from vtolpc.control.saturation import TanhSaturation


class UserSaturation(TanhSaturation):
    def __call__(self, s):
        return GAIN * self.bound * jnp.tanh(s * (1.0 / self.bound))
"""

_RUN = """
import json
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import vtolpc
import vtolpc.engines.native as native
from user_law import UserSaturation
from vtolpc.sim.spec import Timing

traced = []
scalarize = native.scalarize
native.scalarize = lambda *a, **k: traced.append(1) or scalarize(*a, **k)
sc = vtolpc.get_scenario("paper-case1")
ctl = sc.build_controller(pmpc=vtolpc.NestedSaturation(saturation=UserSaturation()))
run = lambda engine: vtolpc.simulate(ctl, sc.initial, Timing(t_final=0.02, dt=1e-3, control="digital",
                                     control_rate=1000.0), engine=engine)
print(json.dumps({"x": run("native").x.tolist(), "traced": bool(traced)}))
"""


def _user_module(directory, gain: str) -> None:
    """The user's module with saturation gain ``gain``, unique to this test run (a comment), so
    that no entry of an earlier run can match it."""
    path = directory / "user_law.py"
    path.write_text(f"# {directory}\n" + _USER_MODULE.replace("GAIN", gain))
    os.utime(path, (time.time() - 60,) * 2)  # older than the next process


def _run_user(directory) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(directory), *sys.path])}
    script = directory / "run.py"
    script.write_text(textwrap.dedent(_RUN))
    os.utime(script, (time.time() - 60,) * 2)
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=300, check=False)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_editing_a_user_module_gives_the_new_answer_never_the_stale_kernel(tmp_path):
    _user_module(tmp_path, "1.0")
    first = _run_user(tmp_path)
    _user_module(tmp_path, "0.5")  # the same structure and parameters, another formula
    edited = _run_user(tmp_path)
    again = _run_user(tmp_path)
    assert edited["traced"], "a new source must be traced, not served from the old entry"
    assert not np.allclose(edited["x"], first["x"], rtol=0, atol=1e-9)  # the new formula ran
    assert not again["traced"] and again["x"] == edited["x"]  # then warm, bit for bit


def test_the_integrator_generators_are_hat_of_the_basis():
    from vtolpc.geometry.rotations import hat
    from vtolpc.sim.integrate import _GENERATORS

    np.testing.assert_array_equal(_GENERATORS, np.stack([np.asarray(hat(e)) for e in np.eye(3)]))
    assert _GENERATORS.dtype == np.float32


@settings(max_examples=20)
@given(
    a=st.tuples(st.integers(0, 3), st.integers(1, 3)),
    b=st.tuples(st.integers(0, 3), st.integers(1, 3)),
    dtypes=st.sampled_from([(np.float64, np.float64), (np.float64, np.float32)]),
)
def test_the_key_is_equal_exactly_when_the_structure_is(a, b, dtypes):
    da = warm.structure_digest((np.ones(a[0]), np.zeros(a[1])), ("k",), dtypes[0])
    db = warm.structure_digest((np.ones(b[0]), np.zeros(b[1])), ("k",), dtypes[1])
    assert (da == db) == (a == b and dtypes[0] == dtypes[1])
    assert warm.structure_digest((np.ones(a[0]), np.zeros(a[1])), ("other",), dtypes[0]) != da


def test_a_named_scenario_does_not_import_the_file_reader():
    code = (
        "import sys\n"
        "import jax\n"
        "jax.config.update('jax_enable_x64', True)\n"
        "from vtolpc.cli.config import resolve_scenario\n"
        "import vtolpc, vtolpc.cli.simulate, vtolpc.analysis.laws, vtolpc.sim.simulate\n"
        "sc = resolve_scenario('paper-case1')\n"
        "assert isinstance(sc, vtolpc.Scenario) and sc.name == 'paper-case1'\n"
        "print('vtolpc.scenarios.toml_file' in sys.modules)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "False"
    from vtolpc.scenarios import load_scenario_file
    from vtolpc.scenarios.toml_file import load_scenario_file as reader

    assert load_scenario_file is reader  # still importable from the package, on first use


def test_an_executable_that_does_not_load_is_built_again_and_stored_whole(tmp_path, monkeypatch):
    import jax

    monkeypatch.setenv("VTOLPC_CACHE_DIR", str(tmp_path))
    digest, x = "f" * 32, np.linspace(-1.0, 1.0, 5)

    def build():
        return jax.jit(lambda a: 2.0 * a + 1.0).lower(x).compile()

    def refuse():
        raise AssertionError("built again although a good executable was stored")

    assert warm.store_entry(f"{digest}-affine", {"executable": (b"not an executable", None, None)})
    loop = types.SimpleNamespace(extras={}, warm_digest=digest)
    np.testing.assert_array_equal(warm.warm_call(loop, "affine", build, (x,)), 2.0 * x + 1.0)
    later = types.SimpleNamespace(extras={}, warm_digest=digest)  # another process, as it were
    np.testing.assert_array_equal(warm.warm_call(later, "affine", refuse, (x,)), 2.0 * x + 1.0)
