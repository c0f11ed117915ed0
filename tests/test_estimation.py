"""The estimators on their own: the complementary filter's Lyapunov function (Mahony, Hamel &
Pflimlin 2008, Thm. 5.1) and its convergence with exact sensors, the Kalman filter's
covariance against the Riccati equation solved by SciPy, and the estimation-error figure."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from _support import rodrigues_np
from vtolpc.estimation import ComplementaryFilter, Observer, PositionKalmanFilter, expm_so3, mahony_lyapunov
from vtolpc.geometry.rotations import geodesic_angle
from vtolpc.model.sensors import Magnetometer, Measurements
from vtolpc.model.vehicle import State
from vtolpc.plots import estimation_errors, plot_estimation_errors
from vtolpc.sim.trajectory import Trajectory

FIELD = np.asarray(Magnetometer().field)
E3 = np.array([0.0, 0.0, 1.0])
T = 1e-3  # the IMU period (s)
W_TRUE = np.array([0.3, -0.2, 0.5])  # the true body rate (rad/s), constant
BIAS = np.array([0.05, -0.08, 0.1])  # the gyro's constant bias (rad/s)


def _exact(R, w):
    """Noise-free readings of a vehicle at attitude ``R`` whose specific force is ``-g R^T e3``."""
    zero = jnp.zeros(3)
    return Measurements(w + BIAS, -9.81 * (R.T @ E3), R.T @ FIELD, zero, False, None, jnp.asarray(FIELD))


@functools.partial(jax.jit, static_argnames="n")
def _run_filter(cf, R0, R_hat0, n):
    """``n`` IMU periods of the filter on the exact readings of ``R(t) = R0 exp(t hat(W_TRUE))``;
    returns the Lyapunov function at every period and the final filter state."""
    step = expm_so3(T * jnp.asarray(W_TRUE))
    z = jnp.zeros(3)
    state0 = cf.init(State(z, z, R_hat0, jnp.asarray(W_TRUE)))

    def body(c, _):
        R, s = c
        V = mahony_lyapunov(s[0], R, cf.bias(s), BIAS, FIELD, cf.k_a, cf.k_m, cf.k_I)
        s = cf.update(s, _exact(R, jnp.asarray(W_TRUE)), T)
        return (R @ step, s), V

    (R, s), V = jax.lax.scan(body, (R0, state0), None, length=n)
    return V, R, s


rotvec = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda v: 1e-3 < np.linalg.norm(v) <= 1.0)


@settings(max_examples=10)
@given(rotvec, st.floats(0.3, 3.0))
def test_complementary_filter_lyapunov_function_decreases_with_exact_sensors(axis, angle):
    """V = sum k_i (1 - v0_i . Rh R^T v0_i) + |b - bh|^2 / (2 k_I) has V' = -k_P |w_mes|^2 <= 0
    (Thm. 5.1); the discrete filter may gain at most the O(T^2) of one period's integration."""
    cf = ComplementaryFilter(k_P=1.0, k_I=0.3, k_a=1.0, k_m=1.0)
    axis = np.asarray(axis) / np.linalg.norm(axis)
    R_hat0 = jnp.asarray(rodrigues_np(angle * axis))
    V, _, _ = _run_filter(cf, jnp.eye(3), R_hat0, 2000)
    V = np.asarray(V)
    assert np.all(np.diff(V) <= 1e-7 * T), np.max(np.diff(V))
    assert V[-1] < V[0]


def test_complementary_filter_converges_from_a_wrong_attitude_with_exact_sensors():
    """From 150 degrees off and a zero bias estimate, the estimate reaches the true attitude and
    the gyro's bias (almost global convergence, Thm. 5.1)."""
    cf = ComplementaryFilter(k_P=5.0, k_I=2.0, k_a=2.0, k_m=2.0)
    R_hat0 = jnp.asarray(rodrigues_np(np.radians(150.0) * np.array([0.6, 0.0, 0.8])))
    V, R, s = _run_filter(cf, jnp.eye(3), R_hat0, 40_000)
    assert float(geodesic_angle(s[0], R)) < 1e-6
    np.testing.assert_allclose(np.asarray(cf.bias(s)), BIAS, atol=1e-6)
    assert float(V[-1]) < 1e-9 * float(V[0])


@functools.partial(jax.jit, static_argnums=(1, 2))
def _kf_steady(kf, m, n):
    """The filter's covariance after ``n`` corrections, each after ``m`` predictions."""
    z = jnp.zeros(3)

    def cycle(state, _):
        state = jax.lax.fori_loop(0, m, lambda i, s: kf.predict(s, z, T), state)
        return kf.correct(state, z), None

    state, _ = jax.lax.scan(cycle, kf.init(State(z, z, jnp.eye(3), z)), None, length=n)
    return kf.covariance(state)


@settings(max_examples=8)
@given(st.integers(1, 4), st.floats(0.05, 5.0), st.floats(1e-4, 0.1), st.one_of(st.none(), st.floats(0.01, 1.0)))
def test_kalman_covariance_is_the_riccati_solution(m, accel_std, position_std, walk):
    """With a reading every ``m`` IMU periods the posterior covariance converges to that of the
    discrete algebraic Riccati equation of the ``m``-period system ``(F^m, sum F^i Q F^iT, H)``
    (scipy.linalg.solve_discrete_are gives the prior one); with the input's error ``beta`` as a
    third state (``accel_error_walk``), of the three-state system."""
    kf = PositionKalmanFilter(accel_std=accel_std, position_std=position_std, accel_error_walk=walk)
    h = T * T / 2.0
    F = np.array([[1.0, T, h], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    G = np.array([[h], [T], [0.0]])
    Q = accel_std**2 * (G @ G.T) + np.diag([0.0, 0.0, (walk or 0.0) ** 2 * T])
    n = 2 if walk is None else 3
    F, Q = F[:n, :n], Q[:n, :n]
    Fm = np.linalg.matrix_power(F, m)
    Qm = sum(np.linalg.matrix_power(F, i) @ Q @ np.linalg.matrix_power(F, i).T for i in range(m))
    H = np.eye(1, n)
    r = np.array([[position_std**2]])
    prior = scipy.linalg.solve_discrete_are(Fm.T, H.T, Qm, r)
    K = prior @ H.T / (H @ prior @ H.T + r)
    posterior = (np.eye(n) - K @ H) @ prior
    P = np.asarray(_kf_steady(kf, m, 40_000 if walk is not None else 20_000))
    np.testing.assert_allclose(P, posterior, rtol=1e-5, atol=1e-14)


def test_kalman_latency_buffer_corrects_against_the_estimate_taken_with_the_reading():
    """A reading of latency ``m`` samples is compared with the estimate kept from ``m`` samples
    ago; the correction also moves the kept estimates (a reading corrects an error once)."""
    kf = PositionKalmanFilter(latency=2)
    z = jnp.zeros(3)
    state = kf.init(State(z, z, jnp.eye(3), z))
    x, v, P, buf, beta = state
    state = (x + 1.0, v, P, buf.at[0].set(jnp.full(3, 0.5)), beta)
    x1, _, P1, buf1, _ = kf.correct(state, jnp.zeros(3))
    k0 = float(P[0, 0] / (P[0, 0] + kf.position_std**2))
    np.testing.assert_allclose(np.asarray(x1), 1.0 - k0 * 0.5)  # innovation 0 - 0.5, not 0 - 1
    np.testing.assert_allclose(np.asarray(buf1[0]), -k0 * 0.5)  # the old buf[1] (0) moved by the correction
    np.testing.assert_allclose(np.asarray(buf1[1]), np.asarray(x1))


def _accelerating(tilt_deg, R_hat0, km, walk, n):
    """``n`` IMU periods of the cascade on the exact readings of a vehicle tilted by ``tilt_deg``
    about x, its thrust ``g / cos(tilt)`` accelerating it sideways at ``g tan(tilt)`` from rest
    (positions every 10 periods); returns the final attitude estimate and the true attitude."""
    phi = np.radians(tilt_deg)
    R = jnp.asarray(Rotation.from_rotvec([phi, 0.0, 0.0]).as_matrix())
    g = 9.81
    accel = jnp.array([0.0, 0.0, -g / np.cos(phi)])  # body frame: the thrust only (no drag)
    a_inertial = R @ accel + g * jnp.asarray(E3)
    field = jnp.asarray(FIELD)
    cf = ComplementaryFilter(k_P=1.0, k_I=0.0, k_a=1.0, k_m=km)
    obs = Observer(cf, PositionKalmanFilter(accel_std=0.5, position_std=1e-3, accel_error_walk=walk))
    z = jnp.zeros(3)

    @jax.jit
    def go(R_hat0):
        def body(s, k):
            t = k * T
            m = Measurements(z, accel, R.T @ field, 0.5 * a_inertial * t * t, k % 10 == 0, None, field)
            return obs.update(s, m, T), None

        s, _ = jax.lax.scan(body, obs.init(State(z, z, R_hat0, z)), jnp.arange(1, n + 1))
        return s[0][0]

    return go(R_hat0), R


@pytest.mark.parametrize("tilt", [10.0, 25.0])
def test_position_aided_reference_reads_the_tilt_of_an_accelerating_vehicle(tilt):
    """Without drag the accelerometer reads the thrust axis whatever the tilt: the gravity
    reference ``e3`` holds the estimate off the truth of a vehicle accelerating sideways, while the
    position-aided reference (``beta`` from the Kalman filter) brings it to the truth."""
    start = jnp.asarray(Rotation.from_rotvec([0.0, np.radians(5.0), 0.0]).as_matrix())
    R_grav, R = _accelerating(tilt, start, 1e-6, None, 20_000)
    R_aided, _ = _accelerating(tilt, start, 1e-6, 0.1, 20_000)

    def axis_error(R_hat):  # the thrust axes' angle (deg); the heading is unobservable without a magnetometer
        return np.degrees(np.arccos(np.clip(float(jnp.dot(R_hat[:, 2], R[:, 2])), -1.0, 1.0)))

    # with a negligible magnetometer the gravity reference makes the estimate level: its error is the tilt
    assert abs(axis_error(R_grav) - tilt) < 0.1
    assert axis_error(R_aided) < 0.01


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: ComplementaryFilter(k_P=-1.0), "k_P must be a finite number > 0"),
        (lambda: ComplementaryFilter(k_I=-0.1), "k_I must be a finite number >= 0"),
        (lambda: ComplementaryFilter(boost=0.5), "boost must be >= 1"),
        (lambda: PositionKalmanFilter(P0=[[1.0, 2.0], [2.0, 1.0]]), "P0 must be positive definite"),
        (lambda: PositionKalmanFilter(P0=[[1.0, 0.1], [0.0, 1.0]]), "P0 must be symmetric"),
        (lambda: PositionKalmanFilter(position_std=0.0), "position_std must be a finite number > 0"),
        (lambda: PositionKalmanFilter(latency=-1), "latency must be an integer >= 0"),
        (lambda: PositionKalmanFilter(accel_error_walk=-0.1), "accel_error_walk must be a finite number >= 0"),
        (lambda: PositionKalmanFilter(P0=[1.0, 1.0], accel_error_walk=0.1), "P0 must be a finite 3x3 matrix"),
    ],
)
def test_estimator_gains_are_validated(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_estimation_errors_figure_reads_the_estimates(tmp_path):
    """The figure's errors are those of the diagnostics, the attitude one checked against
    SciPy's rotation magnitude of ``Rh^T R``."""
    rng = np.random.default_rng(0)
    n = 50
    R = Rotation.random(n, random_state=1).as_matrix()
    R_hat = Rotation.random(n, random_state=2).as_matrix()
    x, x_hat = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    b, b_hat = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    z = np.zeros((n, 3))
    diag = dict(estimate_R=R_hat, estimate_x=x_hat, gyro_bias=b, gyro_bias_estimate=b_hat)
    traj = Trajectory(np.arange(n) * 0.1, x, z, R, z, z, np.ones(n), z, diag)
    e = estimation_errors(traj)
    expected = np.degrees((Rotation.from_matrix(R_hat).inv() * Rotation.from_matrix(R)).magnitude())
    np.testing.assert_allclose(e["attitude_deg"], expected, atol=1e-8)
    np.testing.assert_allclose(e["position_m"], np.linalg.norm(x_hat - x, axis=1))
    np.testing.assert_allclose(e["bias_rad_s"], np.linalg.norm(b_hat - b, axis=1))
    out = plot_estimation_errors({"run": traj}, tmp_path / "est.png")
    assert out.stat().st_size > 0
    with pytest.raises(ValueError, match="unsupported figure format"):
        plot_estimation_errors({"run": traj}, tmp_path / "est.jpg")


def test_sensor_noise_is_white_with_the_documented_spread():
    """The four sensors' noise over 4,000 IMU samples at rest (every sensor at the IMU rate, the
    gyro bias walking): each of the 15 channels (gyro, accelerometer, magnetometer, position, bias
    walk) has zero mean and the documented spread (density over ``sqrt(T)``, or the per-sample
    level), is bounded by that of a uniform of its variance, and is uncorrelated with every other
    channel and with its own previous sample (each within five standard errors). A word used
    twice, or a counter shared by two samples, gives a correlation of one."""
    from vtolpc.model.sensors import Accelerometer, Gyroscope, PositionSensor, Sensors

    n, dt = 4000, 1e-3
    sens = Sensors(
        Gyroscope(noise_density=2e-3, bias_walk=1e-2),
        Accelerometer(noise_density=3e-3),
        Magnetometer(noise=0.02, rate=1000.0),
        PositionSensor(noise=1e-3, rate=1000.0),
    )
    periods = sens.periods(dt, 10.0)
    truth = State(jnp.zeros(3), jnp.zeros(3), jnp.eye(3), jnp.zeros(3))
    f = jnp.array([0.0, 0.0, -9.81])
    key = jax.random.PRNGKey(11)
    state0 = sens.start(truth, periods)

    @jax.jit
    def noise(k):
        state, m = sens.read(state0, k, truth, f, dt, key, periods)
        walk = state[0]
        root = np.sqrt(dt)
        return jnp.concatenate(
            [
                m.gyro * (root / 2e-3),
                (m.accel - f) * (root / 3e-3),
                (m.mag - FIELD) / 0.02,
                m.position / 1e-3,
                walk / (1e-2 * root),  # one step of the walk from zero: its own increment
            ]
        )

    z = np.array(jax.vmap(noise)(jnp.arange(1, n + 1)))
    # the gyro reading holds the walk too: take it out, then every channel is a unit uniform
    z[:, 0:3] -= z[:, 12:15] * (1e-2 * dt / 2e-3)
    se = 1.0 / np.sqrt(n)
    assert np.all(np.abs(z) <= np.sqrt(3.0) * (1 + 1e-9))
    np.testing.assert_array_less(np.abs(z.mean(axis=0)), 5 * se)
    np.testing.assert_array_less(np.abs(z.var(axis=0) - 1.0), 5 * np.sqrt(0.8) * se)  # Var(z^2) = 4/5
    corr = np.corrcoef(z.T)
    np.testing.assert_array_less(np.abs(corr - np.eye(15)), 5 * se)
    lag = np.array([np.corrcoef(z[1:, j], z[:-1, j])[0, 1] for j in range(15)])
    np.testing.assert_array_less(np.abs(lag), 5 * se)
