"""Cross-checks between the simulator's paths that a shortcut in one of them cannot pass.

* The batched loop of ``vtolpc verify`` equals :func:`vtolpc.simulate` with **several plant steps
  per control period** (250 Hz with dt = 1 ms), where the zero-order hold of the digital loop is
  visible: a controller re-evaluated at every plant step gives other thrusts within the period.
  The integral laws (10) and (11) are flown too, so the update of ``z`` over one control period
  ``z+ = z + T z'`` is checked along with the hold.
* A perturbation that is exactly zero (a zero disturbance, a zero-noise measurement model, a mixer
  without limits or lag) gives the plain run, in DIGITAL mode with laws (10) and (11): the
  perturbed loop then integrates ``z`` over the same control period as the plain one.
* Every registered controller gives the same summaries on the native engine and on XLA in
  continuous and digital control and in float32, over a horizon that leaves the transient
  (the full sweep is ``slow``; a representative subset always runs).
* The independent references (SciPy's DOP853 on R^18 and the error dynamics of eq. (8)) hold on
  both engines of ``simulate``, ``engine="xla"`` and ``engine="native"``.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import vtolpc
import vtolpc.engines.native as _native
from _support import assert_eq8, closed_loop_rhs, fast_subset, flat_states, pack, unpack
from vtolpc.analysis.comparison import build_comparison_controller
from vtolpc.control.registry import CONTROLLERS
from vtolpc.model.actuators import QuadrotorMixer
from vtolpc.model.disturbances import ConstantDisturbance, MeasurementNoise
from vtolpc.model.vehicle import State
from vtolpc.scenarios.library import get_scenario
from vtolpc.sim.batch import batch_summaries
from vtolpc.sim.recorders import Tolerance
from vtolpc.sim.spec import Perturbations, Timing
from vtolpc.verify.sampling import sample_initial_conditions

NATIVE = pytest.mark.skipif(not _native.native_available()[0], reason="no working C++ compiler")
ENGINES = [pytest.param("xla"), pytest.param("native", marks=NATIVE)]

DT, RATE = 1e-3, 250.0  # four plant steps per control period
INTEGRAL_LAWS = ["nested-integral", "pid-antiwindup"]  # eq. (10), eq. (11)
EPS_X, EPS_R = 0.05, 2.0
TOLERANCE = Tolerance(eps_x=EPS_X, eps_R_deg=EPS_R)


def held(t_final):
    """Digital control at RATE with plant step DT: the input held over four plant steps."""
    return Timing(t_final, DT, "digital", RATE)


@pytest.fixture(scope="module")
def case2():
    sc = get_scenario("paper-case2")
    ic = sample_initial_conditions(3, np.asarray(sc.initial.x), radius=1.0, max_speed=0.5, max_rate=1.0, seed=11)
    return sc, ic


@pytest.fixture(scope="module")
def controllers(case2):
    sc, _ = case2
    return {name: build_comparison_controller(name, sc) for name in ["paper", *INTEGRAL_LAWS]}


def _state(ic, i):
    return vtolpc.State(ic.x[i], ic.v[i], ic.rotations()[i], ic.w[i])


# ----------------------------------------------------------------------------- the digital hold
def test_simulate_holds_the_input_over_each_control_period(case2, controllers):
    """``u`` and ``tau`` change only at the control samples: constant over each block of 4 plant steps."""
    sc, _ = case2
    traj = vtolpc.simulate(controllers["pid-antiwindup"], sc.initial, held(0.5), engine="xla")
    blocks = traj.u[:-1].reshape(-1, 4)
    np.testing.assert_array_equal(blocks, np.repeat(blocks[:, :1], 4, axis=1))
    tau = traj.tau[:-1].reshape(-1, 4, 3)
    np.testing.assert_array_equal(tau, np.repeat(tau[:, :1], 4, axis=1))
    assert np.ptp(blocks[:, 0]) > 1.0  # the samples themselves differ: the hold is not a constant input


def test_a_delayed_loop_holds_the_input_measured_at_the_start(case2):
    """With ``delay`` the controller sees the previous sample's measurement, and at the first
    sample the measurement of the start (noise included): the first input equals the undelayed
    run's, the next one is the undelayed first one held (the same measurement, one sample late)."""
    sc, _ = case2
    noise = MeasurementNoise(attitude_bound=0.05, gyro_bound=0.1, position_bound=0.05, velocity_bound=0.05)
    kw = dict(seed=4, engine="xla")
    ctl = sc.build_controller()
    late = vtolpc.simulate(ctl, sc.initial, held(0.04), Perturbations(measurement=noise, delay=True), **kw)
    now = vtolpc.simulate(ctl, sc.initial, held(0.04), Perturbations(measurement=noise, delay=False), **kw)
    clean = vtolpc.simulate(ctl, sc.initial, held(0.04), Perturbations(delay=False), **kw)
    np.testing.assert_array_equal(late.tau[0], now.tau[0])
    np.testing.assert_allclose(late.tau[4], now.tau[0], rtol=1e-12, atol=1e-12)  # sample 1 (4 plant steps each)
    assert np.max(np.abs(now.tau[0] - clean.tau[0])) > 1e-3  # the first measurement is noisy, not the true start


def _summaries_of(traj, xs):
    """The batch's summaries computed from a logged trajectory (the module docstring of vtolpc.sim.batch)."""
    err = np.linalg.norm(traj.x - xs, axis=1)
    out = np.flatnonzero(err >= EPS_X)
    return dict(
        last_out_x=out[-1] if out.size else -1,
        max_z=traj.x[:, 2].max(),
        max_thrust=traj.u.max(),
        min_thrust=traj.u.min(),
        max_torque=np.linalg.norm(traj.tau, axis=1).max(),
        min_b3z=traj.R[:, 2, 2].min(),
        final_error=err[-1],
    )


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("name", fast_subset(["paper", *INTEGRAL_LAWS], ["nested-integral"]))
def test_batch_equals_simulate_with_several_plant_steps_per_period(case2, controllers, name, engine):
    sc, ic = case2
    ctl = controllers[name]
    t_final = 2.0
    s, ran = batch_summaries(
        ctl, sc.vehicle, State(ic.x, ic.v, ic.rotations(), ic.w), held(t_final), tolerance=TOLERANCE, engine=engine
    )
    assert ran.engine == engine
    xs = np.asarray(sc.target.position)
    for i in range(len(ic)):
        traj = vtolpc.simulate(ctl, _state(ic, i), held(t_final), plant=sc.vehicle, engine="xla")
        want = _summaries_of(traj, xs)
        assert s["bad_step"][i] == -1
        assert s["last_out_x"][i] == want["last_out_x"]
        for k in ("max_z", "max_thrust", "min_thrust", "max_torque", "min_b3z", "final_error"):
            assert s[k][i] == pytest.approx(want[k], rel=1e-9, abs=1e-12), (k, i)


# ----------------------------------------------------------------------------- zero perturbations
def _zero_perturbations():
    return {
        "zero disturbance": Perturbations(
            disturbance=ConstantDisturbance(force=(0.0, 0.0, 0.0), torque=(0.0, 0.0, 0.0))
        ),
        "zero-noise measurement": Perturbations(measurement=MeasurementNoise()),
        "unlimited mixer": Perturbations(actuator=QuadrotorMixer()),
    }


@pytest.mark.parametrize(
    "name, what",
    fast_subset(
        [(n, w) for n in INTEGRAL_LAWS for w in ("zero disturbance", "zero-noise measurement", "unlimited mixer")],
        [
            ("nested-integral", "zero disturbance"),
            ("pid-antiwindup", "zero-noise measurement"),
            ("nested-integral", "unlimited mixer"),
        ],
    ),
)
def test_zero_perturbation_is_the_plain_digital_run(case2, controllers, name, what):
    """Laws (10), (11) at 250 Hz: each zero perturbation gives the plain run (its integral state included)."""
    sc, _ = case2
    ctl = controllers[name]
    plain = vtolpc.simulate(ctl, sc.initial, held(2.0), engine="xla")
    zero = vtolpc.simulate(ctl, sc.initial, held(2.0), _zero_perturbations()[what], engine="xla")
    z_plain, z_zero = flat_states(plain.z), flat_states(zero.z)
    assert (
        z_plain.shape[1] > 0 and np.ptp(z_plain, axis=0).max() > 1e-3
    )  # the integral state moves: its update is tested
    np.testing.assert_allclose(z_zero, z_plain, rtol=1e-12, atol=1e-12, err_msg="z")
    for field in ("x", "v", "R", "w", "u", "tau"):
        np.testing.assert_allclose(getattr(zero, field), getattr(plain, field), rtol=1e-12, atol=1e-12, err_msg=field)


@pytest.mark.parametrize("name", fast_subset(INTEGRAL_LAWS, ["nested-integral"]))
def test_batched_zero_disturbance_is_the_plain_batch(case2, controllers, name):
    """The perturbed batch (the loop of ``verify`` with disturbances) integrates ``z`` as the plain batch does."""
    sc, ic = case2
    args = (controllers[name], sc.vehicle, State(ic.x, ic.v, ic.rotations(), ic.w), held(2.0))
    plain, _ = batch_summaries(*args, tolerance=TOLERANCE, engine="xla")
    zero, _ = batch_summaries(*args, _zero_perturbations()["zero disturbance"], tolerance=TOLERANCE)
    for k in plain:
        np.testing.assert_allclose(zero[k], plain[k], rtol=1e-12, atol=1e-12, err_msg=k)


# ----------------------------------------------------------------------------- native = XLA per controller
@pytest.fixture(scope="module")
def case1():
    sc = get_scenario("paper-case1")
    return sc, sample_initial_conditions(5, np.asarray(sc.initial.x), seed=1)  # 5: a partial SIMD vector


MODES = {"digital": ("digital", RATE), "continuous": ("continuous", None)}


def _native_vs_xla(case1, name, mode, precision, t_final):
    sc, ic = case1
    timing = Timing(t_final, DT, *MODES[mode])
    args = (build_comparison_controller(name, sc), sc.vehicle, State(ic.x, ic.v, ic.rotations(), ic.w), timing)
    kw = dict(tolerance=TOLERANCE, precision=precision)
    native, rep = batch_summaries(*args, engine="native", **kw)
    assert rep.engine == "native"
    xla, _ = batch_summaries(*args, engine="xla", **kw)
    # the horizon leaves the transient: the position errors have at least halved by the end
    start = np.linalg.norm(ic.x - np.asarray(sc.target.position), axis=1)
    assert np.median(xla["final_error"]) < 0.5 * np.median(start), (xla["final_error"], start)
    if precision == "float64":
        for k in xla:
            np.testing.assert_allclose(native[k], xla[k], rtol=1e-8, atol=1e-8, err_msg=k)
        return
    np.testing.assert_array_equal(native["bad_step"], xla["bad_step"])
    period = 1 if mode == "continuous" else 4
    assert np.all(np.abs(native["last_violation"] - xla["last_violation"]) <= 5 * period)
    for k in ("max_z", "min_b3z", "max_thrust", "final_error"):
        np.testing.assert_allclose(native[k], xla[k], rtol=1e-3, atol=1e-3, err_msg=k)


_REPRESENTATIVE = [(n, m, p) for n in ("nested-integral", "px4") for m in MODES for p in ("float64", "float32")]


@NATIVE
@pytest.mark.parametrize(
    "name, mode, precision",
    fast_subset(
        _REPRESENTATIVE,
        [
            ("nested-integral", "continuous", "float64"),
            ("nested-integral", "digital", "float32"),
            ("px4", "digital", "float64"),
        ],
    ),
)
def test_native_equals_xla_representative(case1, name, mode, precision):
    _native_vs_xla(case1, name, mode, precision, t_final=12.0)


@NATIVE
@pytest.mark.slow
@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("name", CONTROLLERS)
def test_native_equals_xla_for_every_controller(case1, name, mode, precision):
    _native_vs_xla(case1, name, mode, precision, t_final=25.0)


# ----------------------------------------------------------------------------- references on both engines
REF_T = 4.0


@pytest.fixture(scope="module", params=["paper-case1", "paper-case2"])
def reference(request):
    """A paper case, its controller and SciPy's DOP853 solution (rtol = atol = 1e-12) over REF_T."""
    sc = get_scenario(request.param)
    ctl = sc.build_controller()
    rhs = closed_loop_rhs(ctl)
    t_eval = np.arange(0.0, REF_T + 1e-9, 0.25)
    sol = solve_ivp(
        lambda t, y: np.asarray(rhs(y)),
        (0.0, REF_T),
        pack(sc.initial),
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        t_eval=t_eval,
    )
    assert sol.success, sol.message
    return sc, ctl, t_eval, unpack(sol.y.T)[0]


@pytest.mark.parametrize("engine", ENGINES)
def test_dop853_and_eq8_hold_on_each_engine(reference, engine):
    sc, ctl, t_eval, ref = reference
    traj = vtolpc.simulate(ctl, sc.initial, timing=Timing(t_final=REF_T, dt=DT), engine=engine)
    assert traj.meta["engine"] == engine
    idx = np.round(t_eval / DT).astype(int)
    for field, tol in (("x", 1e-6), ("v", 1e-6), ("R", 1e-6), ("w", 1e-5)):
        assert np.abs(getattr(traj, field)[idx] - getattr(ref, field)).max() < tol, field
    assert_eq8(traj, ctl.vehicle.inertia, DT)
