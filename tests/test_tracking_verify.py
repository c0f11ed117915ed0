"""Judging a tracking run against its moving reference: the point-mass error system, the batch's
summaries, ``verify`` and ``compare`` on a tracking scenario, and the CLI summary.

* the law (T1) on the exact point mass: the tracking error obeys the set-point closed loop, so
  its trajectory from any initial error equals the set-point law's from the same error (SciPy);
* ``verify circle`` converges from the special attitudes (upside down included) and random
  starts, measuring ``|x - x*(t)|`` and the eq. (8) attitude error as recomputed from
  ``simulate``'s trajectory and the reference;
* ``compare`` on a tracking scenario flies the compositions and the baselines tracking it, reports
  the tracking error after the transient; a baseline flies a path too (its goal's timing state);
* the ``simulate`` summary does not report the controller's clock as an integral state.
"""

from __future__ import annotations

import csv

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rich.console import Console
from scipy.integrate import solve_ivp

import vtolpc
from vtolpc.analysis.comparison import compare
from vtolpc.cli.simulate import _summary
from vtolpc.control.composition import tracking_thrust
from vtolpc.control.goals.base import GoalInstant
from vtolpc.control.registry import build_controller
from vtolpc.references import Circle
from vtolpc.references.base import time_derivatives
from vtolpc.scenarios.library import get_scenario
from vtolpc.sim.spec import Timing
from vtolpc.verify.config import VerifyConfig
from vtolpc.verify.plan import VerifyPlan
from vtolpc.verify.run import run_verify
from vtolpc.verify.sampling import sample_initial_conditions

DT = 5e-3
EPS_X = 0.05  # verify's default position tolerance (m)
T_VERIFY = 35.0  # the slowest special attitude settles at about 25 s, then a 5 s hold


@pytest.fixture(scope="module")
def circle():
    sc = get_scenario("circle")
    return sc, sc.build_controller()


# ----------------------------------------------------------------------------- the point mass
_LAW, _VEH = vtolpc.NestedSaturation(), vtolpc.Vehicle.paper()
_REF = Circle(np.zeros(3), 2.0, 8.0)
_E3 = np.array([0.0, 0.0, 1.0])


@jax.jit
def _tracking_rhs(t, y):
    """Exact point mass ``x' = v, v' = g e3 + Td / m`` under (T1) on the circle."""
    x, v = y[:3], y[3:]
    xr, vr, ar = time_derivatives(_REF.position, t, 2)
    Td = tracking_thrust(_LAW, _VEH, x, v, jnp.zeros(0), GoalInstant(xr, vr, ar, None, {}))
    return jnp.concatenate([v, _VEH.gravity * _E3 + Td / _VEH.mass])


@jax.jit
def _setpoint_rhs(t, y):
    """The set-point law (9) at ``x* = 0`` on the same point mass."""
    Td = _LAW.thrust(y[:3], y[3:], jnp.zeros(0), _VEH)
    return jnp.concatenate([y[3:], _VEH.gravity * _E3 + Td / _VEH.mass])


def _solve(rhs, y0, ts):
    sol = solve_ivp(
        lambda t, y: np.asarray(rhs(jnp.asarray(t), jnp.asarray(y))),
        (0.0, ts[-1]),
        y0,
        t_eval=ts,
        rtol=1e-11,
        atol=1e-12,
    )
    assert sol.success
    return sol.y.T


@settings(max_examples=5, deadline=None)
@given(
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
)
def test_point_mass_tracking_error_is_the_setpoint_closed_loop(xt0, vt0):
    """(T1) on the exact point mass gives ``vt' = -sigma(.)``: the tracking error of the circle from
    ``(xt0, vt0)`` is the set-point law's trajectory from ``(xt0, vt0)`` (large errors included,
    both integrated by SciPy), and it decreases to zero."""
    ts = np.linspace(0.0, 12.0, 61)
    ref = np.asarray(jax.vmap(_REF.position)(jnp.asarray(ts)))
    vref = np.asarray(jax.vmap(_REF.velocity)(jnp.asarray(ts)))
    y0 = np.concatenate([ref[0] + np.asarray(xt0), vref[0] + np.asarray(vt0)])
    tracked = _solve(_tracking_rhs, y0, ts)
    setpoint = _solve(_setpoint_rhs, np.concatenate([xt0, vt0]), ts)
    np.testing.assert_allclose(tracked[:, :3] - ref, setpoint[:, :3], atol=1e-7)
    np.testing.assert_allclose(tracked[:, 3:] - vref, setpoint[:, 3:], atol=1e-7)


# ----------------------------------------------------------------------------- verify
@pytest.mark.slow
def test_verify_judges_convergence_to_the_moving_reference(circle, tmp_path):
    """``verify circle``: the four special attitudes at ``x*(0)`` (upside down included) and random
    starts within 1 m all converge to the circle within 5 cm and 2 deg over the last 5 s; a
    sample's ``final_error`` and ``settle_time`` are those recomputed from ``simulate``'s run of
    the same start against the reference's own position ``x*(t)``."""
    sc, ctl = circle
    ic = sample_initial_conditions(8, sc.initial.x, radius=1.0, seed=3)
    vcfg = VerifyConfig(Timing(T_VERIFY, DT), chunk=8, engine="xla")
    summary = run_verify(VerifyPlan(ctl, sc.vehicle, ic, vcfg), tmp_path / "v", threads=1).summary
    assert summary["converged"] == 8, summary["worst_cases"]
    rows = list(csv.DictReader(open(tmp_path / "v" / "samples.csv")))
    for i in (1,):  # upside down
        traj = vtolpc.simulate(
            ctl,
            vtolpc.State(ic.x[i], ic.v[i], ic.rotations()[i], ic.w[i]),
            timing=Timing(t_final=T_VERIFY, dt=DT),
            engine="xla",
        )
        err = np.linalg.norm(traj.x - np.asarray(jax.vmap(sc.reference.position)(jnp.asarray(traj.t))), axis=1)
        out = np.flatnonzero(err >= EPS_X)
        assert float(rows[i]["final_error"]) == pytest.approx(err[-1], rel=1e-9, abs=1e-12)
        assert float(rows[i]["settle_time"]) == pytest.approx((out[-1] + 1) * DT)
        Rt = traj.diagnostics["Rt"][-1]  # eq. (8)'s attitude error against Rr, not against R*
        angle = np.degrees(np.arccos(np.clip((np.trace(Rt) - 1) / 2, -1, 1)))
        assert float(rows[i]["final_attitude_error_deg"]) == pytest.approx(angle, abs=1e-6)


# ----------------------------------------------------------------------------- compare
@pytest.fixture(scope="module")
def comparison(circle):
    return compare(["paper"], [circle[0]], timing=Timing(4.0, DT))


def test_compare_tracks_with_the_compositions(circle, comparison):
    """On ``circle`` the paper's composition tracks the reference (an error after the transient near
    rounding from its start state). (The baselines on the same references: test_tracking.py.)"""
    sc, _ = circle
    rows = {r["controller"]: r for r in comparison.rows}
    r = rows["paper"]
    assert r["status"] == "ok" and r["converged"]
    assert r["t_5cm_s"] == 0.0 and r["rms_error_m"] <= r["max_error_m"] < 1e-8
    traj = comparison.trajectories[("paper", "circle")]
    np.testing.assert_allclose(traj.diagnostics["x_ref"][-1], sc.reference.position(4.0), atol=1e-12)


def test_baselines_fly_a_path():
    """A baseline built on a path flies it: its goal is the path, with the path's timing state
    ``(theta, theta')`` from the start; ``compare`` flies a baseline on a path scenario, and the
    point it is steered to moves along the path."""
    goal = vtolpc.FollowPath(_REF, 1.0)
    ctl = build_controller("px4", vtolpc.Vehicle.paper(), goal)
    assert isinstance(ctl, vtolpc.PX4Cascade) and ctl.goal is goal and ctl.follows_reference
    z = ctl.initial_state()
    assert set(z.goal) == {"theta", "theta_rate"} and float(z.goal["theta_rate"]) > 0.0
    sc = get_scenario("path-circle")
    result = compare(["lee-geometric"], [sc], timing=sc.timing.replace(t_final=0.1))
    (row,) = result.rows
    assert row["status"] == "ok" and row["kind"] == "baseline", row
    traj = result.trajectories[("lee-geometric", "path-circle")]
    assert np.all(np.diff(traj.z.goal["theta"]) > 0)


# ----------------------------------------------------------------------------- the CLI summary
def test_simulate_summary_does_not_report_the_clock_as_an_integral_state(circle, comparison):
    """Under (9) the circle's controller state is only the goal's clock ``t``: the ``simulate``
    summary reports no integral state (``static``) and no feedback state, the clock as the goal's
    state, and the error against ``x*(t)``."""
    sc, _ = circle
    traj = comparison.trajectories[("paper", "circle")]
    assert traj.z.feedback["pmpc"].shape == (len(traj.t), 0)
    assert all(np.size(v[-1]) == 0 for v in traj.z.feedback.values())
    np.testing.assert_allclose(traj.z.goal["clock"], traj.t, rtol=0, atol=1e-12)
    console = Console(record=True, width=200)
    run = sc.replace(timing=Timing(4.0, DT))
    console.print(_summary(run, traj, 1.0, {"pmpc": "nested-saturation", "saturation": "tanh"}))
    text = " ".join(console.export_text().replace("│", " ").split())
    assert "tanh saturation, static" in text and "final controller state" not in text
    assert "goal state clock 4 at the end" in text
    assert "final |x - x*(t)|" in text
