"""The simulator: fourth-order convergence, agreement with an independent high-accuracy
integration (SciPy DOP853 on R^18), attitude kept on SO(3), convergence of both paper cases,
digital (sample-and-hold) control, the plant/nominal split, symmetries of the closed loop, and
divergence handling.

Runs reuse a few step counts (375, 750, 1500, 6000, 10000, 20000, 45000) so that the simulator
compiles each (structure, step count, mode) once per session.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import vtolpc as v
from _support import closed_loop_rhs, fast_subset, pack, rot_z, unpack
from conftest import PAPER_DT, PAPER_T_FINAL
from vtolpc.sim.spec import Timing


def _max_state_error(a, b, stride_a=1, stride_b=1):
    """Largest difference in x, v, R, w between two trajectories at their common sample times."""
    return max(np.abs(getattr(a, k)[::stride_a] - getattr(b, k)[::stride_b]).max() for k in ("x", "v", "R", "w"))


# ----------------------------------------------------------------------------- order of accuracy
def test_rk4_convergence_order_case2(scenario2, controller2):
    """Errors against a dt/4 reference shrink ~16x per halving of dt (fourth order), on the
    upside-down case 2 during its first 3 s (the flip: the hardest part of either paper case)."""
    T, dts = 3.0, (8e-3, 4e-3, 2e-3)
    ref_dt = dts[-1] / 4
    ref = v.simulate(controller2, scenario2.initial, timing=Timing(t_final=T, dt=ref_dt))
    errors = []
    for dt in dts:
        tr = v.simulate(controller2, scenario2.initial, timing=Timing(t_final=T, dt=dt))
        errors.append(_max_state_error(tr, ref, 1, int(round(dt / ref_dt))))
    ratios = [errors[i] / errors[i + 1] for i in range(len(errors) - 1)]
    assert all(10.0 < r < 22.0 for r in ratios), (errors, ratios)
    assert errors[-1] < 2e-6


# ----------------------------------------------------------------------------- independent integration
@pytest.mark.parametrize("case", ["1", "2"])
def test_agrees_with_scipy_dop853(case, request):
    """The same closed loop integrated by SciPy's DOP853 (rtol = atol = 1e-12) on R^18, with R as
    nine unconstrained entries and the jitted controller as feedback, matches the simulator's
    dt = 1 ms trajectory to 1e-6 over the first 10 s."""
    scenario = request.getfixturevalue(f"scenario{case}")
    ctl = request.getfixturevalue(f"controller{case}")
    traj = request.getfixturevalue(f"traj{case}")
    rhs = closed_loop_rhs(ctl)
    t_eval = np.arange(0.0, 10.0 + 1e-9, 0.25)
    sol = solve_ivp(
        lambda t, y: np.asarray(rhs(y)),
        (0.0, 10.0),
        pack(scenario.initial),
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        t_eval=t_eval,
    )
    assert sol.success, sol.message
    ref, _ = unpack(sol.y.T)
    idx = np.round(t_eval / PAPER_DT).astype(int)
    np.testing.assert_allclose(traj.t[idx], t_eval, atol=1e-12)
    assert np.abs(traj.x[idx] - ref.x).max() < 1e-6
    assert np.abs(traj.R[idx] - ref.R).max() < 1e-6
    assert np.abs(traj.v[idx] - ref.v).max() < 1e-6
    assert np.abs(traj.w[idx] - ref.w).max() < 1e-5
    # the unconstrained matrix ODE drifts off SO(3) only at the tolerance level: the reference is sound
    assert v.orthogonality_error(ref.R) < 1e-9


# ----------------------------------------------------------------------------- SO(3)
def test_attitude_stays_orthogonal_60s(scenario2, controller2, traj1, traj2):
    for traj in (traj1, traj2):
        assert v.orthogonality_error(traj.R) < 1e-9
        assert np.all(np.linalg.det(traj.R) > 0)
    # a 60 s run (45000 steps of 4/3 ms: the same compiled simulator as the 45 s fixtures)
    tr = v.simulate(controller2, scenario2.initial, timing=Timing(t_final=60.0, dt=60.0 / 45000))
    assert tr.t[-1] == pytest.approx(60.0)
    assert v.orthogonality_error(tr.R[-1]) < 1e-9
    assert v.orthogonality_error(tr.R) < 1e-9


# ----------------------------------------------------------------------------- the paper's results
def test_paper_cases_converge(paper_case):
    scenario, ctl, traj = paper_case
    assert traj.t[-1] == pytest.approx(PAPER_T_FINAL)
    # initial errors: 90 deg heading change (case 1), upside down (case 2)
    start = {"paper-case1": 90.0, "paper-case2": 180.0}[scenario.name]
    assert traj.attitude_error_deg()[0] == pytest.approx(start, abs=1e-9)
    assert traj.position_error()[0] == pytest.approx(np.sqrt(3.0))
    # by 45 s: within 1 cm of x* and 0.1 deg of R*, at rest, hovering
    assert traj.position_error()[-1] < 0.01
    assert traj.attitude_error_deg()[-1] < 0.1
    assert traj.speed[-1] < 1e-2 and np.linalg.norm(traj.w[-1]) < 1e-2
    m, g = float(ctl.vehicle.mass), float(ctl.vehicle.gravity)
    assert traj.u[-1] == pytest.approx(m * g, rel=1e-3)
    # and it stays there: the last 5 s are all converged
    last = traj.t >= PAPER_T_FINAL - 5.0
    assert traj.position_error()[last].max() < 0.02 and traj.attitude_error_deg()[last].max() < 0.2
    # the error to the reference vanishes as well (eq. 8 is asymptotically stable)
    assert v.geodesic_angle(traj.diagnostics["Rt"][-1]) < np.radians(0.1)


def test_case2_flips_over(traj2):
    """Case 2 starts upside down: the thrust axis b3 turns from up to down (e3 down)."""
    b3z = traj2.R[:, 2, 2]
    assert b3z[0] == pytest.approx(-1.0)
    assert b3z[-1] == pytest.approx(1.0, abs=1e-6)
    flip = np.argmax(b3z > 0)
    assert 0.0 < traj2.t[flip] < 5.0


# ----------------------------------------------------------------------------- digital control
@pytest.fixture(scope="module")
def digital_runs(scenario1, controller1):
    """Case 1, 10 s, plant step 0.5 ms, controller at 500 Hz, 1 kHz and 2 kHz."""
    return {
        rate: v.simulate(
            controller1, scenario1.initial, timing=Timing(t_final=10.0, dt=5e-4, control="digital", control_rate=rate)
        )
        for rate in (500.0, 1000.0, 2000.0)
    }


def test_digital_control_is_close_to_continuous_and_first_order(digital_runs, traj1):
    # the continuous trajectory (dt = 1 ms, accurate to ~1e-7) at the digital runs' every other sample
    ref = traj1
    n = 10001
    errs = {}
    for rate, tr in digital_runs.items():
        assert len(tr) == 20001
        errs[rate] = max(np.abs(tr.x[::2] - ref.x[:n]).max(), np.abs(tr.R[::2] - ref.R[:n]).max())
    assert np.abs(digital_runs[1000.0].x[::2] - ref.x[:n]).max() < 1e-3  # 1 kHz: within a millimetre
    assert errs[1000.0] < 0.05
    # zero-order hold: error proportional to the sample period
    for slow, fast in ((500.0, 1000.0), (1000.0, 2000.0)):
        assert 1.6 < errs[slow] / errs[fast] < 2.5, errs


def test_digital_inputs_are_held_between_samples(digital_runs):
    for rate, tr in digital_runs.items():
        sub = int(round(1.0 / rate / 5e-4))
        for arr in (tr.u[:-1], tr.tau[:-1], tr.diagnostics["Td"][:-1]):
            blocks = arr.reshape((-1, sub) + arr.shape[1:])
            np.testing.assert_array_equal(blocks, np.broadcast_to(blocks[:, :1], blocks.shape))
        if sub > 1:  # ... and really change from one sample to the next
            assert np.abs(np.diff(tr.u[: 20 * sub : sub])).max() > 0
    assert digital_runs[1000.0].meta["simulation"]["control_rate"] == 1000.0
    assert digital_runs[500.0].meta["simulation"]["substeps"] == 4


# ----------------------------------------------------------------------------- plant vs nominal
def test_plant_heavier_than_nominal_settles_with_predicted_offset(scenario1, controller1):
    """With a static law and a plant 10% heavier than the nominal mass the vehicle settles where
    the saturated position term makes up the missing weight: sigma_3(lam sigma_3(K2 xt3/lam)) =
    (m/m_hat - 1) g, i.e. xt3 = (lam M/K2) atanh(atanh(0.1 g / M) M / (lam M)) ~ 2.73 m below x*."""
    plant = v.Vehicle(2.2, 1.2416 * np.eye(3))
    tr = v.simulate(controller1, scenario1.initial, timing=Timing(t_final=PAPER_T_FINAL, dt=PAPER_DT), plant=plant)
    M, lam, K2, g = 5.0, 0.4, 0.4, 9.81
    s = M * np.arctanh(0.1 * g / M)  # sigma_3^-1 of the missing acceleration
    x3 = (lam / K2) * M * np.arctanh(s / (lam * M))
    assert tr.x[-1, 2] == pytest.approx(x3, abs=2e-3)
    np.testing.assert_allclose(tr.x[-1, :2], 0.0, atol=2e-3)
    assert tr.u[-1] == pytest.approx(2.2 * g, rel=1e-3)  # the plant's weight is carried
    assert tr.meta["plant"]["mass"] == 2.2


# ----------------------------------------------------------------------------- symmetries (exact)
def test_closed_loop_is_equivariant_under_quarter_turns_and_translations(scenario1, controller1):
    """Componentwise saturation commutes with a quarter turn about e3 (equal gains and bounds in
    x and y), and the law sees only x - x*: rotating x0, R0 and R* by Rz(90 deg), or shifting x0
    and x* together, maps the trajectory accordingly (to rounding)."""
    timing = Timing(t_final=3.0, dt=2e-3)
    base = v.simulate(controller1, scenario1.initial, timing)
    Q = rot_z(np.pi / 2).round()  # exactly [[0,-1,0],[1,0,0],[0,0,1]]
    s0 = scenario1.initial
    tgt = v.Target(np.zeros(3), Q @ np.asarray(scenario1.target.attitude))
    ctl_q = v.PositionController(
        controller1.pmpc, controller1.extraction, controller1.attitude, controller1.vehicle, tgt
    )
    init_q = v.State(Q @ np.asarray(s0.x), Q @ np.asarray(s0.v), Q @ np.asarray(s0.R), np.asarray(s0.w))
    rot = v.simulate(ctl_q, init_q, timing)
    np.testing.assert_allclose(rot.x, base.x @ Q.T, atol=1e-10)
    np.testing.assert_allclose(rot.R, Q @ base.R, atol=1e-10)
    np.testing.assert_allclose(rot.w, base.w, atol=1e-10)
    np.testing.assert_allclose(rot.tau, base.tau, atol=1e-9)
    shift = np.array([10.0, -20.0, 5.0])
    tgt_s = v.Target(shift, scenario1.target.attitude)
    ctl_s = v.PositionController(
        controller1.pmpc, controller1.extraction, controller1.attitude, controller1.vehicle, tgt_s
    )
    moved = v.simulate(ctl_s, s0._replace(x=np.asarray(s0.x) + shift), timing)
    np.testing.assert_allclose(moved.x, base.x + shift, atol=1e-10)
    np.testing.assert_allclose(moved.R, base.R, atol=1e-12)
    assert moved.position_error()[-1] == pytest.approx(base.position_error()[-1], abs=1e-10)


def test_simulation_is_deterministic(scenario1, controller1):
    a = v.simulate(controller1, scenario1.initial, timing=Timing(t_final=3.0, dt=2e-3))
    b = v.simulate(controller1, scenario1.initial, timing=Timing(t_final=3.0, dt=2e-3))
    for k in ("x", "v", "R", "w", "u", "tau"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))


# ----------------------------------------------------------------------------- divergence
def test_falling_plant_raises_simulation_diverged(scenario1, controller1):
    """A plant ten times the nominal mass cannot be held up (thrust <= m_hat (g + M3) = 29.6 N);
    it falls with acceleration in [8.33, 9.81] m/s^2, so |x| passes 50 m between 3.1 s and 3.5 s."""
    heavy = v.Vehicle(20.0, 1.2416 * np.eye(3))
    with pytest.raises(v.SimulationDiverged) as err:
        v.simulate(
            controller1,
            scenario1.initial,
            timing=Timing(t_final=6.0, dt=4e-3),
            plant=heavy,
            bounds=v.DivergenceBounds(position=50.0),
        )
    e = err.value
    assert 3.1 < e.time < 3.5
    assert f"t = {e.time:.6g} s" in str(e)
    assert "divergence bounds" in str(e)
    assert np.linalg.norm(e.state.x) <= 50.0 and e.state.x[2] > 45.0  # last good state, fallen down (e3 down)
    assert e.trajectory is not None and len(e.trajectory) == 1501


def test_absurd_initial_speed_with_tight_bounds_diverges_at_once(scenario1, controller1):
    init = scenario1.initial._replace(v=np.array([1e3, 0.0, 0.0]))
    with pytest.raises(v.SimulationDiverged) as err:
        v.simulate(controller1, init, timing=Timing(t_final=3.0, dt=2e-3), bounds=v.DivergenceBounds(velocity=100.0))
    assert err.value.time == 0.0
    assert "t = 0 s" in str(err.value)


def test_non_finite_values_raise_simulation_diverged(scenario1, controller1):
    init = scenario1.initial._replace(w=np.array([1e200, 0.0, 0.0]))  # finite, but w x Jw overflows
    inf = float("inf")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(v.SimulationDiverged) as err:
            v.simulate(controller1, init, timing=Timing(t_final=3.0, dt=2e-3), bounds=v.DivergenceBounds(inf, inf, inf))
    assert "non-finite" in str(err.value)
    assert err.value.time <= 2e-3


@pytest.mark.parametrize(
    "control, rate, perturbed",
    fast_subset(
        [("continuous", None, False), ("digital", 250.0, False), ("digital", 250.0, True)], [("digital", 250.0, True)]
    ),
)
def test_batch_and_simulate_apply_the_same_divergence_rule(scenario1, controller1, control, rate, perturbed):
    """A heavy plant falls through a tight position bound: ``simulate`` raises at the time of the
    batch's ``bad_step``, and both freeze the run at the same last good state."""
    heavy = v.Vehicle(20.0, 1.2416 * np.eye(3))
    x0 = np.asarray(scenario1.initial.x, float)
    bounds = v.DivergenceBounds(position=float(np.linalg.norm(x0)) + 1.0)
    timing = Timing(t_final=1.0, dt=4e-3, control=control, control_rate=rate)
    perturbations = (
        v.Perturbations(disturbance=v.ConstantDisturbance(force=(0.5, 0.0, 0.0)), delay=True)
        if perturbed
        else v.Perturbations()
    )
    assert perturbations.perturbed == perturbed
    with pytest.raises(v.SimulationDiverged) as err:
        v.simulate(controller1, scenario1.initial, timing, perturbations, plant=heavy, bounds=bounds, engine="xla")
    e = err.value
    s0 = scenario1.initial
    start = v.State(*(np.asarray(a, float)[None] for a in s0))
    s, _ = v.batch_summaries(
        controller1,
        heavy,
        start,
        timing,
        perturbations,
        tolerance=v.Tolerance(eps_x=0.05, eps_R_deg=2.0),
        bounds=bounds,
        engine="xla",
    )
    k = int(s["bad_step"][0])
    assert k > 0 and e.time == pytest.approx(k * 4e-3, abs=1e-12)
    frozen = np.linalg.norm(e.state.x - np.asarray(controller1.target.position))
    assert s["final_error"][0] == pytest.approx(frozen, abs=1e-12)
    # the reductions stop at the bad step: the last sample out of tolerance is the last good one,
    # not the final (frozen) record
    assert int(s["last_out_x"][0]) == k - 1
    np.testing.assert_array_equal(e.trajectory.x[k:], np.broadcast_to(e.state.x, e.trajectory.x[k:].shape))


def test_nan_initial_state_raises_value_error(scenario1, controller1):
    for field in ("x", "v", "w"):
        bad = scenario1.initial._replace(**{field: np.array([0.0, np.nan, 0.0])})
        with pytest.raises(ValueError, match=f"initial state.{field}"):
            v.simulate(controller1, bad, timing=Timing(t_final=3.0, dt=2e-3))


# ----------------------------------------------------------------------------- trajectory contents
def test_trajectory_shapes_and_meta(traj1, scenario1):
    n = int(round(PAPER_T_FINAL / PAPER_DT)) + 1
    assert len(traj1) == n
    np.testing.assert_allclose(traj1.t, np.arange(n) * PAPER_DT, atol=1e-12)
    shapes = dict(x=(n, 3), v=(n, 3), R=(n, 3, 3), w=(n, 3), u=(n,), tau=(n, 3), jumps=(n,))
    for k, s in shapes.items():
        assert getattr(traj1, k).shape == s, k
    # the paper's composition: a static PMPC and extraction map (empty parts), a set point (no goal
    # state), a smooth attitude law (no logic, no jumps)
    z = traj1.z
    assert set(z.feedback) == {"pmpc", "extraction"} and z.goal == {}
    assert z.feedback["pmpc"].shape == (n, 0) and z.feedback["extraction"].shape == (n, 0)
    assert z.logic.shape == (n, 0)
    np.testing.assert_array_equal(traj1.jumps, np.zeros(n))
    assert traj1.meta["controller_state"] == {
        "feedback": {"extraction": [0], "pmpc": [0]},
        "goal": {},
        "logic": [0],
        "jumps": [],
    }
    for k, s in dict(Td=(n, 3), Rr=(n, 3, 3), wr=(n, 3), wr_dot=(n, 3), Rt=(n, 3, 3), wt=(n, 3), tau_d=(n, 3)).items():
        assert traj1.diagnostics[k].shape == s, k
    np.testing.assert_array_equal(traj1.x[0], np.asarray(scenario1.initial.x))
    np.testing.assert_array_equal(traj1.R[0], np.asarray(scenario1.initial.R))
    sim = traj1.meta["simulation"]
    assert sim["dt"] == PAPER_DT and sim["t_final"] == PAPER_T_FINAL and sim["control"] == "continuous"
    assert sim["n_steps"] == n - 1
    np.testing.assert_array_equal(traj1.meta["target"]["attitude"], np.asarray(scenario1.target.attitude))
    assert traj1.meta["plant"] == scenario1.vehicle.to_dict()


def test_meta_is_passed_through(scenario1, controller1):
    tr = v.simulate(controller1, scenario1.initial, timing=Timing(t_final=3.0, dt=2e-3), meta={"run": "abc", "n": 3})
    assert tr.meta["run"] == "abc" and tr.meta["n"] == 3 and "simulation" in tr.meta
