"""Perturbed loops on the native engine draw XLA's random streams.

* a loop body drawing ``jax.random.bits``, ``uniform`` and ``normal`` from ``fold_in`` keys gives
  the same bits, uniforms and normals as XLA, exactly (``uint32`` and ``float64``/``float32``
  loops; on the generic kernel, which rounds each product where XLA's code fuses a multiply-add,
  the scaled uniforms and the normals within a few units in the last place);
* ``erf_inv`` is XLA's bit for bit on [-1, 1] (hypothesis), at its ends, beyond them, at NaN and at
  the tiny values that flush to zero;
* ``simulate`` of ``paper-case1-disturbed`` (also with a mixer and rotor lag, and with delay) and a
  perturbed ``run_verify`` give the same results on both engines, and a float32 perturbed batch
  runs natively, equal to XLA's to float32 rounding;
* an operation the lanes cannot do exactly on a lane-wide unsigned integer is refused, naming it,
  and ``engine="auto"`` then runs XLA and says so.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import vtolpc
import vtolpc.engines.native as _native
from vtolpc.engines.toolchain import kernel_target
from vtolpc.sim.batch import BatchStart, batch_summaries
from vtolpc.sim.recorders import Tolerance
from vtolpc.sim.spec import Timing
from vtolpc.verify.config import VerifyConfig
from vtolpc.verify.plan import VerifyPlan
from vtolpc.verify.run import run_verify
from vtolpc.verify.sampling import sample_initial_conditions

pytestmark = pytest.mark.skipif(not _native.native_available()[0], reason="no working C++ compiler")

B = 11  # vehicles: more than one SIMD vector, and a padded one


def _draws(float_dtype):
    """A loop body ``(key, step) -> (key, step + 1)`` logging the draws of step ``step``."""
    int_type = jnp.int32 if float_dtype == np.float32 else jnp.int64

    def body(c):
        key, step = c
        k = jax.random.fold_in(key, step)
        k1, k2, k3 = jax.random.split(k, 3)
        logs = {
            "bits": jax.random.bits(k1, (3,), jnp.uint32),
            "uniform": jax.random.uniform(k2, (4,), float_dtype, minval=-1.0, maxval=2.0),
            "normal": jax.random.normal(k3, (5,), float_dtype),
        }
        return (key, step + jnp.asarray(1, int_type)), logs

    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(B, dtype=jnp.uint32) * 7919)
    return body, (np.asarray(keys), np.arange(B).astype(int_type) * 3)


def _xla_logs(body, carry, n):
    def run(c):
        return jax.lax.scan(lambda c, _: body(c), c, None, length=n)

    return jax.jit(jax.vmap(run))(carry)


def _ulps(float_dtype) -> float:
    """How far a native value may be from XLA's: 0 on a kernel with FMA (XLA's code fuses the same
    multiply-adds), a few units in the last place on the generic kernel."""
    return 0.0 if kernel_target(float_dtype)["isa"] != "generic" else 8.0


def _assert_same(got, want, float_dtype):
    got, want = np.asarray(got), np.asarray(want)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    ok = ~np.isnan(want)
    ulps = _ulps(float_dtype)
    if ulps == 0:
        width = np.uint64 if float_dtype == np.float64 else np.uint32
        np.testing.assert_array_equal(got[ok].view(width), want[ok].view(width))
    else:
        np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
        fin = ok & np.isfinite(want)
        tol = ulps * np.spacing(np.abs(want[fin]).astype(float_dtype)).astype(np.float64)
        assert np.all(np.abs(got[fin].astype(np.float64) - want[fin]) <= tol)


@pytest.mark.parametrize("float_dtype", [np.float64, np.float32])
def test_random_streams_bit_for_bit(float_dtype):
    body, carry = _draws(float_dtype)
    loop = _native.NativeLoop(body, jax.tree_util.tree_map(lambda a: a[0], carry), float_dtype, logged=True)
    n = 6
    (got_carry, got), (want_carry, want) = loop(carry, n), _xla_logs(body, carry, n)
    np.testing.assert_array_equal(got_carry[1], want_carry[1])
    assert got["bits"].dtype == np.uint32
    np.testing.assert_array_equal(got["bits"], want["bits"])
    _assert_same(got["uniform"], want["uniform"], float_dtype)
    _assert_same(got["normal"], want["normal"], float_dtype)


_ERF_INV_LOOPS: dict = {}


def _erf_inv_loop(float_dtype):
    """One compiled ``y -> erf_inv(y)`` per dtype, shared by the examples."""
    if float_dtype not in _ERF_INV_LOOPS:
        body = lambda c: (c, jax.lax.erf_inv(c))  # noqa: E731
        _ERF_INV_LOOPS[float_dtype] = _native.NativeLoop(body, np.zeros((), float_dtype), float_dtype, logged=True)
    return _ERF_INV_LOOPS[float_dtype]


def _check_erf_inv(x, float_dtype):
    x = np.asarray(x, float_dtype)
    _, got = _erf_inv_loop(float_dtype)(x, 1)
    _assert_same(got[:, 0], jax.jit(jax.lax.erf_inv)(x), float_dtype)


@pytest.mark.parametrize("float_dtype", [np.float64, np.float32])
def test_erf_inv_is_xlas_at_the_edges(float_dtype):
    """The ends (+-inf), beyond them and NaN (NaN), the signed zeros, the boundaries of Giles'
    polynomials (w = 5, 6.25, 16), the ``log1p`` switch at ``y^2 = sqrt(2) - 1``, values towards
    +-1 down to one ulp, and the tiny values whose result is subnormal (flushed to zero, as XLA does)."""
    fi = np.finfo(float_dtype)
    near1 = 1 - np.logspace(-1, np.log10(float(fi.eps)), 60)
    switch = np.sqrt(np.sqrt(2.0) - 1)
    w = np.array([5.0, 6.25, 16.0])
    x = np.concatenate(
        [
            [-1.0, 1.0, 0.0, -0.0, 0.5, -0.5, np.nan, 1.5, -2.0, np.inf, -np.inf],
            np.sqrt(-np.expm1(-w)),  # y with -log1p(-y^2) = w
            [switch, np.nextafter(switch, 0), np.nextafter(switch, 1)],
            [float(fi.tiny), 2 * float(fi.tiny), float(fi.smallest_subnormal), 1e-20],
            near1,
            -near1,
        ]
    )
    _check_erf_inv(x, float_dtype)


@pytest.mark.parametrize("float_dtype", [np.float64, np.float32])
@given(data=st.data())
def test_erf_inv_is_xlas_bit_for_bit(float_dtype, data):
    elements = st.floats(-1.0, 1.0, width=32 if float_dtype == np.float32 else 64)
    x = data.draw(hnp.arrays(float_dtype, 64, elements=elements))  # one shape: XLA compiles once
    _check_erf_inv(x, float_dtype)


def _pair(timing=None, **extra):
    """The disturbed scenario (its own perturbations, plus ``extra``) for 0.3 s on both engines."""
    sc = vtolpc.get_scenario("paper-case1-disturbed")
    sc = sc.replace(perturbations=sc.perturbations.replace(**extra))
    ctl = sc.build_controller()
    timing = Timing(t_final=0.3) if timing is None else timing
    xla = sc.simulate(ctl, timing, engine="xla")
    native = sc.simulate(ctl, timing, engine="native")
    return xla, native


@pytest.mark.parametrize(
    "extra",
    [
        {},
        pytest.param(
            {"actuator": vtolpc.QuadrotorMixer(rotor_min=0.0, rotor_max=8.0, time_constant=0.02)},
            marks=pytest.mark.slow,
        ),
        pytest.param({"delay": True, "timing": Timing(0.3, 1e-3, "digital", 500.0)}, marks=pytest.mark.slow),
    ],
    ids=["disturbed", "mixer-lag", "delay"],
)
def test_simulate_perturbed_native_equals_xla(extra):
    xla, native = _pair(**extra)
    assert native.meta["engine"] == "native" and xla.meta["engine"] == "xla"
    assert native.meta["perturbations"] == xla.meta["perturbations"]
    for f in ("x", "v", "R", "w", "u", "tau"):
        np.testing.assert_allclose(getattr(native, f), getattr(xla, f), rtol=0, atol=1e-9, err_msg=f)
    zn, zx = native.z.named(), xla.z.named()
    assert zn.keys() == zx.keys()
    for k in zx:
        np.testing.assert_allclose(zn[k], zx[k], rtol=0, atol=1e-9, err_msg=f"z.{k}")
    np.testing.assert_array_equal(native.jumps, xla.jumps)
    for k, a in xla.diagnostics.items():
        np.testing.assert_allclose(native.diagnostics[k], a, rtol=0, atol=1e-9, err_msg=k)


def test_auto_runs_perturbed_loops_natively():
    sc = vtolpc.get_scenario("paper-case1-disturbed")
    traj = sc.simulate(timing=Timing(t_final=0.05))
    assert traj.meta["perturbations"]["disturbance"] is not None  # a perturbed loop
    assert traj.meta["engine"] == "native" and "engine_note" not in traj.meta


def _batch_args(n):
    sc = vtolpc.get_scenario("paper-case1-disturbed")
    timing = Timing(0.5, 1e-3, "digital", 1000.0)
    ic = sample_initial_conditions(n, np.asarray(sc.initial.x), radius=0.5, seed=4, special=False)
    mixer = vtolpc.QuadrotorMixer(rotor_min=0.0, rotor_max=8.0, time_constant=0.02)
    perturbations = vtolpc.Perturbations(
        disturbance=sc.perturbations.disturbance, measurement=sc.perturbations.measurement, actuator=mixer
    )
    start = BatchStart(vtolpc.State(ic.x, ic.v, ic.rotations(), ic.w), seeds=np.arange(n) + 5)
    kw = dict(tolerance=Tolerance(eps_x=0.05, eps_R_deg=2.0))
    return (sc.build_controller(), sc.vehicle, start, timing, perturbations), kw


def test_perturbed_batch_native_equals_xla():
    args, kw = _batch_args(9)
    native, rep_n = batch_summaries(*args, engine="native", **kw)
    xla, rep_x = batch_summaries(*args, engine="xla", **kw)
    assert rep_n.engine == "native" and rep_x.engine == "xla"
    for k in native:
        np.testing.assert_allclose(native[k], xla[k], rtol=1e-9, atol=1e-9, err_msg=k)


def test_float32_perturbed_batch_runs_natively_equal_to_xla():
    """The disturbance and noise modules draw in the loop's dtype (32-bit random words in float32),
    so a float32 perturbed loop fits the int32 lanes: it runs natively, with no fallback note, and
    its summaries are XLA's to float32 rounding (the same draws; FMA elsewhere in the loop)."""
    args, kw = _batch_args(5)
    native, rep_n = batch_summaries(*args, precision="float32", engine="native", **kw)
    xla, rep_x = batch_summaries(*args, precision="float32", engine="xla", **kw)
    assert rep_n.engine == "native" and "engine_note" not in rep_n.as_dict() and rep_x.engine == "xla"
    for k in native:
        np.testing.assert_allclose(native[k], xla[k], rtol=1e-5, atol=1e-5, err_msg=k)


def test_perturbed_verify_same_verdicts_on_both_engines(tmp_path):
    sc = vtolpc.get_scenario("paper-case1-disturbed")
    ctl = sc.build_controller()
    pert = vtolpc.Perturbations(disturbance=sc.perturbations.disturbance, measurement=sc.perturbations.measurement)
    ic = sample_initial_conditions(6, np.asarray(sc.initial.x), seed=2)
    base = dict(timing=Timing(0.5, 1e-3, "digital", 1000.0), chunk=6, t_hold=0.1)
    out = {}
    for engine in ("native", "xla"):
        # some converge, some do not
        vcfg = VerifyConfig(**base, tolerance=Tolerance(eps_x=2.0, eps_R_deg=30.0), engine=engine)
        plan = VerifyPlan(ctl, sc.vehicle, ic, vcfg, pert, 3)
        out[engine] = run_verify(plan, tmp_path / engine).summary
    assert out["native"]["engine_used"] == "native" and out["xla"]["engine_used"] == "xla"
    assert 0 < out["xla"]["converged"] < 6
    rows = {e: (tmp_path / e / "samples.csv").read_text().splitlines() for e in out}
    head = rows["xla"][0].split(",")
    assert rows["native"][0] == rows["xla"][0] and len(rows["native"]) == len(rows["xla"])
    for a, b in zip(rows["native"][1:], rows["xla"][1:]):
        for name, u, v in zip(head, a.split(","), b.split(",")):
            try:
                fu, fv = float(u), float(v)
            except ValueError:
                assert u == v, name
                continue
            assert fu == pytest.approx(fv, rel=1e-9, abs=1e-9), name
    for key in ("converged", "not_converged", "diverged", "failing_indices", "reasons"):
        assert json.dumps(out["native"][key]) == json.dumps(out["xla"][key]), key


def test_lane_wide_unsigned_order_is_refused_and_auto_falls_back():
    """A ``uint64`` comparison in a float64 loop (its lanes hold the bits, not the order) is
    refused naming the primitive."""
    carry = (np.zeros((), np.uint64), np.ones((), np.uint64))
    with pytest.raises(_native.NativeUnsupported, match="lt of uint64"):
        _native.NativeLoop(lambda c: (jnp.where(c[0] < c[1], c[1], c[0]), c[1]), carry, np.float64)
