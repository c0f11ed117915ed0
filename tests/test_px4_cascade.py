"""D terms of the PX4-style cascade.

The velocity D (``MPC_XY_VEL_D_ACC``, ``MPC_Z_VEL_D_ACC``) and rate D (``MC_*RATE_D``) act on
filtered derivatives of the measured velocity and body rate, first-order filter states in ``z``
(``s' = omega_c (y - s)``, estimate ``omega_c (y - s)``). Checked here:

* the filter, driven by the controller's own ``z_dot`` along a prescribed sinusoid, equals the
  closed-form solution of the first-order filter, and its estimate tracks the true derivative
  within the filter's steady-state error ``A w^2 / sqrt(omega_c^2 + w^2)``;
* with the D gains 0 the filters are disconnected (any filter state gives the same run, bit for
  bit) and the D terms enter only as ``-D * estimate`` (equal outputs where the estimate is 0);
* the simulator starts the filters at the measured ``v, w``: no derivative kick at ``t = 0``;
* with the D terms the cascade still converges on the paper's case 1 and the set-point step;
* the rate D damps the rate-loop resonance that a first-order actuator lag creates: a smaller
  overshoot of a rate step than without;
* (slow) the documented forward-Euler bound on the digital control period holds.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import vtolpc as v
from _support import central_diff, rodrigues_np
from vtolpc.analysis.comparison import comparison_metrics
from vtolpc.sim.spec import Timing

D_OFF = dict(mpc_xy_vel_d_acc=0.0, mpc_z_vel_d_acc=0.0, mc_rollrate_d=0.0, mc_pitchrate_d=0.0, mc_yawrate_d=0.0)
DT = 5e-3
FILTERS = ("velocity_filter", "rate_filter")
INTEGRALS = ("velocity_integral", "rate_integral")


def _z(integrals=None, filters=None):
    """A set-point PX4Cascade state: the velocity and rate integrators, the velocity and rate
    derivative filters (3 entries each; zeros when not given)."""
    i = jnp.zeros(6) if integrals is None else jnp.asarray(integrals)
    s = jnp.zeros(6) if filters is None else jnp.asarray(filters)
    return v.ControllerState.make(
        {"velocity_integral": i[:3], "rate_integral": i[3:], "velocity_filter": s[:3], "rate_filter": s[3:]}
    )


def _cat(parts, names):
    """The named (3,) parts one after the other, (6,)."""
    return jnp.concatenate([parts[n] for n in names])


def _rk4(f, y0, h, n):
    def step(y, k):
        t = k * h
        k1 = f(t, y)
        k2 = f(t + h / 2, y + h / 2 * k1)
        k3 = f(t + h / 2, y + h / 2 * k2)
        k4 = f(t + h, y + h * k3)
        y1 = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return y1, y1

    return jax.lax.scan(step, y0, jnp.arange(n))[1]


# ----------------------------------------------------------------------------- the filter
def test_filtered_derivatives_match_the_first_order_filter_in_closed_form():
    """v(t) = A sin(om t) e1 (and e3), w(t) = B sin(om2 t) (e1, e3), filters from 0 = y(0): the filter
    states integrated with the controller's own z_dot equal s(t) of s' = a (y - s) in closed form, and
    the estimate a (y - s) tracks y' = A om cos(om t) with the steady-state error of the low pass."""
    ctl = v.PX4Cascade()
    A, om, B, om2 = 2.0, 3.0, 1.5, 20.0
    a_v, a_w = ctl.velocity_cutoff, ctl.rate_cutoff
    assert a_v == pytest.approx(2 * np.pi * 5.0) and a_w == pytest.approx(
        2 * np.pi * 30.0
    )  # MPC_VELD_LP, IMU_DGYRO_CUTOFF
    axes = jnp.array([1.0, 0.0, 1.0])

    def signals(t):
        return A * jnp.sin(om * t) * axes, B * jnp.sin(om2 * t) * axes

    def state(t):
        vel, w = signals(t)
        return v.State(jnp.zeros(3), vel, jnp.eye(3), w)

    def f(t, s):
        return _cat(ctl(state(t), _z(filters=s)).z_dot.feedback, FILTERS)

    h, n = 1e-4, 40000  # 4 s: past the transient (20 / omega_c) more than a period of each sinusoid
    s = np.asarray(jax.jit(lambda: _rk4(f, jnp.zeros(6), h, n))())
    t = h * np.arange(1, n + 1)

    def closed_form(amp, w_, a):
        # s' = a (amp sin(w t) - s), s(0) = 0
        return amp * a / (a * a + w_ * w_) * (a * np.sin(w_ * t) - w_ * np.cos(w_ * t) + w_ * np.exp(-a * t))

    sv, sw = closed_form(A, om, a_v), closed_form(B, om2, a_w)
    np.testing.assert_allclose(s[:, 0], sv, atol=1e-9)
    np.testing.assert_allclose(s[:, 3], sw, atol=1e-9)
    np.testing.assert_array_equal(s[:, [1, 4]], 0.0)
    # the estimates the D terms use, at the integrated filter states
    est = jax.jit(jax.vmap(lambda tt, ss: ctl.derivative_estimates(state(tt), _z(filters=ss))))(t, s)
    vd, wd = (np.asarray(e) for e in est)
    for d, amp, w_, a, tail in ((vd, A, om, a_v, t > 20 / a_v), (wd, B, om2, a_w, t > 20 / a_w)):
        true = amp * w_ * np.cos(w_ * t)
        bound = amp * w_ * w_ / np.sqrt(a * a + w_ * w_)  # |H(j w) - j w| amp: the low pass's lag
        err = np.abs(d[:, 0] - true)[tail]
        assert err.max() <= bound * (1 + 1e-6)
        assert err.max() >= 0.9 * bound  # and the bound is the actual steady-state error (not loose)
        np.testing.assert_allclose(d[:, 2], d[:, 0], rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------- D off, D on
def _random_state(rng):
    return v.State(rng.normal(size=3), rng.normal(size=3), rodrigues_np(rng.uniform(-1.5, 1.5, 3)), rng.normal(size=3))


def test_d_terms_enter_only_through_the_derivative_estimates():
    """With D = 0 the filter states do not matter; with the PX4 D gains, at filter states equal to the
    measurement (estimate 0) the outputs are those of D = 0; otherwise the torque differs by
    -J alpha_max D omega_c (w - s) (rate D on the measurement)."""
    on, off = v.PX4Cascade(), v.PX4Cascade(**D_OFF)
    f_on, f_off = jax.jit(lambda s, z: on(s, z)), jax.jit(lambda s, z: off(s, z))
    rng = np.random.default_rng(4)
    J = np.asarray(on.vehicle.inertia)
    d_rate = np.array([on.mc_rollrate_d, on.mc_pitchrate_d, on.mc_yawrate_d])
    for _ in range(6):
        st = _random_state(rng)
        integ = 0.2 * rng.normal(size=6)
        z_meas = _z(integ, np.concatenate([st.v, st.w]))
        z_other = _z(integ, rng.normal(size=6))
        a, b, c = f_off(st, z_meas), f_off(st, z_other), f_on(st, z_meas)
        for k in ("thrust", "torque", "Td", "Rr", "wr"):
            np.testing.assert_array_equal(np.asarray(getattr(a, k)), np.asarray(getattr(b, k)), err_msg=k)
            np.testing.assert_allclose(
                np.asarray(getattr(c, k)), np.asarray(getattr(a, k)), rtol=1e-13, atol=1e-13, err_msg=k
            )
        np.testing.assert_allclose(
            np.asarray(_cat(c.z_dot.feedback, INTEGRALS)),
            np.asarray(_cat(a.z_dot.feedback, INTEGRALS)),
            rtol=1e-13,
            atol=1e-13,
        )
        np.testing.assert_allclose(np.asarray(_cat(c.z_dot.feedback, FILTERS)), 0.0, atol=1e-13)  # s = y: at rest
        assert c.z_dot.goal == {} and c.z_dot.logic is None and c.z_dot.jumps is None
        # the rate D on its own: same velocity filter (estimate 0), rate filter off the measurement
        rate_filter = st.w - 0.01 * rng.normal(size=3)
        z_r = _z(integ, np.concatenate([st.v, rate_filter]))
        dr, d0 = f_on(st, z_r), f_on(st, z_meas)
        w_dot = on.rate_cutoff * (st.w - rate_filter)
        expect = -J @ (on.torque_authority * d_rate * w_dot)
        np.testing.assert_allclose(np.asarray(dr.torque) - np.asarray(d0.torque), expect, rtol=1e-9, atol=1e-10)


@pytest.fixture(scope="module")
def d_off_runs():
    """Paper case 1 with the D gains 0, from the simulator's initial state and from random filter states."""
    sc = v.get_scenario("paper-case1")
    ctl = v.PX4Cascade(sc.vehicle, sc.target, **D_OFF)
    z_rand = _z(filters=np.random.default_rng(1).normal(size=6))
    return [v.simulate(ctl, sc.initial, timing=Timing(t_final=4.0, dt=DT), z0=z0) for z0 in (None, z_rand)]


def test_d_off_runs_do_not_depend_on_the_filter_states(d_off_runs):
    a, b = d_off_runs
    for k in ("x", "v", "R", "w", "u", "tau"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    for k in INTEGRALS:
        np.testing.assert_array_equal(a.z.feedback[k], b.z.feedback[k], err_msg=k)
    assert not np.array_equal(a.z.feedback["rate_filter"][0], b.z.feedback["rate_filter"][0])  # they did differ


def test_simulator_starts_the_filters_at_the_measurement():
    sc = v.get_scenario("paper-case1")
    start = v.State(np.array([1.0, 1.0, 1.0]), np.array([0.5, -0.3, 0.2]), np.eye(3), np.array([0.4, -0.2, 0.6]))
    ctl = v.PX4Cascade(sc.vehicle, sc.target)
    z0 = ctl.initial_state(start)
    assert set(z0.feedback) == {*INTEGRALS, *FILTERS} and z0.goal == {} and not z0.hybrid
    for k in INTEGRALS:
        np.testing.assert_array_equal(np.asarray(z0.feedback[k]), np.zeros(3), err_msg=k)
    np.testing.assert_array_equal(np.asarray(z0.feedback["velocity_filter"]), start.v)
    np.testing.assert_array_equal(np.asarray(z0.feedback["rate_filter"]), start.w)
    vd, wd = ctl.derivative_estimates(start, z0)
    np.testing.assert_array_equal(np.asarray(vd), 0.0)  # no derivative kick at t = 0
    np.testing.assert_array_equal(np.asarray(wd), 0.0)
    # the unknown start: everything at 0; the flat layout is the four parts of 3 entries, 12 in all,
    # by name in JAX's (sorted) order of a dict
    unknown = ctl.initial_state()
    np.testing.assert_array_equal(np.asarray(unknown.flatten()), np.zeros(12))
    layout = [("rate_filter", (3,), 0), ("rate_integral", (3,), 3), ("velocity_filter", (3,), 6)]
    layout.append(("velocity_integral", (3,), 9))
    assert [(p.name, p.shape, p.offset) for p in ctl.state_layout()] == layout
    assert [(p.name, p.shape, p.offset) for p in z0.layout()] == layout
    # and the simulator does start there
    traj = v.simulate(ctl, start, timing=Timing(t_final=2 * DT, dt=DT), engine="xla")
    np.testing.assert_array_equal(traj.z.feedback["velocity_filter"][0], start.v)
    np.testing.assert_array_equal(traj.z.feedback["rate_filter"][0], start.w)


# ----------------------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def d_on_runs():
    runs = {}
    for name in ("paper-case1", "setpoint-step"):
        sc = v.get_scenario(name)
        runs[name] = v.simulate(v.PX4Cascade(sc.vehicle, sc.target), sc.initial, timing=Timing(t_final=20.0, dt=DT))
    return runs


@pytest.mark.parametrize("name", ["paper-case1", "setpoint-step"])
def test_cascade_with_d_terms_converges(d_on_runs, name):
    traj = d_on_runs[name]
    m = comparison_metrics(traj)
    assert m["final_error_m"] < 0.01 and m["final_attitude_error_deg"] < 0.01, m
    assert m["peak_tilt_deg"] <= 45.0 + 1e-6  # MPC_TILTMAX_AIR
    # the filter states low-pass the measured v and w: e = y - s obeys e' = y' - omega_c e, e(0) = 0,
    # so |e(t)| <= max_{t' <= t} |y'(t')| / omega_c (y' by central differences of the logs)
    ctl = v.PX4Cascade()
    filters = traj.z.feedback
    for y, s, cutoff in (
        (traj.v, filters["velocity_filter"], ctl.velocity_cutoff),
        (traj.w, filters["rate_filter"], ctl.rate_cutoff),
    ):
        y_dot = np.maximum.accumulate(np.abs(central_diff(y, DT)), axis=0)
        assert np.all(np.abs(y - s)[1:-1] <= 1.05 * y_dot / cutoff + 1e-9)


def _rate_step(ctl, tau_m, t_final=1.0, h=1e-4):
    """Roll-rate step 0 -> 1 rad/s of the rate loop alone, the torque through a first-order lag
    (time constant tau_m, the motors), J w' = tau_applied - w x J w. Returns w_x(t)."""
    J = jnp.asarray(ctl.vehicle.inertia)
    rate_sp = jnp.array([1.0, 0.0, 0.0])

    def f(t, y):
        w, i, s, applied = y[0:3], y[3:6], y[6:9], y[9:12]
        st = v.State(jnp.zeros(3), jnp.zeros(3), jnp.eye(3), w)
        _, w_dot = ctl.derivative_estimates(st, _z(filters=jnp.concatenate([jnp.zeros(3), s])))
        tau, i_dot = ctl.rate_control(rate_sp, w, i, w_dot)
        return jnp.concatenate(
            [jnp.linalg.solve(J, applied - jnp.cross(w, J @ w)), i_dot, w_dot, (tau - applied) / tau_m]
        )

    return np.asarray(jax.jit(lambda: _rk4(f, jnp.zeros(12), h, round(t_final / h)))())[:, 0]


def test_rate_d_reduces_the_overshoot_of_a_rate_step():
    """With a 30 ms motor lag the P/PI rate loop (22.5 rad/s bandwidth at MC_ROLLRATE_P = 0.15,
    alpha_max = 150) is underdamped; MC_ROLLRATE_D = 0.003 on the 30 Hz filtered gyro derivative
    roughly halves its overshoot, and both settle at the set point (integral action)."""
    w_d = _rate_step(v.PX4Cascade(), 0.03)
    w_0 = _rate_step(v.PX4Cascade(**D_OFF), 0.03)
    over_d, over_0 = w_d.max() - 1.0, w_0.max() - 1.0
    assert over_0 > 0.1  # the lag makes the loop ring without D
    assert over_d < 0.6 * over_0
    assert abs(w_d[-1] - 1.0) < 0.05 and abs(w_0[-1] - 1.0) < 0.05


def test_d_gain_validation():
    assert v.PX4Cascade(mc_rollrate_d=0.0, mpc_xy_vel_d_acc=0.0).mc_rollrate_d == 0.0
    with pytest.raises(ValueError, match="PX4Cascade mc_pitchrate_d must be a finite number >= 0"):
        v.PX4Cascade(mc_pitchrate_d=-0.001)
    with pytest.raises(ValueError, match="PX4Cascade mpc_z_vel_d_acc"):
        v.PX4Cascade(mpc_z_vel_d_acc=float("nan"))
    with pytest.raises(ValueError, match="PX4Cascade imu_dgyro_cutoff must be a finite number > 0"):
        v.PX4Cascade(imu_dgyro_cutoff=0.0)
    with pytest.raises(ValueError, match="PX4Cascade mpc_veld_lp"):
        v.PX4Cascade(mpc_veld_lp=-5.0)


@pytest.mark.slow
def test_documented_digital_period_bound():
    """The class docstring's forward-Euler bound T_s < 2 / ((1 + alpha_max D) omega_c) = 7.3 ms at the
    defaults: at 200 Hz (5 ms) paper case 1 converges, at 125 Hz (8 ms) the rate filter loop diverges."""
    ctl = v.PX4Cascade()
    bound = 2.0 / ((1.0 + ctl.torque_authority * ctl.mc_rollrate_d) * ctl.rate_cutoff)
    assert 1 / 200 < bound < 1 / 125
    sc = v.get_scenario("paper-case1")
    traj = v.simulate(
        v.PX4Cascade(sc.vehicle, sc.target),
        sc.initial,
        timing=Timing(t_final=20.0, dt=2.5e-3, control="digital", control_rate=200.0),
    )
    assert comparison_metrics(traj)["final_error_m"] < 0.01
    with pytest.raises(v.SimulationDiverged):
        v.simulate(
            v.PX4Cascade(sc.vehicle, sc.target),
            sc.initial,
            timing=Timing(t_final=20.0, dt=4e-3, control="digital", control_rate=125.0),
        )


@given(
    arrays(np.float64, 3, elements=st.floats(-0.5, 0.5, allow_subnormal=False)),
    arrays(np.float64, 3, elements=st.floats(-0.5, 0.5, allow_subnormal=False)),
)
@settings(max_examples=25, deadline=None)
def test_horizontal_anti_windup_is_silent_while_the_thrust_is_not_limited(x, vel):
    """PX4's tracking anti-windup feeds back ``a_sp - a_produced``. The thrust along
    ``normalize(-a_x, -a_y, g)`` with PX4's collective ``m (a_z - g) / b3_z`` produces the horizontal
    acceleration ``T_xy / m = a_xy (g - a_z) / g`` (Td is the force): at the set-point height and
    vertically at rest (``a_z = 0``), with the thrust inside its limits, that is ``a_sp``, so the
    horizontal integrator integrates ``MPC_XY_VEL_I_ACC e_v`` exactly."""
    x, vel = x * [1.0, 1.0, 0.0], vel * [1.0, 1.0, 0.0]
    px4 = v.PX4Cascade(**D_OFF)
    state = v.State(jnp.asarray(x), jnp.asarray(vel), jnp.eye(3), jnp.zeros(3))
    z = px4.initial_state(state)
    out = px4(state, z)
    e_v = px4.mpc_xy_p * (np.asarray(px4.target.position) - x)[:2] - vel[:2]
    assert np.linalg.norm(np.asarray(out.Td)) < px4.thrust_max  # not limited: small errors near hover
    np.testing.assert_allclose(
        np.asarray(out.z_dot.feedback["velocity_integral"][:2]), px4.mpc_xy_vel_i_acc * e_v, rtol=1e-12, atol=1e-15
    )
