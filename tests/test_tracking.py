"""Trajectory tracking through the eq. (6) composition: the law (T1) with the reference
acceleration as feedforward, time as a controller state, ``wr`` and ``wr'`` by AD.

* the law (T1) on the tracking error: signs against the set-point law (9), integral variant (10);
* eq. (8) holds exactly along a circle and a climbing helix with a turning heading, and the AD
  ``wr``, ``wr'`` match finite differences along the run;
* targets: the circle (radius 2 m, period 8 s, the paper's gains) to below 1e-6 m after 40 s,
  and a steady error of millimetres with ``wr'`` dropped; min-snap and the lemniscate likewise;
* the tracking scenarios, the reference in the trajectory, and the native engine;
* the baselines track the same references: on the reference both command the feedforward thrust
  ``m (x*'' - g e3)``, Lee's ``Omega_c'`` (explicit time derivatives by AD) matches central
  differences of ``Omega_c``, and (slow) ``compare`` flies them on min-snap and the lemniscate,
  Lee to below 1e-6 m, PX4 reported as it is.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import vtolpc
import vtolpc.engines.native as _native
from _cli_support import cache_dir, invoke  # noqa: F401  (cache_dir: an autouse fixture)
from _support import assert_eq8, central_diff, central_diff_tolerance, fast_subset
from vtolpc.analysis.comparison import compare
from vtolpc.control.ablation import WithoutAngularAccelerationFeedforward
from vtolpc.control.baselines import LeeGeometricController, PX4Cascade
from vtolpc.control.composition import PositionController, reference_initial_state, tracking_thrust
from vtolpc.control.goals import FollowPath, GoalInstant, TrackReference
from vtolpc.control.pmpc.tracking_authority import TrackingAuthorityError
from vtolpc.references import Circle, Helix
from vtolpc.references.sampled import SampledReference
from vtolpc.scenarios.library import TRACKING_SCENARIOS, get_scenario
from vtolpc.sim.spec import Timing

DT = 1e-3


def _paper_tracking(reference, pmpc=None):
    return PositionController(
        vtolpc.NestedSaturation() if pmpc is None else pmpc,
        vtolpc.FixedHeadingExtraction(),
        vtolpc.ChaturvediAttitude(),
        None,
        TrackReference(reference),
    )


def _upright_start(ctl):
    on_ref = reference_initial_state(ctl)
    return vtolpc.State(on_ref.x, on_ref.v, np.eye(3), np.zeros(3))


@pytest.fixture(scope="module")
def circle_scenario():
    return get_scenario("circle")


@pytest.fixture(scope="module")
def circle_run(circle_scenario):
    ctl = circle_scenario.build_controller()
    return ctl, vtolpc.simulate(ctl, circle_scenario.initial, timing=Timing(t_final=45.0, dt=DT), engine="xla")


# ----------------------------------------------------------------------------- the law (T1)
def test_tracking_law_is_setpoint_law_plus_feedforward():
    """At zero error (T1) is ``m_hat (x*'' - g e3)``; off it, it is the set-point law (9) of the error
    plus ``m_hat x*''`` (e3 down, Td the thrust vector: the error obeys ``vt' = -sigma(.)``)."""
    law, veh = vtolpc.NestedSaturation(), vtolpc.Vehicle.paper()
    a = jnp.array([0.3, -1.2, 0.4])
    xr, vr = jnp.array([1.0, 2.0, -3.0]), jnp.array([0.4, -0.7, 0.2])  # the reference's point and velocity
    instant = GoalInstant(xr, vr, a, None, {})
    np.testing.assert_allclose(
        tracking_thrust(law, veh, xr, vr, jnp.zeros(0), instant), veh.mass * (a - veh.gravity * jnp.array([0, 0, 1.0]))
    )
    xt, vt = jnp.array([0.5, -0.2, 0.1]), jnp.array([-0.1, 0.3, 0.2])
    Td = tracking_thrust(law, veh, xr + xt, vr + vt, jnp.zeros(0), instant)
    error_accel = veh.gravity * jnp.array([0, 0, 1.0]) + Td / veh.mass - a
    np.testing.assert_allclose(
        error_accel, -law.saturation(law.K1 * vt + law.lam * law.saturation((law.K2 * xt + law.K3 * vt) / law.lam))
    )


def test_integral_variant_integrates_the_tracking_error():
    """Eq. (10) on the tracking error: ``z.pmpc' = x - x*(t)``, and the goal's state is the time, ``t' = 1``."""
    ref = Circle(np.zeros(3), 2.0, 8.0)
    ctl = _paper_tracking(ref, vtolpc.NestedSaturationIntegral())
    z0 = ctl.initial_state()
    assert {k: a.shape for k, a in z0.feedback.items()} == {"pmpc": (3,), "extraction": (0,)}
    assert {k: a.shape for k, a in z0.goal.items()} == {"clock": ()} and float(z0.goal["clock"]) == 0.0
    assert not z0.hybrid and [(p.name, p.shape) for p in ctl.state_layout()] == [("pmpc", (3,)), ("clock", ())]
    x = jnp.array([2.3, 0.1, -0.2])
    z = z0.replace(goal={"clock": jnp.asarray(1.5)})
    out = ctl(vtolpc.State(x, jnp.zeros(3), jnp.eye(3), jnp.zeros(3)), z)
    x_star = np.array([2.0 * np.cos(2 * np.pi * 1.5 / 8.0), 2.0 * np.sin(2 * np.pi * 1.5 / 8.0), 0.0])
    np.testing.assert_allclose(out.z_dot.feedback["pmpc"], np.asarray(x) - x_star, atol=1e-15)
    assert out.z_dot.feedback["extraction"].shape == (0,)
    assert out.z_dot.logic is None and out.z_dot.jumps is None
    np.testing.assert_array_equal(out.z_dot.goal["clock"], 1.0)


def test_authority_is_checked_before_flying():
    """A circle whose centripetal acceleration exceeds the outer saturation M = 5 is rejected, with the time."""
    with pytest.raises(TrackingAuthorityError, match="slow the reference down"):
        _paper_tracking(Circle(np.zeros(3), 2.0, 3.0))  # r w^2 = 8.8 m/s^2


def test_vertical_margin_is_checked():
    """(T2): a reference accelerating down by more than g - M3 could make the thrust point down."""
    law = vtolpc.NestedSaturation(saturation=vtolpc.TanhSaturation([9.0, 9.0, 9.0]))
    with pytest.raises(ValueError, match="thrust could point down"):
        _paper_tracking(Circle(np.zeros(3), 2.0, 4.0, plane="xz"), law)


# ----------------------------------------------------------------------------- eq. (8) and AD derivatives
@pytest.mark.parametrize(
    "reference",
    [Circle(np.zeros(3), 2.0, 8.0), Helix(np.zeros(3), 2.0, 8.0, 0.5, heading="velocity")],
    ids=["circle", "helix-velocity-heading"],
)
def test_eq8_and_ad_derivatives_along_tracking_run(reference):
    """From an upright start on the reference (a real attitude transient), the logged ``Rt, wt,
    tau_d`` obey eq. (8) and the AD ``wr``, ``wr'`` match central differences of ``Rr``, ``wr``."""
    ctl = _paper_tracking(reference)
    traj = vtolpc.simulate(ctl, _upright_start(ctl), timing=Timing(t_final=8.0, dt=DT), engine="xla")
    assert np.abs(traj.diagnostics["wr_dot"]).max() > 0.1  # the reference turns: a nontrivial check
    assert_eq8(traj, ctl.vehicle.inertia, DT)


# ----------------------------------------------------------------------------- targets
def test_circle_tracks_to_micrometres_and_ablation_keeps_millimetres(circle_scenario, circle_run):
    """Paper gains, exact model: below 1e-6 m after 40 s from the reference's start state and from an
    upright start; with ``wr'`` dropped from eq. (6) a steady error of millimetres remains."""
    ctl, traj = circle_run
    after = traj.t >= 40.0
    assert traj.position_error()[after].max() < 1e-6
    upright = vtolpc.simulate(ctl, _upright_start(ctl), timing=Timing(t_final=50.0, dt=DT), engine="xla")
    assert upright.position_error()[upright.t >= 40.0].max() < 1e-5  # the slow pole -0.2 /s of (9)
    ablated = vtolpc.simulate(
        WithoutAngularAccelerationFeedforward(ctl),
        circle_scenario.initial,
        timing=Timing(t_final=45.0, dt=DT),
        engine="xla",
    )
    assert ablated.position_error()[after].min() > 1e-3


@pytest.mark.parametrize("name", fast_subset(["min-snap", "lemniscate"], ["min-snap"]))
def test_min_snap_and_lemniscate_track_to_micrometres(name):
    sc = get_scenario(name)
    traj = vtolpc.simulate(sc.build_controller(), sc.initial, timing=Timing(t_final=sc.t_final, dt=DT), engine="xla")
    assert traj.position_error()[traj.t >= sc.t_final - 5.0].max() < 1e-6


# ----------------------------------------------------------------------------- baselines on the same references
@pytest.mark.parametrize("cls", [LeeGeometricController, PX4Cascade])
def test_baselines_on_the_reference_command_its_feedforward_thrust(cls):
    """On a horizontal circle's state at ``t`` (no error, filters at rest) each baseline's thrust
    vector is the reference's own, ``m (x*''(t) - g e3)``, with the heading ``psi*(t)``'s ``b1``
    (the differential-flatness input), and its clock runs at ``t' = 1``."""
    ref = Helix(np.zeros(3), 2.0, 8.0, 0.0, heading="velocity")
    veh = vtolpc.Vehicle.paper()
    ctl = cls(veh, TrackReference(ref))
    t = 1.3
    x, v, a = (np.asarray(d) for d in ref.jet(t, 2).position)
    state = vtolpc.State(jnp.asarray(x), jnp.asarray(v), jnp.eye(3), jnp.zeros(3))
    z = ctl.initial_state(state)
    z = z.replace(goal={"clock": jnp.asarray(t, z.goal["clock"].dtype)})
    out = eqx.filter_jit(lambda c, s, zz: c(s, zz))(ctl, state, z)  # compiled: faster than op by op
    m, g = float(veh.mass), float(veh.gravity)
    np.testing.assert_allclose(np.asarray(out.Td), m * (a - g * np.array([0.0, 0.0, 1.0])), rtol=1e-12, atol=1e-12)
    psi = float(ref.heading(t))
    b1 = np.asarray(out.Rr)[:, 0]
    assert (
        abs(np.cross(b1, np.asarray(out.Rr)[:, 2]) @ np.array([np.cos(psi), np.sin(psi), 0.0])) < 1e-12
    )  # b1d in the b1-b3 plane
    assert float(out.z_dot.goal["clock"]) == 1.0 and ctl.follows_reference


@pytest.mark.slow
def test_lee_tracking_angular_acceleration_includes_the_explicit_time_derivatives():
    """Lee's ``Omega_c'`` from nested JVPs along the loop, ``t' = 1`` included, is the time
    derivative of its ``Omega_c`` along a tracking run with a turning heading (central differences)."""
    ref = Helix(np.zeros(3), 2.0, 8.0, 0.5, heading="velocity")
    ctl = LeeGeometricController(vtolpc.Vehicle.paper(), TrackReference(ref))
    x0, v0 = (np.asarray(d) for d in ref.jet(0.0, 1).position)
    traj = vtolpc.simulate(
        ctl, vtolpc.State(x0, v0, np.eye(3), np.zeros(3)), timing=Timing(t_final=2.0, dt=DT), engine="xla"
    )
    wr, wr_dot = traj.diagnostics["wr"], traj.diagnostics["wr_dot"]
    assert np.abs(wr_dot).max() > 0.1
    tol = central_diff_tolerance(wr, DT, slack=3.0, floor=1e-6)
    assert np.all(np.abs(central_diff(wr, DT) - wr_dot[1:-1]).max(axis=1) <= tol)


@pytest.fixture(scope="module")
def baseline_comparison():
    names = ["min-snap", "lemniscate"]
    return compare(
        ["lee-geometric", "px4"], names, timing={n: Timing(t_final=get_scenario(n).t_final, dt=5e-3) for n in names}
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", ["min-snap", "lemniscate"])
def test_compare_flies_the_baselines_on_the_references(baseline_comparison, name):
    """Continuous mode, through the actuator limits (which they never reach here): Lee et al.'s
    controller tracks to below 1e-6 m over the last 5 s; the PX4 cascade flies the same reference
    (its error, from the lag of its attitude loop, is reported as it is)."""
    sc = get_scenario(name)
    rows = {r["controller"]: r for r in baseline_comparison.rows if r["scenario"] == name}
    lee = baseline_comparison.trajectories[("lee-geometric", name)]
    assert rows["lee-geometric"]["outside_range_pct"] == 0.0
    assert lee.position_error()[lee.t >= sc.t_final - 5.0].max() < 1e-6
    assert rows["px4"]["status"] == "ok" and np.isfinite(rows["px4"]["final_error_m"])
    np.testing.assert_array_equal(
        baseline_comparison.trajectories[("px4", name)].diagnostics["x_ref"], lee.diagnostics["x_ref"]
    )
    np.testing.assert_allclose(lee.z.goal["clock"], lee.t, atol=1e-9)  # its clock
    assert lee.meta["reference"]["type"] == type(sc.reference).__name__


# ----------------------------------------------------------------------------- scenarios and trajectories
def test_tracking_scenarios_record_the_reference(circle_run):
    ctl, traj = circle_run
    assert traj.meta["reference"]["type"] == "Circle"
    xr = np.asarray(jax.vmap(ctl.goal.reference.position)(jnp.asarray(traj.t)))
    np.testing.assert_array_equal(traj.diagnostics["x_ref"], xr)
    np.testing.assert_array_equal(traj.position_error(), np.linalg.norm(traj.x - xr, axis=1))
    assert traj.position_error(np.zeros(3))[0] == pytest.approx(2.0)  # an explicit x* still wins
    np.testing.assert_allclose(traj.z.goal["clock"], traj.t, atol=1e-9)  # the controller's clock


@pytest.mark.parametrize("name", list(TRACKING_SCENARIOS))
def test_tracking_scenarios_build_the_tracking_composition(name):
    sc = get_scenario(name)
    ctl = sc.build_controller()
    assert isinstance(ctl, PositionController) and ctl.goal is sc.goal
    if isinstance(sc.goal, TrackReference):
        assert sc.reference is ctl.goal.reference
    else:  # follow the reference's curve as a path
        assert isinstance(ctl.goal, FollowPath) and sc.reference is ctl.goal.path
    assert sc.to_dict()["reference"]["type"].endswith(type(sc.reference).__name__)


def test_tracking_scenario_is_not_written_as_a_scenario_file():
    """A scenario file cannot express a reference: writing one says so instead of dropping it."""
    with pytest.raises(ValueError, match="set-point scenarios only; 'circle' tracks"):
        vtolpc.scenario_toml("circle")


def test_setpoint_scenario_builds_the_setpoint_composition():
    ctl = get_scenario("paper-case1").build_controller()
    assert isinstance(ctl, vtolpc.PositionController) and ctl.describe_reference() is None


def test_cli_simulates_a_tracking_scenario(tmp_path):
    """``vtolpc simulate circle`` flies the tracking composition; the saved run records the reference."""
    out = tmp_path / "circle.npz"
    result = invoke("simulate", "circle", "--t-final", 2.0, "--engine", "xla", "--out", out)
    assert result.exit_code == 0, result.output
    traj = vtolpc.Trajectory.load(out)
    assert traj.meta["reference"]["type"] == "Circle" and traj.diagnostics["x_ref"].shape == (2001, 3)
    assert traj.position_error().max() < 1e-9


def test_trajectory_saves_the_reference(circle_run, tmp_path):
    _, traj = circle_run
    back = vtolpc.Trajectory.load(traj.save(tmp_path / "circle.npz"))
    np.testing.assert_array_equal(back.diagnostics["x_ref"], traj.diagnostics["x_ref"])


@pytest.mark.skipif(not _native.native_available()[0], reason="no working C++ compiler")
def test_native_engine_compiles_the_tracking_composition(circle_scenario):
    ctl = circle_scenario.build_controller()
    start = _upright_start(ctl)
    xla = vtolpc.simulate(ctl, start, timing=Timing(t_final=5.0, dt=DT), engine="xla")
    native = vtolpc.simulate(ctl, start, timing=Timing(t_final=5.0, dt=DT), engine="native")
    assert native.meta["engine"] == "native"
    np.testing.assert_allclose(native.x, xla.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(native.R, xla.R, rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- smoothness of the reference
def _sampled_reference():
    t = np.array([0.0, 1.0, 2.0])
    p = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.0], [1.5, 2.0, -0.5]])
    v = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    return SampledReference(t, p, v, np.zeros((3, 3)))


def test_a_c2_reference_declares_it_honestly():
    """The sampled reference's jerk jumps at a knot (it is C2, as it declares), while its
    acceleration does not."""
    ref = _sampled_reference()
    assert ref.continuity == 2
    left, right = (np.asarray(ref.jet(1.0 + s * 1e-7, 3).position) for s in (-1, 1))
    np.testing.assert_allclose(left[2], right[2], atol=1e-5)
    assert np.max(np.abs(left[3] - right[3])) > 1.0


def test_tracking_refuses_a_reference_without_four_continuous_derivatives():
    sc = get_scenario("circle")
    ctl = sc.build_controller()
    modules = (ctl.pmpc, ctl.extraction, ctl.attitude)
    with pytest.raises(
        ValueError, match=r"^TrackReference: .*SampledReference is C2 .* needs C4 .* check_smoothness=False"
    ) as e:
        PositionController(*modules, None, TrackReference(_sampled_reference(), check_authority=False))
    assert "\n" not in str(e.value)
    rough = TrackReference(_sampled_reference(), check_authority=False, check_smoothness=False)
    flown = PositionController(*modules, None, rough)
    assert flown.goal.reference.continuity == 2
    with pytest.raises(ValueError, match=r"LeeGeometricController: .* C2 .* MinimumSnap through its points\.$"):
        LeeGeometricController(goal=rough)
    PX4Cascade(goal=rough)  # velocity and acceleration feedforward only: C2 is enough
