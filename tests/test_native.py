"""The native engine (:mod:`vtolpc.engines`): a traced loop body compiled to SIMD C++.

What must hold:

* the kernel computes what JAX computes, primitive by primitive (property tests over random
  inputs, NaN and infinity semantics included, in float64 and float32);
* ``batch_summaries(engine="native")`` equals ``engine="xla"`` for every registered controller,
  in digital and continuous control (to rounding), and in float32 the verdicts agree;
* lanes are independent (a NaN sample, the padding of a batch to whole SIMD vectors);
* what it cannot run is refused with the reason, and ``engine="auto"`` then runs XLA and says so.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vtolpc.engines.native as _native
import vtolpc.engines.toolchain as _toolchain
from _support import fast_subset
from vtolpc.analysis.comparison import build_comparison_controller
from vtolpc.control.registry import CONTROLLERS
from vtolpc.model.disturbances import ConstantDisturbance
from vtolpc.model.vehicle import State
from vtolpc.scenarios.library import get_scenario
from vtolpc.sim.batch import batch_summaries
from vtolpc.sim.recorders import Tolerance
from vtolpc.sim.spec import Perturbations, Timing
from vtolpc.verify.sampling import sample_initial_conditions

pytestmark = pytest.mark.skipif(not _native.native_available()[0], reason="no working C++ compiler")


# ----------------------------------------------------------------------------- primitives
def _kitchen_sink(c):
    """A body that uses most primitives the scalariser knows."""
    a, b, M, k, flag = c
    r = jnp.stack([jnp.tanh(a[0]), jnp.sqrt(jnp.abs(a[1])), jax.lax.rsqrt(1.0 + a[2] ** 2)])
    s = jnp.exp(-(a**2)) + jnp.log1p(b**2) + jnp.sin(a) * jnp.cos(b) + jnp.arctan2(a, b) + jnp.expm1(0.1 * b)
    s = s + jnp.log(2.0 + a) + jnp.arcsin(jnp.clip(b, -1, 1)) + jnp.power(1.5 + jnp.abs(a), b) + jnp.cbrt(b)
    M2 = M @ M.T + jnp.outer(a, b) + jnp.cross(a, b)[:, None] + jnp.einsum("ij,jk->ik", M, M.T)
    e = jnp.einsum("ij,j->i", M, b) + jnp.linalg.norm(M, axis=0)
    m = jnp.maximum(a, b) - jnp.minimum(a, b) + jnp.clip(a, -0.5, 0.5) + jnp.sign(b) + jnp.floor(a) + jnp.round(b)
    m = m + jnp.ceil(a) + jax.nn.sigmoid(b) + jnp.sinh(0.1 * a) + jnp.arctanh(0.5 * jnp.tanh(b))
    i = jnp.argmax(jnp.abs(b))
    pick = b[i] + M[i, jnp.argmin(a)] + jnp.max(M) + jnp.min(M[:, 1]) + jnp.prod(jnp.abs(a) + 0.5)
    branch = jax.lax.cond(flag, lambda: a * 2.0, lambda: -a)
    loop = jax.lax.fori_loop(0, 3, lambda j, x: x * 0.5 + j, a)
    k2 = k + jnp.sum(a > 0).astype(k.dtype) * 2 - (k // 3) + jnp.where(flag, 1, -1) + (k % 5) + jnp.abs(k - 7)
    flag2 = ((jnp.sum(a) > 0) ^ flag) | (jnp.all(b < 0.9) & jnp.any(a >= 0.1))
    new_a = r + s + m + branch + loop + pick + 1e-3 * jnp.sum(M2, axis=1) + e + jnp.where(a > b, a, b) / (1 + b**2)
    new_a = new_a + k2.astype(a.dtype) * 0.01 + flag.astype(a.dtype) + jnp.asarray(k > 3, a.dtype)
    new_a = new_a.at[1].set(new_a[0] * a[1]) + jnp.flip(a) + jnp.concatenate([a[1:], a[:1]])
    return (new_a, b * 0.5 + jnp.mean(a), M2 * 0.1 + jnp.transpose(M), k2, flag2)


def _nan_rules(c):
    """NaN and infinity: max/min propagate NaN (as XLA), is_finite, argmax picks the first NaN."""
    a, b, M, k, flag = c
    out = jnp.stack([jnp.maximum(a[0], b[0]), jnp.minimum(a[1], b[1]), jnp.isfinite(a[2]).astype(a.dtype)])
    i = jnp.argmax(a).astype(k.dtype) + 10 * jnp.argmin(b).astype(k.dtype)
    return (out, b, M, i, jnp.isnan(a[0]) | flag)


def _example(n, dtype, seed, special=False):
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1.5, 1.5, (n, 3))
    b = rng.uniform(-0.95, 0.95, (n, 3))
    M = rng.normal(size=(n, 3, 3))
    if special:
        pool = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0])
        a = np.where(rng.random((n, 3)) < 0.5, pool[rng.integers(0, len(pool), (n, 3))], a)
        b = np.where(rng.random((n, 3)) < 0.5, pool[rng.integers(0, len(pool), (n, 3))], b)
    k = rng.integers(-20, 20, n).astype(np.int32)
    flag = rng.random(n) < 0.5
    return tuple(np.asarray(x, dtype) for x in (a, b, M)) + (k, flag)


_LOOPS: dict = {}
_REFERENCE = {body.__name__: jax.jit(jax.vmap(body)) for body in (_kitchen_sink, _nan_rules)}


def _loop(body, dtype):
    key = (body.__name__, np.dtype(dtype).name)
    if key not in _LOOPS:  # one compilation per body and dtype, shared by every example
        one = jax.tree_util.tree_map(lambda x: x[0], _example(1, dtype, 0))
        _LOOPS[key] = _native.NativeLoop(body, one, dtype)
    return _LOOPS[key]


def _assert_same(got, want, rtol, atol):
    for g, w in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
        w = np.asarray(w)
        assert g.dtype == w.dtype and g.shape == w.shape
        if np.issubdtype(w.dtype, np.floating):
            np.testing.assert_allclose(g, w, rtol=rtol, atol=atol, equal_nan=True)
        else:
            np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("dtype, rtol", [(np.float64, 1e-12), (np.float32, 2e-5)])
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.sampled_from([1, 5, 19]))
def test_kernel_computes_what_jax_computes(dtype, rtol, seed, n):
    carry = _example(n, dtype, seed)
    got = _loop(_kitchen_sink, dtype)(carry, 1)
    want = _REFERENCE["_kitchen_sink"](carry)
    _assert_same(got, want, rtol, rtol)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_nan_and_infinity_follow_xla(dtype, seed):
    carry = _example(11, dtype, seed, special=True)
    got = _loop(_nan_rules, dtype)(carry, 1)
    _assert_same(got, _REFERENCE["_nan_rules"](carry), 0, 0)


def test_many_iterations_equal_a_scan():
    """``n_iter`` applications of the body equal a ``lax.scan`` of it (the carry round-trips through registers)."""
    carry = _example(9, np.float64, 3)

    def body(c):  # a contraction, so that 50 steps stay bounded
        new = _kitchen_sink(c)
        return (0.3 * jnp.tanh(new[0]), 0.5 * jnp.tanh(new[1]), 0.2 * jnp.tanh(new[2]), new[3] % 97, new[4])

    got = _native.NativeLoop(body, jax.tree_util.tree_map(lambda x: x[0], carry), np.float64)(carry, 50, threads=2)
    want = jax.vmap(lambda c: jax.lax.scan(lambda s, _: (body(s), None), c, None, length=50)[0])(carry)
    _assert_same(got, want, 1e-11, 1e-12)


def test_unsupported_primitive_is_named():
    def body(c):
        return jax.lax.while_loop(lambda x: x < 3.0, lambda x: x + 1.0, c)

    with pytest.raises(_native.NativeUnsupported, match="while"):
        _native.NativeLoop(body, jnp.zeros(()), np.float64)


def test_body_must_keep_the_carry_shape():
    with pytest.raises(_native.NativeUnsupported, match="same"):
        _native.NativeLoop(lambda c: jnp.concatenate([c, c]), jnp.zeros(2), np.float64)


# ----------------------------------------------------------------------------- the closed loop
@pytest.fixture(scope="module")
def case1():
    sc = get_scenario("paper-case1")
    ic = sample_initial_conditions(13, np.asarray(sc.initial.x), seed=1)  # 13: not a whole number of SIMD vectors
    return sc, ic


def _start(ic):
    return State(ic.x, ic.v, ic.rotations(), ic.w)


def _both(sc, ic, ctl, timing, **kw):
    args = (ctl, sc.vehicle, _start(ic), timing)
    native, rep = batch_summaries(*args, engine="native", **kw)
    assert set(rep.as_dict()) == {"engine", "engine_toolchain"} and rep.engine == "native"
    xla, rep = batch_summaries(*args, engine="xla", **kw)
    assert rep.as_dict() == {"engine": "xla"}
    return native, xla


def _assert_summaries_equal(a, b, rtol):
    assert set(a) == set(b)
    for k in a:
        if np.issubdtype(b[k].dtype, np.floating):
            np.testing.assert_allclose(a[k], b[k], rtol=rtol, atol=rtol, err_msg=k)
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("name", fast_subset(CONTROLLERS, ["paper", "synergistic-ac"]))
def test_native_equals_xla_for_every_controller_digital(case1, name):
    sc, ic = case1
    timing = Timing(0.3, 1e-3, "digital", 500.0)  # two plant steps per control period
    native, xla = _both(sc, ic, build_comparison_controller(name, sc), timing)
    _assert_summaries_equal(native, xla, 1e-9)


@pytest.mark.parametrize("name", fast_subset(["paper", "px4"], ["paper"]))  # px4: also test_crosschecks.py
def test_native_equals_xla_continuous(case1, name):
    sc, ic = case1
    timing = Timing(0.3, 1e-3, "continuous", None)
    native, xla = _both(sc, ic, build_comparison_controller(name, sc), timing)
    _assert_summaries_equal(native, xla, 1e-9)


def test_float32_native_agrees_with_float64():
    """Case 2 from random attitudes (upside-down included) for 12 s: same verdict-relevant summaries."""
    sc = get_scenario("paper-case2")
    ic = sample_initial_conditions(24, np.asarray(sc.initial.x), seed=5)
    timing = Timing(12.0, 1e-3, "digital", 1000.0)
    args = (sc.build_controller(), sc.vehicle, _start(ic), timing)
    s32, _ = batch_summaries(*args, engine="native", precision="float32")
    s64, _ = batch_summaries(*args, engine="native")
    np.testing.assert_array_equal(s32["bad_step"], s64["bad_step"])
    assert np.all(np.abs(s32["last_violation"] - s64["last_violation"]) <= 5)  # control periods
    np.testing.assert_allclose(s32["max_z"], s64["max_z"], atol=1e-3)
    np.testing.assert_allclose(
        np.arccos(np.clip(s32["min_b3z"], -1, 1)), np.arccos(np.clip(s64["min_b3z"], -1, 1)), atol=1e-3
    )


def test_lanes_are_independent(case1):
    """A NaN sample is flagged at k = 0 and leaves the others bit-identical to their runs without it;
    a sample's result does not depend on its batch (the padding lanes of a partial vector)."""
    sc, ic = case1
    ctl = sc.build_controller()
    timing = Timing(0.2, 1e-3, "digital", 1000.0)
    x = ic.x.copy()
    x[4] = np.nan
    R = ic.rotations()
    kw = dict(tolerance=Tolerance(eps_x=0.05, eps_R_deg=2.0), engine="native")
    bad, _ = batch_summaries(ctl, sc.vehicle, State(x, ic.v, R, ic.w), timing, **kw)
    good, _ = batch_summaries(ctl, sc.vehicle, State(ic.x, ic.v, R, ic.w), timing, **kw)
    assert bad["bad_step"][4] == 0 and np.all(np.delete(bad["bad_step"], 4) == -1)
    for k in bad:
        np.testing.assert_array_equal(np.delete(bad[k], 4), np.delete(good[k], 4), err_msg=k)
    alone, _ = batch_summaries(ctl, sc.vehicle, State(ic.x[7:8], ic.v[7:8], R[7:8], ic.w[7:8]), timing, **kw)
    for k in alone:
        np.testing.assert_array_equal(alone[k][0], good[k][7], err_msg=k)


def test_perturbed_loops_run_natively(case1):
    """A perturbed batch runs on the native engine (``auto`` takes it, ``native`` runs it) with
    XLA's summaries (the random streams: tests/test_native_random.py)."""
    sc, ic = case1
    timing = Timing(0.05, 1e-3, "digital", 1000.0)
    wind = Perturbations(disturbance=ConstantDisturbance(force=(0.5, 0.0, 0.0)))
    args = (sc.build_controller(), sc.vehicle, _start(ic), timing, wind)
    native, _ = batch_summaries(*args, engine="native")
    auto, rep = batch_summaries(*args)
    assert rep.engine == "native" and rep.note is None and "engine_note" not in rep.as_dict()
    xla, _ = batch_summaries(*args, engine="xla")
    for k in xla:
        np.testing.assert_array_equal(native[k], auto[k], err_msg=k)
        np.testing.assert_allclose(native[k], xla[k], rtol=1e-9, atol=1e-9, err_msg=k)


def test_without_a_compiler_auto_falls_back(case1, monkeypatch):
    sc, ic = case1
    monkeypatch.setattr(_toolchain, "_compiler", lambda: None)
    monkeypatch.setattr(_toolchain, "_toolchain", {})
    timing = Timing(0.05, 1e-3, "digital", 1000.0)
    ctl = build_comparison_controller("lee-ac", sc)
    args = (ctl, sc.vehicle, _start(ic), timing)
    _, rep = batch_summaries(*args)
    assert rep.engine == "xla" and "no C++ compiler" in rep.note
    assert rep.as_dict()["engine_note"] == rep.note
    with pytest.raises(ValueError, match="engine='native' cannot run this loop: no C\\+\\+ compiler"):
        batch_summaries(*args, engine="native")


def test_bad_engine_is_refused(case1):
    sc, ic = case1
    timing = Timing(0.05, 1e-3, "digital", 1000.0)
    with pytest.raises(ValueError, match="engine must be one of 'auto', 'native', 'xla', got 'gpu'"):
        batch_summaries(
            sc.build_controller(),
            sc.vehicle,
            _start(ic),
            timing,
            tolerance=Tolerance(eps_x=0.05, eps_R_deg=2.0),
            engine="gpu",
        )


# ----------------------------------------------------------------------------- verify
def test_verify_engines_give_the_same_report(tmp_path):
    from vtolpc.plots.verify import read_samples_csv
    from vtolpc.verify.config import VerifyConfig
    from vtolpc.verify.plan import VerifyPlan
    from vtolpc.verify.run import run_verify

    sc = get_scenario("paper-case2")
    ic = sample_initial_conditions(10, np.asarray(sc.initial.x), seed=2)
    # case 2 settles in ~20 s, its upside-down starts in ~30 s
    base = dict(timing=Timing(24.0, 1e-3, "digital", 1000.0), t_hold=2.0, chunk=4)
    reports = {}
    for engine in ("native", "xla"):
        plan = VerifyPlan(sc.build_controller(), sc.vehicle, ic, VerifyConfig(**base, engine=engine))
        reports[engine] = run_verify(plan, tmp_path / engine).summary
        assert reports[engine]["engine_used"] == engine
    a, b = (read_samples_csv(tmp_path / e / "samples.csv") for e in ("native", "xla"))
    np.testing.assert_array_equal(a["converged"], b["converged"])
    assert 0 < reports["native"]["converged"] < len(ic)  # the horizon splits the samples: a real test of the verdicts
    for col in ("settle_time", "max_tilt_deg", "max_z", "max_thrust", "max_torque", "final_error"):
        np.testing.assert_allclose(a[col], b[col], rtol=1e-9, atol=1e-9, err_msg=col)
    with pytest.raises(ValueError, match="other settings \\(engine\\)"):
        run_verify(
            VerifyPlan(sc.build_controller(), sc.vehicle, ic, VerifyConfig(**base, engine="xla")),
            tmp_path / "native",
            resume=True,
        )


# ----------------------------------------------------------------------------- simulate
def _traj_close(a, b, tol):
    for name in ("x", "v", "R", "w", "u", "tau"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=tol, atol=tol, err_msg=name)
    za, zb = a.z.named(), b.z.named()
    assert za.keys() == zb.keys()
    for name in za:
        np.testing.assert_allclose(za[name], zb[name], rtol=tol, atol=tol, err_msg=f"z.{name}")
    np.testing.assert_array_equal(a.jumps, b.jumps)
    for k in ("Rr", "wr", "wr_dot", "tau_d"):
        np.testing.assert_allclose(a.diagnostics[k], b.diagnostics[k], rtol=tol, atol=tol, err_msg=k)


@pytest.mark.parametrize("control, rate", [("continuous", None), ("digital", 250.0)])
@pytest.mark.parametrize("name", fast_subset(["paper", "heading-hold", "px4"], ["paper"]))
def test_simulate_native_equals_xla(name, control, rate):
    import vtolpc

    sc = get_scenario("paper-case2")
    ctl = build_comparison_controller(name, sc)
    timing = Timing(t_final=2.0, control=control, control_rate=rate)
    a = vtolpc.simulate(ctl, sc.initial, timing, engine="native")
    b = vtolpc.simulate(ctl, sc.initial, timing, engine="xla")
    assert a.meta["engine"] == "native" and b.meta["engine"] == "xla"
    _traj_close(a, b, 1e-10)


def test_new_gains_reuse_the_kernel_and_are_read_at_run_time():
    """The gains are parameters of the kernel, not constants in it: a controller with other gains
    (the same zero pattern) runs on the same compiled loop, and its trajectory is its own (it
    equals XLA's for those gains, not the first controller's)."""
    import vtolpc

    sc = get_scenario("paper-case1")
    slow = vtolpc.PositionController(
        vtolpc.NestedSaturation(),
        vtolpc.FixedHeadingExtraction(),
        vtolpc.ChaturvediAttitude(K_R=120.0, K_w=np.diag([5.0, 6.0, 7.0]), a=(1.2, 1.5, 1.9)),
        sc.vehicle,
        sc.target,
    )
    timing = Timing(t_final=1.0, control="digital", control_rate=500.0)
    first = vtolpc.simulate(sc.build_controller(), sc.initial, timing, engine="native")
    n_loops = len(_native._LOOPS)
    second = vtolpc.simulate(slow, sc.initial, timing, engine="native")
    assert len(_native._LOOPS) == n_loops  # no new kernel
    _traj_close(second, vtolpc.simulate(slow, sc.initial, timing, engine="xla"), 1e-10)
    assert np.max(np.abs(second.tau - first.tau)) > 1e-3  # the new gains act


def test_simulate_engine_is_checked():
    import vtolpc

    sc = get_scenario("paper-case1")
    with pytest.raises(ValueError, match="engine must be one of 'auto', 'native', 'xla', got 'fast'"):
        vtolpc.simulate(sc.build_controller(), sc.initial, timing=Timing(t_final=0.1), engine="fast")
    perturbed = vtolpc.simulate(
        sc.build_controller(),
        sc.initial,
        timing=Timing(t_final=0.1),
        perturbations=Perturbations(disturbance=ConstantDisturbance(force=(1.0, 0, 0))),
        engine="native",
    )
    assert perturbed.meta["engine"] == "native"


def test_cli_engine_option(tmp_path):
    from typer.testing import CliRunner

    from vtolpc.cli.main import app

    runner = CliRunner()
    bad = runner.invoke(app, ["simulate", "paper-case1", "--t-final", "0.1", "--engine", "gpu"])
    assert bad.exit_code == 2 and "--engine: engine must be one of 'auto', 'native', 'xla', got 'gpu'." in bad.output
    perturbed = runner.invoke(app, ["simulate", "paper-case1-disturbed", "--t-final", "0.1", "--engine", "native"])
    assert perturbed.exit_code == 0, perturbed.output  # perturbed loops run natively too
    out = tmp_path / "t.npz"
    ok = runner.invoke(app, ["simulate", "paper-case1", "--t-final", "0.1", "--engine", "native", "--out", str(out)])
    assert ok.exit_code == 0, ok.output
    import vtolpc

    assert vtolpc.Trajectory.load(out).meta["engine"] == "native"
    bad = runner.invoke(
        app,
        [
            "verify",
            "--samples",
            "4",
            "--t-final",
            "0.1",
            "--t-hold",
            "0.05",
            "--engine",
            "fast",
            "--out",
            str(tmp_path / "v"),
        ],
    )
    assert bad.exit_code == 2 and "--engine: engine must be one of 'auto', 'native', 'xla', got 'fast'." in bad.output


def test_auto_leaves_an_accelerator_to_xla(monkeypatch):
    """With an accelerator as JAX's default backend, ``auto`` runs XLA there and says why;
    ``native`` still runs on the CPU."""
    import vtolpc

    monkeypatch.setattr(_native.jax, "default_backend", lambda: "gpu")
    sc = get_scenario("paper-case1")
    traj = vtolpc.simulate(sc.build_controller(), sc.initial, timing=Timing(t_final=0.05))
    assert traj.meta["engine"] == "xla" and "gpu" in traj.meta["engine_note"]
    assert (
        vtolpc.simulate(sc.build_controller(), sc.initial, timing=Timing(t_final=0.05), engine="native").meta["engine"]
        == "native"
    )


def test_new_tolerances_and_step_reuse_the_batch_kernel(case1):
    """Tolerances, bounds and dt are kernel parameters too: changing them reuses the compiled
    loop, and the summaries are those of the new settings (they equal XLA's)."""
    sc, ic = case1
    ctl = build_comparison_controller("lee-ac", sc)
    args = (ctl, sc.vehicle, _start(ic))
    batch_summaries(
        *args, Timing(0.2, 1e-3, "digital", 500.0), tolerance=Tolerance(eps_x=0.05, eps_R_deg=2.0), engine="native"
    )
    n_loops = len(_native._LOOPS)
    timing = Timing(0.2, 5e-4, "digital", 1000.0)  # the same two plant steps per control period
    kw = dict(tolerance=Tolerance(eps_x=0.3, eps_R_deg=7.0))
    native, _ = batch_summaries(*args, timing, **kw, engine="native")
    assert len(_native._LOOPS) == n_loops
    _assert_summaries_equal(native, batch_summaries(*args, timing, **kw, engine="xla")[0], 1e-9)
