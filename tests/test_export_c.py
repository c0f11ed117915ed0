"""The C99 export (``vtolpc export``): compiled with strict flags, compared with the JAX controller.

Every registered controller is exported once per module (float64), compiled with
``cc -std=c99 -Wall -Wextra -Werror -pedantic -O2`` and loaded with ctypes; the C step is
compared with the JAX controller on random states with upside-down and near-singular attitudes
(a rotation by pi, by pi - 1e-7 and the identity about random axes). An error is taken per state
and field against the field's largest element, floored at 1 in SI units (``relative_errors``).
Bounds: float64 1e-12; float32 1e-4 on thrust and torque, the accumulated rounding of ~1,000
float32 operations (unit roundoff 6e-8) through the reference jet, measured below 1.4e-5 for
every controller but the PX4 cascade over 10,000 states (docs/how-to/export-c.md).
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import vtolpc
from _cli_support import assert_one_line_error, cache_dir, invoke  # noqa: F401  (cache_dir: an autouse fixture)
from _support import fast_subset
from vtolpc.analysis.comparison import build_comparison_controller
from vtolpc.control.registry import CONTROLLERS
from vtolpc.deploy import c_export
from vtolpc.deploy.c_binding import STRICT_FLAGS, CompiledExport, EmulatedExport, c_compiler
from vtolpc.deploy.c_export import check_prefix, export_c, param_values
from vtolpc.deploy.sil import ExportedController
from vtolpc.engines import NativeUnsupported
from vtolpc.engines.emit_c import emit_c
from vtolpc.engines.scalarise import scalarize
from vtolpc.geometry.rotations import exp_so3, random_rotation, rotation_from_quaternion
from vtolpc.model.vehicle import State
from vtolpc.scenarios.library import get_scenario
from vtolpc.sim.batch import cast_floats

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler (cc, gcc or clang) on the PATH")

ARM_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-O2")


def _arm_compiler() -> str | None:
    """``arm-none-eabi-gcc`` when it is installed with a C library (newlib's ``<math.h>``)."""
    cc = shutil.which("arm-none-eabi-gcc")
    if cc is None:
        return None
    probe = subprocess.run(
        [cc, *ARM_FLAGS, "-x", "c", "-fsyntax-only", "-"],
        input="#include <math.h>\n#include <stdint.h>\n",
        capture_output=True,
        text=True,
        check=False,
    )
    return cc if probe.returncode == 0 else None


ARM_CC = _arm_compiler()
FIELDS = ("thrust", "torque", "Td", "Rr", "wr", "wr_dot", "z_dot")


def states(n: int, p: int, seed: int):
    """``(x, v, R, w, z)``: random states, a quarter of them with the attitudes a controller finds
    hardest (upside down: rotations by pi; within 1e-7 of it; the identity)."""
    rng = np.random.default_rng(seed)
    R = np.array(random_rotation(jax.random.PRNGKey(seed), (n,)))
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    k = n // 12
    for j, angle in enumerate((np.pi, np.pi - 1e-7, 0.0)):
        idx = slice(j * k, (j + 1) * k)
        R[idx] = np.asarray(jax.vmap(exp_so3)(jnp.asarray(angle * axes[idx])))
    x = rng.normal(0, 3, (n, 3))
    v = rng.normal(0, 2, (n, 3))
    w = rng.normal(0, 2, (n, 3))
    return x, v, R, w, rng.normal(0, 0.5, (n, p))


CHUNK = 500  # the JAX reference runs in chunks of one size: one compilation per controller structure


def state_size(ctl) -> int:
    """Entries of the controller state's flat ``z[]`` (the export's input ``z``)."""
    return ctl.initial_state().size()


@jax.jit
def _reference(ctl, rows):
    """The JAX controller on input rows ``(x, v, R, w, z[])``, as the exported step runs one sample:
    a hybrid law's jump map first, then the feedback; ``z`` is the (jumped) state, ``z_dot`` its rate,
    both flat in the layout of ``z[]``."""
    template = ctl.initial_state()

    def one(q):
        state = State(q[0:3], q[3:6], q[6:15].reshape(3, 3), q[15:18])
        z = template.unflatten(q[18:])
        if ctl.hybrid:
            z = ctl.jump(state, z)
        out = ctl(state, z)
        return {
            "thrust": out.thrust,
            "torque": out.torque,
            "Td": out.Td,
            "Rr": out.Rr,
            "wr": out.wr,
            "wr_dot": out.wr_dot,
            "z_dot": z.flat_rate(out.z_dot),
            "z": z.flatten(),
        }

    return jax.vmap(one)(rows)


def jax_outputs(ctl, rows, dtype):
    """The JAX controller (cast to ``dtype``) at the input rows."""
    c = cast_floats(ctl, dtype)
    chunks = [_reference(c, jnp.asarray(rows[i : i + CHUNK], dtype)) for i in range(0, len(rows), CHUNK)]
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *chunks)


def relative_errors(out, ref, n):
    """Per field: the largest error of a state over the size of that state's field (its largest
    element, at least 1 in SI units: a relative and an absolute tolerance, as ``np.allclose``; a
    reference rate far below 1 rad/s is the difference of larger terms and is held absolutely)."""
    errs = {}
    for name in FIELDS:
        if name not in out:
            continue
        a = out[name].reshape(n, -1).astype(float)
        b = np.asarray(ref[name], float).reshape(n, -1)
        scale = np.max(np.abs(b), axis=1)
        if name == "thrust":
            scale = np.maximum(scale, np.linalg.norm(np.asarray(ref["Td"], float), axis=1))
        errs[name] = float(np.max(np.max(np.abs(a - b), axis=1) / np.maximum(scale, 1.0)))
    return errs


class _Exports(dict):
    """Registered controllers exported (float64) and compiled on first use, once per module:
    ``exports[name]`` is ``(controller, CompiledExport)``; :meth:`every` builds them all."""

    def __init__(self, tmp_path_factory):
        super().__init__()
        self._tmp = tmp_path_factory

    def __missing__(self, name):
        ctl = build_comparison_controller(name, "paper-case1")
        ex = export_c(ctl, name=name, prefix="ctl_" + name.replace("-", "_"))
        self[name] = (ctl, CompiledExport(ex, self._tmp.mktemp(name)))
        return self[name]

    def every(self):
        return [self[name] for name in CONTROLLERS]


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    return _Exports(tmp_path_factory)


@pytest.fixture(scope="module")
def paper32(tmp_path_factory):
    ctl = build_comparison_controller("paper", "paper-case1")
    ex = export_c(ctl, name="paper", precision="float32", prefix="paper32")
    return ctl, ex, CompiledExport(ex, tmp_path_factory.mktemp("paper32"))


def check_against_jax(ctl, lib, n, seed, bound, fields=FIELDS):
    p = state_size(ctl)
    rows = lib.pack(*states(n, p, seed))
    out, rc = lib(rows)
    assert np.all(rc == 0), np.bincount(rc)
    ref = jax_outputs(ctl, rows, lib.dtype)
    errs = relative_errors(out, ref, n)
    assert all(errs[f] <= bound for f in fields if f in errs), errs
    return rows, out, ref


@pytest.mark.parametrize(
    "name",
    fast_subset(
        list(CONTROLLERS), ["paper", "nested-integral", "pid-antiwindup", "px4", "synergistic-ac", "heading-hold"]
    ),
)
def test_float64_export_equals_jax(compiled, name):
    ctl, lib = compiled[name]
    rows, out, ref = check_against_jax(ctl, lib, CHUNK, 1, 1e-12)
    layout = ctl.initial_state().layout()
    assert ("z_next" in out) == bool(layout) and lib.n_in == 18 + sum(part.size for part in layout)
    if not layout:
        return
    # the flowing parts move by one forward-Euler step of the period; a hybrid law's logic and jump
    # count are the jump map's (applied first, as the digital loop does) and do not flow
    z = rows[:, 18:]
    held = np.zeros(z.shape[1], bool)
    for part in layout:
        if part.name in ("logic", "jumps"):
            held[part.offset : part.offset + part.size] = True
    assert held.any() == ctl.hybrid
    np.testing.assert_array_equal(out["z_next"][:, ~held], z[:, ~held] + 0.002 * out["z_dot"][:, ~held])
    np.testing.assert_array_equal(out["z_dot"][:, held], 0.0)
    np.testing.assert_allclose(out["z_next"][:, held], ref["z"][:, held], rtol=1e-12, atol=1e-12)
    if ctl.hybrid:  # the random states include some in the jump set: the C step jumped there
        jumps = next(part for part in layout if part.name == "jumps").offset
        assert np.any(out["z_next"][:, jumps] == z[:, jumps] + 1.0)


def test_float32_export_within_bound(paper32):
    ctl, ex, lib = paper32
    check_against_jax(ctl, lib, CHUNK, 2, 1e-4, ("thrust", "torque"))


@pytest.mark.slow
def test_every_export_on_10000_states(compiled, paper32):
    for ctl, lib in compiled.every():
        check_against_jax(ctl, lib, 10_000, 3, 1e-12)
    ctl, _, lib32 = paper32
    check_against_jax(ctl, lib32, 10_000, 4, 1e-4, ("thrust", "torque"))


def test_parameters_are_read_at_run_time(compiled):
    """Other gains and another target through the params struct equal a controller built with them."""
    ctl, lib = compiled["paper"]
    other = eqx.tree_at(
        lambda c: (c.pmpc.K1, c.goal.set_point.position), ctl, (ctl.pmpc.K1 * 1.7, jnp.array([1.0, -2.0, 0.5]))
    )
    rows = lib.pack(*states(CHUNK, 0, 5))
    out, rc = lib(rows, param_values(other))
    assert np.all(rc == 0)
    errs = relative_errors(out, jax_outputs(other, rows, np.float64), CHUNK)
    assert max(errs.values()) <= 1e-12, errs


@given(
    where=st.integers(0, 17),
    bad=st.sampled_from([np.nan, np.inf, -np.inf]),
    field=st.sampled_from(["input", "param"]),
)
def test_non_finite_input_gives_a_code_and_zero_outputs(compiled, where, bad, field):
    ctl, lib = compiled["nested-integral"]
    rows = lib.pack(*states(1, state_size(ctl), 6))
    params = lib.default_params.copy()
    if field == "input":
        rows[0, where] = bad
    else:
        params[where] = bad
    out, rc = lib(rows, params)
    assert rc[0] == (1 if field == "input" else 2)
    for value in out.values():
        assert np.all(value == 0)


def test_non_finite_result_gives_code_3(compiled):
    """A zero mass gives an infinite thrust direction: code 3, outputs zero."""
    ctl, lib = compiled["paper"]
    params = param_values(eqx.tree_at(lambda c: c.vehicle.mass, ctl, jnp.asarray(0.0)))
    out, rc = lib(lib.pack(*states(1, 0, 7)), params)
    assert rc[0] == 3 and all(np.all(v == 0) for v in out.values())


def test_header_lays_out_z_by_part():
    """``z[]`` part by part: an offset and a size macro per part, in the state's layout (the PMPC's
    integral state, then a hybrid law's logic and jump count); the step jumps first; the set point's
    parameters are named by their pytree path; a static controller has no ``z`` at all."""
    ex = export_c(build_comparison_controller("synergistic-integral", "paper-case1"), prefix="si")
    for macro, value in (
        ("SI_Z_DIM", 5),
        ("SI_Z_PMPC", 0),
        ("SI_Z_PMPC_SIZE", 3),
        ("SI_Z_LOGIC", 3),
        ("SI_Z_LOGIC_SIZE", 1),
        ("SI_Z_JUMPS", 4),
        ("SI_Z_JUMPS_SIZE", 1),
    ):
        assert f"#define {macro} {value}\n" in ex.header, macro
    assert "SI_Z_EXTRACTION" not in ex.header  # an empty part has no place in z[]
    assert "the jump map, then" in ex.header
    assert [f.name for f in ex.inputs] == ["x", "v", "R", "w", "z"] and ex.inputs[-1].shape == (5,)
    names = [f.name for f in ex.params]
    assert "goal_set_point_position" in names and "goal_set_point_attitude" in names
    assert "target_position" not in names
    static = export_c(build_comparison_controller("paper", "paper-case1"), prefix="pp")
    assert [f.name for f in static.inputs] == ["x", "v", "R", "w"] and "PP_Z_DIM" not in static.header
    assert "z_next" not in [f.name for f in static.outputs] and "the jump map" not in static.header


def test_quaternion_to_rotation_equals_jax(tmp_path):
    """The generated scalar-first quaternion map against vtolpc's, unnormalised quaternions included."""
    ex = export_c(build_comparison_controller("linear-pd", "paper-case1"), prefix="q")
    lib = CompiledExport(ex, tmp_path)
    fn = lib._lib.q_rotation_from_quaternion
    fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    rng = np.random.default_rng(8)
    for q in [*rng.normal(size=(50, 4)) * 3, np.array([0.0, 1.0, 0.0, 0.0])]:
        R = np.zeros((3, 3))
        assert fn(q.ctypes.data, R.ctypes.data) == 0
        np.testing.assert_allclose(R, np.asarray(rotation_from_quaternion(q)), rtol=0, atol=1e-15)
    for q in (np.zeros(4), np.array([1.0, np.nan, 0.0, 0.0])):
        R = np.ones((3, 3))
        assert fn(q.ctypes.data, R.ctypes.data) == 1 and np.all(R == 0)


def test_float32_source_has_no_double(paper32, tmp_path):
    """No double type, literal or function: the source compiles under -Wdouble-promotion -Werror."""
    _, ex, _ = paper32
    assert "double" not in ex.source and "double" not in ex.header
    ex.write(tmp_path)
    cmd = [c_compiler(), *STRICT_FLAGS, "-Wdouble-promotion", "-Wfloat-conversion", "-c", str(tmp_path / "paper32.c")]
    subprocess.run(cmd + ["-o", str(tmp_path / "p.o")], check=True, capture_output=True)


@pytest.mark.skipif(
    ARM_CC is None,
    reason="arm-none-eabi-gcc with newlib not installed (Debian packages gcc-arm-none-eabi, libnewlib-arm-none-eabi)",
)
def test_cortex_m4_build_has_no_double_operation(paper32, tmp_path):
    """The float32 export cross-compiles for a Cortex-M4F with no double-precision helper call,
    under 16 KiB of code and 4,000 floating-point instructions."""
    _, ex, _ = paper32
    ex.write(tmp_path)
    obj = tmp_path / "paper32.o"
    subprocess.run(
        [ARM_CC, *STRICT_FLAGS[:-1], *ARM_FLAGS, "-c", str(tmp_path / "paper32.c"), "-o", str(obj)], check=True
    )
    symbols = subprocess.run(["arm-none-eabi-nm", str(obj)], check=True, capture_output=True, text=True).stdout
    assert "__aeabi_d" not in symbols and "sqrtf" in symbols
    assert not any(s.split()[-1] in ("sqrt", "tanh", "exp", "sin", "cos") for s in symbols.splitlines())
    sizes = subprocess.run(["arm-none-eabi-size", "-A", str(obj)], check=True, capture_output=True, text=True).stdout
    text = int(next(line.split()[1] for line in sizes.splitlines() if line.startswith(".text")))
    asm = subprocess.run(
        ["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(obj)], check=True, capture_output=True, text=True
    ).stdout
    mnemonics = [line.split("\t")[1].split()[0] for line in asm.splitlines() if line.count("\t") >= 1 and ":\t" in line]
    fp = [m for m in mnemonics if m.startswith("v")]
    assert not any(m.endswith(".f64") for m in fp)
    assert text < 16 * 1024 and len(fp) < 4000, (text, len(fp))


EMULATED_ARM = bool(shutil.which("arm-linux-gnueabihf-gcc") and shutil.which("qemu-arm"))


@pytest.mark.skipif(
    not EMULATED_ARM,
    reason="arm-linux-gnueabihf-gcc or qemu-arm not installed (Debian packages gcc-arm-linux-gnueabihf, "
    "libc6-dev-armhf-cross, qemu-user)",
)
@pytest.mark.parametrize(
    ("precision", "bound", "fields"), [("float64", 1e-12, FIELDS), ("float32", 1e-4, ("thrust", "torque"))]
)
def test_export_on_emulated_arm_equals_jax(precision, bound, fields, tmp_path):
    """The export cross-compiled for 32-bit ARM (hardware floating point) and run under QEMU gives
    JAX's controller on the same random states, upside-down and near-singular attitudes included."""
    ctl = build_comparison_controller("paper", "paper-case1")
    ex = export_c(ctl, name="paper", precision=precision, prefix="paper_arm")
    lib = EmulatedExport(ex, tmp_path)
    assert lib.dtype == np.dtype(precision)
    check_against_jax(ctl, lib, CHUNK, 3, bound, fields)


def test_an_unsupported_primitive_is_named():
    """A program with the inverse error function (no C99 function) is refused, naming it."""
    closed = jax.make_jaxpr(lambda a, b: [a, jax.scipy.special.erfinv(a)])(np.zeros(1), np.zeros(1))
    prog, _, flat, _, _ = scalarize(closed, np.float64)
    with pytest.raises(NativeUnsupported, match="erf_inv"):
        emit_c(prog, flat[1:], inputs=["a"], params=[], targets=["b"], prefix="x_")


def test_a_random_draw_is_refused_naming_the_hash():
    """A program that draws random bits (the Threefry hash, a vector helper of the native engine
    with no C99 counterpart) is refused, naming it."""

    def draw(a, key):
        bits = jax.random.bits(jax.random.wrap_key_data(key), (2,), jnp.uint32)
        return [a + bits[0].astype(a.dtype), key]

    closed = jax.make_jaxpr(draw)(np.zeros(()), np.zeros(2, np.uint32))
    prog, _, flat, _, _ = scalarize(closed, np.float64)
    with pytest.raises(NativeUnsupported, match="threefry2x32"):
        emit_c(prog, flat[:1], inputs=["a", "k0", "k1"], params=[], targets=["b"], prefix="x_")


@pytest.mark.parametrize("prefix", ["1abc", "a-b", "int", "__x", "_Abc", "", "x" * 41])
def test_bad_prefix_is_refused(prefix):
    with pytest.raises(ValueError, match="prefix"):
        check_prefix(prefix)


@pytest.mark.slow
def test_software_in_the_loop_equals_jax_trajectory(compiled):
    """The exported float64 C flies the digital loop (500 Hz) on the paper's cases: its
    trajectory equals the JAX controller's to 1e-9 m."""
    _, lib = compiled["paper"]
    for case in ("paper-case1", "paper-case2"):
        sc = get_scenario(case)
        ctl = build_comparison_controller("paper", sc)
        timing = vtolpc.Timing(t_final=1.0, dt=0.002, control="digital", control_rate=500.0)
        sil = vtolpc.simulate(ExportedController(ctl, lib), sc.initial, timing, plant=sc.vehicle, engine="xla")
        ref = vtolpc.simulate(ctl, sc.initial, timing, plant=sc.vehicle)
        assert np.max(np.abs(sil.x - ref.x)) <= 1e-9
        assert np.max(np.abs(sil.R - ref.R)) <= 1e-9


def test_software_in_the_loop_flies_a_hybrid_law_on_a_moving_goal(tmp_path):
    """The exported C of ``synergistic-ac`` tracking ``circle-upside-down`` flies the digital loop
    (500 Hz) under the paper's attitude noise with its own jump map: the same jumps at the same
    samples, the same logic and clock, and the trajectory to 1e-12 m (measured 1.4e-14 m, 19
    jumps over 2 s for seed 1; the first second has some of them)."""
    sc = vtolpc.get_scenario("circle-upside-down")
    ctl = build_comparison_controller("synergistic-ac", sc)
    lib = CompiledExport(export_c(ctl, prefix="hyb"), tmp_path)
    timing = vtolpc.Timing(t_final=1.0, dt=0.002, control="digital", control_rate=500.0)
    noise = vtolpc.Perturbations(measurement=vtolpc.MeasurementNoise(attitude_bound=0.5, gyro_bound=0.5))
    runs = [
        vtolpc.simulate(c, sc.initial, timing, noise, plant=sc.vehicle, seed=1, engine="xla")
        for c in (ExportedController(ctl, lib), ctl)
    ]
    sil, ref = runs
    assert ref.jumps[-1] >= 1
    np.testing.assert_array_equal(sil.jumps, ref.jumps)
    np.testing.assert_array_equal(sil.z.logic, ref.z.logic)
    np.testing.assert_array_equal(sil.z.goal["clock"], ref.z.goal["clock"])
    assert np.max(np.abs(sil.x - ref.x)) <= 1e-12 and np.max(np.abs(sil.R - ref.R)) <= 1e-12


def test_cli_writes_the_two_files(tmp_path):
    out = tmp_path / "gen"
    result = invoke("export", "nested-integral", "--out", out, "--prefix", "ni", "--precision", "float32")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["ni.c", "ni.h"]
    header = (out / "ni.h").read_text()
    assert "ni_params" in header and "NI_PARAMS_DEFAULT" in header and "NestedSaturationIntegral" in header


def test_cli_exports_a_scenarios_own_gains(tmp_path):
    """``scenario`` exports the scenario's own modules: crazyflie-hover's gains, scaled to the
    Crazyflie, not the paper's (which would be two orders of magnitude too stiff for its inertia)."""
    out = tmp_path / "cf"
    result = invoke("export", "scenario", "--scenario", "crazyflie-hover", "--out", out)
    assert result.exit_code == 0, result.output
    header = (out / "vtolpc_crazyflie_hover.h").read_text()
    listed = {}
    for line in header.splitlines():
        name, eq, values = line.lstrip(" *").partition("=")
        if eq and name.strip() in ("attitude_K_R", "vehicle_mass"):
            listed[name.strip()] = np.array([float(v) for v in values.split(",")])
    sc = vtolpc.get_scenario("crazyflie-hover")
    np.testing.assert_allclose(listed["attitude_K_R"], np.ravel(sc.attitude.K_R), rtol=1e-9)
    np.testing.assert_allclose(listed["vehicle_mass"], [sc.vehicle.mass], rtol=1e-9)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("nope",), ("unknown controller", "paper", "'scenario'")),
        (("paper", "--prefix", "9x"), ("--prefix", "C identifier")),
        (("paper", "--precision", "half"), ("--precision",)),
        (("paper", "--scenario", "nowhere"), ("nowhere",)),
        (("paper", "--scenario", "paper-case1", "--config", "x.toml"), ("not both",)),
        (("paper", "--control-rate", "0"), ("--control-rate",)),
    ],
)
def test_cli_bad_input(tmp_path, args, words):
    out = tmp_path / "gen"
    assert_one_line_error(invoke("export", *args, "--out", out), 2, *words)
    assert not out.exists()


def test_cli_unwritable_out(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert_one_line_error(invoke("export", "paper", "--out", blocker), 2, "not a directory")
    assert_one_line_error(invoke("export", "paper", "--out", blocker / "sub"), 2, "cannot be written")
    assert blocker.read_text() == ""


def test_cli_help():
    result = invoke("export", "--help")
    assert result.exit_code == 0 and "Usage" in result.stdout
    for word in ("issue", "SPEC", "GitHub"):
        assert word not in result.stdout, word


def test_cli_unsupported_primitive_is_named(tmp_path, monkeypatch):
    """A controller the exporter cannot write: the primitive named, exit 2, nothing written."""

    def refuse(*args, **kwargs):
        raise NativeUnsupported("primitive le_to")

    monkeypatch.setattr(c_export, "export_c", refuse)
    out = tmp_path / "gen"
    assert_one_line_error(invoke("export", "paper", "--out", out), 2, "cannot be exported", "le_to")
    assert not out.exists()
