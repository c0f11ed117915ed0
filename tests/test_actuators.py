"""The quadrotor mixer of the paper's Sec. III: exact inverse, achievability and priority under limits."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import vtolpc as v
from vtolpc.model.actuators import ThrustTorqueLimits

C, D, RMIN, RMAX = 50.0, 0.25, 0.0, 0.2
MIXER = v.QuadrotorMixer(c=C, d=D, rotor_min=RMIN, rotor_max=RMAX)
FREE = v.QuadrotorMixer(c=C, d=D)


def _paper_map(r):
    """The mixer of Sec. III, written out independently of the library."""
    r1, r2, r3, r4 = r
    return np.array([C * (r1 + r2 + r3 + r4), C * D * (-r2 + r4), C * D * (r1 - r3), r1 - r2 + r3 - r4])


@jax.jit
def _mix(m, u, tau):
    r = m.allocate(u, tau)
    ua, ta = m.wrench(r)
    return r, ua, ta


def test_matrix_is_the_papers_map_and_inverse_is_exact():
    M = np.asarray(MIXER.matrix())
    for r in np.eye(4):
        np.testing.assert_array_equal(M @ r, _paper_map(r))
    rng = np.random.default_rng(0)
    for _ in range(20):
        w = rng.normal(size=4) * [20.0, 1.0, 1.0, 0.1]
        r = np.asarray(FREE.rotor_torques(w[0], jnp.asarray(w[1:])))
        np.testing.assert_allclose(_paper_map(r), w, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(np.asarray(jnp.linalg.inv(M)) @ _paper_map(r), r, atol=1e-14)


def test_no_limits_passes_through_exactly():
    u, tau = jnp.asarray(19.62), jnp.array([0.3, -1.0, 0.05])
    ua, ta = FREE(u, tau)
    assert ua is u and ta is tau


wrenches = st.tuples(st.floats(-10.0, 60.0), st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(-0.5, 0.5))


@given(wrenches)
def test_limited_output_is_achievable_and_priority_holds(w):
    u, tau = float(w[0]), np.array(w[1:])
    r, ua, ta = (np.asarray(a) for a in _mix(MIXER, jnp.asarray(u), jnp.asarray(tau)))
    # achievable: rotor torques inside the limits, and (u, tau) is what they produce
    assert np.all(r >= RMIN - 1e-15) and np.all(r <= RMAX + 1e-15)
    np.testing.assert_allclose(_paper_map(r), np.concatenate([[ua], ta]), rtol=1e-12, atol=1e-12)
    # 1. thrust kept unless outside [4 c rmin, 4 c rmax]
    np.testing.assert_allclose(ua, np.clip(u, 4 * C * RMIN, 4 * C * RMAX), rtol=1e-12, atol=1e-12)
    # 2. roll/pitch: same direction, scaled by alpha in [0, 1]
    rp, rp_a = tau[:2], ta[:2]
    assert np.linalg.norm(rp_a) <= np.linalg.norm(rp) + 1e-12
    assert abs(rp[0] * rp_a[1] - rp[1] * rp_a[0]) <= 1e-9 and rp @ rp_a >= -1e-12
    # 3. yaw: same sign, never larger
    assert abs(ta[2]) <= abs(tau[2]) + 1e-12 and tau[2] * ta[2] >= -1e-15
    # priority: if thrust with roll/pitch fits (yaw dropped), roll/pitch is delivered in full
    uc = np.clip(u, 4 * C * RMIN, 4 * C * RMAX)
    r_rp = np.asarray(FREE.rotor_torques(uc, jnp.array([tau[0], tau[1], 0.0])))
    if np.all(r_rp >= RMIN) and np.all(r_rp <= RMAX):
        np.testing.assert_allclose(rp_a, rp, rtol=1e-10, atol=1e-10)
    # an achievable command is returned unchanged
    r_full = np.asarray(FREE.rotor_torques(u, jnp.asarray(tau)))
    if np.all(r_full >= RMIN) and np.all(r_full <= RMAX):
        np.testing.assert_allclose(np.concatenate([[ua], ta]), w, rtol=1e-10, atol=1e-10)


def test_yaw_is_dropped_before_roll_pitch():
    # hover thrust with a large yaw demand and a feasible roll: roll kept, yaw reduced
    u, tau = jnp.asarray(19.62), jnp.array([1.0, 0.0, 10.0])
    _, ua, ta = _mix(MIXER, u, tau)
    np.testing.assert_allclose(ua, 19.62, rtol=1e-13)
    np.testing.assert_allclose(ta[:2], [1.0, 0.0], rtol=1e-12, atol=1e-13)
    assert 0 <= float(ta[2]) < 10.0


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(c=0.0), "c"),
        (dict(d=-1.0), "d"),
        (dict(rotor_min=1.0, rotor_max=0.5), "rotor_min"),
        (dict(time_constant=0.0), "time_constant"),
    ],
)
def test_bad_mixer_parameters(kwargs, field):
    with pytest.raises(ValueError, match=field):
        v.QuadrotorMixer(**kwargs)


# ----------------------------------------------------------------------------- the thrust and torque range
BOX = ThrustTorqueLimits(40.0, [2.0, 3.0, 0.5])
_normal = dict(allow_subnormal=False)  # XLA on CPU flushes subnormals to zero
box_wrenches = st.tuples(
    st.floats(-20.0, 120.0, **_normal),
    st.floats(-10.0, 10.0, **_normal),
    st.floats(-10.0, 10.0, **_normal),
    st.floats(-1.0, 1.0, **_normal),
)


@given(box_wrenches)
def test_thrust_torque_range_clips_to_the_box_and_keeps_what_fits(w):
    """The achievable input lies in the box, equals the command where it fits, and is a projection
    (achieving it again changes nothing): each component is the nearest value of its interval."""
    u, tau = float(w[0]), np.array(w[1:])
    ua, ta = (np.asarray(a) for a in BOX.achievable(jnp.asarray(u), jnp.asarray(tau)))
    bound = np.array([2.0, 3.0, 0.5])
    assert 0.0 <= ua <= 40.0 and np.all(np.abs(ta) <= bound)
    assert ua == min(max(u, 0.0), 40.0)
    np.testing.assert_array_equal(ta, np.where(np.abs(tau) <= bound, tau, np.sign(tau) * bound))
    again = BOX.achievable(jnp.asarray(ua), jnp.asarray(ta))
    assert float(again[0]) == ua and np.array_equal(np.asarray(again[1]), ta)


def test_range_for_a_vehicle_is_the_px4_baselines_actuator_model():
    """``u_max = m g / MPC_THR_HOVER`` (the PX4 cascade's T_max) and ``tau_max = J_ii torque_authority``."""
    veh = v.Vehicle.paper()
    box = ThrustTorqueLimits.for_vehicle(veh)
    px4 = v.PX4Cascade(veh)
    assert float(box.thrust_max) == pytest.approx(float(px4.thrust_max), rel=1e-15)
    np.testing.assert_allclose(np.asarray(box.torque_max), px4.torque_authority * np.diag(np.asarray(veh.inertia)))


@pytest.mark.parametrize(
    "args, field", [((0.0, 1.0), "thrust_max"), ((np.inf, 1.0), "thrust_max"), ((1.0, [1.0, -1.0, 1.0]), "torque_max")]
)
def test_bad_range_parameters(args, field):
    with pytest.raises(ValueError, match=field):
        ThrustTorqueLimits(*args)
