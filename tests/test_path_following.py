"""Path following (Remark V.5): a closed path at an assigned speed with no time schedule, laws
(P1), (P2) of :mod:`vtolpc.control.goals.path` with (T1).

* on the exact point mass the error to the moving path point obeys the set-point closed loop
  (SciPy, against the set-point law from the same error), the distance to the path and the
  speed error go to zero from 10 m off;
* a gust that delays the point mass makes the tracking law (T1) chase its schedule (back to
  ``x*(t)``) while the path follower returns to the path at the speed V with its delay kept;
* the vehicle does the same from 10 m off upside down, and eq. (8) holds along the run;
* bad paths and speeds are refused with the field named.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import vtolpc
from _support import assert_eq8
from vtolpc.control.composition import PositionController, tracking_thrust
from vtolpc.control.goals import FollowPath, TrackReference
from vtolpc.references import Circle, Helix, MinimumSnap, SetPoint
from vtolpc.references.base import time_derivatives
from vtolpc.scenarios.library import MIN_SNAP_TIMES, MIN_SNAP_WAYPOINTS, PATH_SPEED, get_scenario
from vtolpc.sim.spec import Timing

RADIUS = 2.0
_E3 = np.array([0.0, 0.0, 1.0])


def _follower(path, speed=PATH_SPEED, **kw):
    return PositionController(
        vtolpc.NestedSaturation(),
        vtolpc.FixedHeadingExtraction(),
        vtolpc.ChaturvediAttitude(),
        None,
        FollowPath(path, speed, **kw),
    )


def _goal_rhs(goal, x, y_goal):
    """The path follower's instant at ``x`` with the goal state ``y_goal = (theta, theta')``, and
    the rate ``(theta', theta'')`` of that state."""
    instant = goal.instant(x, {"theta": y_goal[0], "theta_rate": y_goal[1]})
    return instant, jnp.stack([instant.rate["theta"], instant.rate["theta_rate"]])


def _goal_start(ctl, state):
    """``(theta, theta')`` of the controller's initial state at ``state`` (its PMPC has no state)."""
    z = ctl.initial_state(state)
    assert z.feedback["pmpc"].shape == (0,) and set(z.goal) == {"theta", "theta_rate"}
    return np.array([float(z.goal["theta"]), float(z.goal["theta_rate"])])


def _circle_distance(x):
    """Closed form: the distance of ``x`` (N, 3) to the horizontal circle of radius 2 about 0."""
    return np.hypot(np.hypot(x[:, 0], x[:, 1]) - RADIUS, x[:, 2])


# ----------------------------------------------------------------------------- the point mass
@pytest.fixture(scope="module")
def point_mass_runs():
    """The point mass under (T1) + (P1), (P2) from rest 10 m off the circle, and the set-point law (9)
    from the same initial error (both SciPy)."""
    ctl = _follower(Circle(np.zeros(3), RADIUS, 8.0))
    law, veh = ctl.pmpc, ctl.vehicle

    @jax.jit
    def follow(y):
        x, v = y[:3], y[3:6]
        instant, goal_rate = _goal_rhs(ctl.goal, x, y[6:])
        Td = tracking_thrust(law, veh, x, v, jnp.zeros(0), instant)
        return jnp.concatenate([v, veh.gravity * _E3 + Td / veh.mass, goal_rate]), instant.position, instant.velocity

    @jax.jit
    def setpoint(y):
        Td = law.thrust(y[:3], y[3:], jnp.zeros(0), veh)
        return jnp.concatenate([y[3:], veh.gravity * _E3 + Td / veh.mass])

    x0 = np.array([12.0, 0.0, 0.0])
    z0 = _goal_start(ctl, vtolpc.State(x0, np.zeros(3), np.eye(3), np.zeros(3)))
    ts = np.linspace(0.0, 60.0, 241)
    kw = dict(t_eval=ts, rtol=1e-11, atol=1e-12)
    a = solve_ivp(
        lambda t, y: np.asarray(follow(jnp.asarray(y))[0]), (0, 60.0), np.concatenate([x0, np.zeros(3), z0]), **kw
    )
    refs = [follow(jnp.asarray(y)) for y in a.y.T]
    xr, vr = (np.array([r[k] for r in refs]) for k in (1, 2))
    e0 = np.concatenate([x0 - xr[0], -vr[0]])
    b = solve_ivp(lambda t, y: np.asarray(setpoint(jnp.asarray(y))), (0, 60.0), e0, **kw)
    assert a.success and b.success
    return ts, a.y.T, xr, vr, b.y.T


def test_point_mass_error_to_the_path_point_is_the_setpoint_closed_loop(point_mass_runs):
    """``x - gamma(theta)`` and ``v - gamma' theta'`` equal the set-point law's error trajectory from
    the same initial error, though the point's motion depends on the vehicle's position (P1)."""
    _, y, xr, vr, e = point_mass_runs
    np.testing.assert_allclose(y[:, :3] - xr, e[:, :3], atol=1e-6)
    np.testing.assert_allclose(y[:, 3:6] - vr, e[:, 3:], atol=1e-6)


def test_point_mass_reaches_the_path_at_the_assigned_speed(point_mass_runs):
    """From 10 m off: the distance to the circle (closed form) and the speed error decrease to
    below 1e-3 by 60 s (the slowest pole of the paper's gains is 0.2 /s)."""
    ts, y, _, _, _ = point_mass_runs
    d = _circle_distance(y[:, :3])
    speed_error = np.abs(np.linalg.norm(y[:, 3:6], axis=1) - PATH_SPEED)
    assert d[0] == pytest.approx(10.0)
    late = ts >= 55.0
    assert d[late].max() < 1e-3 and speed_error[late].max() < 1e-3


GUST = (1.0, 2.5, 2.0)  # on from 1 s to 2.5 s, 2 m/s^2 against the velocity


def _gust(t, v):
    start, end, accel = GUST
    return jnp.where((t >= start) & (t < end), -accel, 0.0) * v / jnp.linalg.norm(v)


def _piecewise_solve(f, y0, ts):
    """SciPy on the exact point mass, restarted at the gust's ends (where ``f`` jumps)."""
    ys, cuts = [], (0.0, GUST[0], GUST[1], ts[-1])
    for a, b in zip(cuts[:-1], cuts[1:]):
        last = b == ts[-1]
        keep = ts[(ts >= a) & ((ts <= b) if last else (ts < b))]
        t_eval = keep if last else np.append(keep, b)  # b: where the next segment starts
        r = solve_ivp(lambda t, y: np.asarray(f(t, jnp.asarray(y))), (a, b), y0, t_eval=t_eval, rtol=1e-10, atol=1e-12)
        assert r.success
        ys.append(r.y.T if last else r.y.T[:-1])
        y0 = r.y[:, -1]
    return np.concatenate(ys)


def test_a_gust_makes_tracking_chase_its_schedule_and_the_path_follower_keep_its_delay():
    """The point mass on the circle from its start state, a 2 m/s^2 gust against the motion for
    1.5 s. Both laws bring it back to the path (closed-form distance) at the speed V. The tracking
    law (T1) also brings it back to its schedule: the phase lag behind ``x*(t)`` goes to zero. The
    path follower has no schedule: the delay stays, constant over the last 10 s (it does not chase)."""
    circle = Circle(np.zeros(3), RADIUS, 8.0)
    modules = (vtolpc.NestedSaturation(), vtolpc.FixedHeadingExtraction(), vtolpc.ChaturvediAttitude())
    track = PositionController(*modules, None, TrackReference(circle))
    follow = _follower(circle, coupling=1.0)
    law, veh = track.pmpc, track.vehicle

    @jax.jit
    def f_track(t, y):
        x, v = y[:3], y[3:]
        xr, vr, ar = time_derivatives(circle.position, t, 2)
        Td = law.thrust(x - xr, v - vr, jnp.zeros(0), veh) + veh.mass * ar  # (T1), written out
        return jnp.concatenate([v, veh.gravity * _E3 + Td / veh.mass + _gust(t, v)])

    @jax.jit
    def f_follow(t, y):
        x, v = y[:3], y[3:6]
        instant, goal_rate = _goal_rhs(follow.goal, x, y[6:])
        Td = tracking_thrust(law, veh, x, v, jnp.zeros(0), instant)
        return jnp.concatenate([v, veh.gravity * _E3 + Td / veh.mass + _gust(t, v), goal_rate])

    x0, v0 = (np.asarray(d) for d in circle.jet(0.0, 1).position)
    z0 = _goal_start(follow, vtolpc.State(x0, v0, np.eye(3), np.zeros(3)))
    ts = np.linspace(0.0, 40.0, 401)
    runs = {
        "track": _piecewise_solve(f_track, np.concatenate([x0, v0]), ts),
        "follow": _piecewise_solve(f_follow, np.concatenate([x0, v0, z0]), ts),
    }
    lag = {}
    for name, y in runs.items():
        x, v = y[:, :3], y[:, 3:6]
        assert _circle_distance(x)[-1] < 2e-3 and abs(np.linalg.norm(v[-1]) / PATH_SPEED - 1) < 1e-3, name
        lag[name] = 2 * np.pi / 8.0 * ts - np.unwrap(np.arctan2(x[:, 1], x[:, 0]))  # behind the schedule (rad)
    at_end_of_gust = int(np.searchsorted(ts, GUST[1]))
    assert lag["track"][at_end_of_gust] > 0.3 and lag["follow"][at_end_of_gust] > 0.3  # both delayed
    assert abs(lag["track"][-1]) < 1e-3  # tracking: back on schedule
    late = ts >= ts[-1] - 10.0
    assert lag["follow"][-1] > 0.05 and np.ptp(lag["follow"][late]) < 0.01  # follower: delay kept, no chase


# ----------------------------------------------------------------------------- the vehicle
@pytest.mark.slow
def test_vehicle_follows_the_path_from_10_m_off_upside_down():
    """``path-circle`` started upside down 10 m off the path: the distance (closed form) and the
    speed error go to zero, and along the whole run (the flip included) ``Rt, wt, tau_d`` obey
    eq. (8) and the AD ``wr``, ``wr'`` (through the timing states' flow) match central differences."""
    sc = get_scenario("path-circle")
    ctl = sc.build_controller()
    start = vtolpc.State(sc.initial.x, sc.initial.v, np.diag([1.0, -1.0, -1.0]), sc.initial.w)
    dt = 1e-3
    traj = vtolpc.simulate(ctl, start, timing=Timing(t_final=60.0, dt=dt), engine="xla")
    d = _circle_distance(traj.x)
    late = traj.t >= 55.0
    assert d[0] == pytest.approx(10.0) and d[late].max() < 1e-3
    assert np.abs(traj.speed[late] - PATH_SPEED).max() < 1e-3
    assert traj.position_error()[late].max() < 1e-3  # against gamma(theta): the trajectory's x_ref
    assert np.abs(traj.diagnostics["wr_dot"]).max() > 0.1
    assert_eq8(traj, ctl.vehicle.inertia, dt)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("path", "speed", "match"),
    [
        (SetPoint([0.0, 0.0, 0.0]), PATH_SPEED, "has no span"),
        (Helix(np.zeros(3), 2.0, 8.0, 0.5), PATH_SPEED, "is not closed: its position differs"),
        (MinimumSnap(MIN_SNAP_TIMES, MIN_SNAP_WAYPOINTS), PATH_SPEED, "has a zero tangent at theta = "),
        (Circle(np.zeros(3), RADIUS, 8.0), 0.0, "speed must be a finite number > 0"),
        (Circle(np.zeros(3), RADIUS, 8.0), 4.0, "beyond the outer saturation M1 = 5"),
    ],
    ids=["set-point", "helix", "min-snap-at-rest", "zero-speed", "too-fast"],
)
def test_bad_paths_are_refused(path, speed, match):
    with pytest.raises(ValueError, match=match):
        _follower(path, speed)
