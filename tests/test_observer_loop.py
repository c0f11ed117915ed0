"""The estimator in the closed loop: the pass-through one changes nothing, the loop with sensors
and filters runs on both engines with the same result, and bad sensor settings are refused."""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import vtolpc
import vtolpc.engines.native as _native
from vtolpc import simulate
from vtolpc.estimation import ComplementaryFilter, Observer, PassThrough, PositionKalmanFilter
from vtolpc.model.disturbances import MeasurementNoise, RandomDisturbance
from vtolpc.model.sensors import Accelerometer, Gyroscope, Magnetometer, PositionSensor, Sensors
from vtolpc.model.vehicle import State
from vtolpc.scenarios.toml_file import ScenarioFileError, parse_scenario_toml, scenario_toml
from vtolpc.sim.batch import BatchStart, batch_summaries
from vtolpc.sim.divergence import DivergenceBounds
from vtolpc.sim.loop import LoopParams, LoopShape, closed_loop
from vtolpc.sim.recorders import Log, Tolerance
from vtolpc.sim.spec import Perturbations, Timing

SENSORS = Sensors(
    Gyroscope(7e-3, bias=[0.1, 0.1, 0.1], bias_walk=1e-3),
    Accelerometer(0.09),
    Magnetometer(noise=0.05, rate=500.0),
    PositionSensor.mocap(rate=100.0, latency=0.02),
    imu_rate=1000.0,
)
OBSERVER = Observer(
    ComplementaryFilter(0.4, 0.04, 1.0, 4.0, boost=5.0, boost_time=8.0), PositionKalmanFilter(3.0, latency=2)
)
# the position-aided reference: the Kalman filter's third state feeds the attitude filter
AIDED = Observer(OBSERVER.attitude, PositionKalmanFilter(3.0, latency=2, accel_error_walk=0.5))


@pytest.fixture(scope="module")
def case1(scenario1, controller1):
    return scenario1, controller1


@pytest.mark.slow
def test_pass_through_estimator_adds_no_operation(case1):
    """With the pass-through estimator ``simulate`` traces the very loop it traces without one
    (measurement noise on): the same operations, so the same trajectory bit for bit."""
    sc, ctl = case1
    noise = MeasurementNoise(attitude_bound=0.1, gyro_bound=0.2, rate=1000.0)
    timing = Timing(0.2, 1e-3, "digital", 1000.0)
    resolved = Perturbations(measurement=noise, sensors=SENSORS, estimator=PassThrough())
    # the pass-through estimator is none, and sensors nothing reads are dropped
    assert resolved.estimator is None and resolved.sensors is None and resolved.measurement is noise
    assert resolved.check(timing) is None

    def jaxpr(perturbations):
        params = LoopParams.of(ctl, ctl.vehicle, 1e-3, DivergenceBounds().as_tuple(), perturbations)
        shape = LoopShape.of(timing, perturbations)
        assert shape.sensor_periods is None
        program = closed_loop(params, Log(), shape)
        carry = program.init(State(*sc.initial), ctl.initial_state(sc.initial), (), jax.random.PRNGKey(0))
        return str(jax.make_jaxpr(program.body)(carry))

    assert jaxpr(resolved) == jaxpr(Perturbations(measurement=noise))


@pytest.mark.slow
@pytest.mark.skipif(not _native.native_available()[0], reason="no working C++ compiler")
@pytest.mark.parametrize("observer", [OBSERVER, AIDED], ids=["gravity-reference", "position-aided"])
def test_observer_loop_runs_natively_and_equals_xla(case1, observer):
    """The sensors' random streams, the latency buffers and both filters on the native engine."""
    sc, ctl = case1
    perturbations = Perturbations(disturbance=RandomDisturbance(0.5, 0.5), sensors=SENSORS, estimator=observer)
    kw = dict(timing=Timing(t_final=0.3), perturbations=perturbations, seed=1)
    xla = simulate(ctl, sc.initial, engine="xla", **kw)
    native = simulate(ctl, sc.initial, engine="native", **kw)
    assert native.meta["engine"] == "native"
    for name in ("x", "R", "u"):
        np.testing.assert_allclose(getattr(native, name), getattr(xla, name), rtol=0, atol=1e-12)
    for name in ("estimate_R", "estimate_x", "gyro_bias_estimate", "gyro_bias"):
        np.testing.assert_allclose(native.diagnostics[name], xla.diagnostics[name], rtol=0, atol=1e-12)
    # the estimate is not the truth, and the true bias walks
    assert np.max(np.abs(xla.diagnostics["estimate_R"] - xla.R)) > 0
    assert np.ptp(xla.diagnostics["gyro_bias"][:, 0]) > 0


def test_batch_summaries_report_the_final_estimate_against_the_truth(case1):
    """``estimate_error`` and ``estimate_cos`` of the batch are the final ``|xh - x|`` and
    ``(tr(Rh^T R) - 1) / 2`` of the same runs logged by ``simulate``, from a wrong initial estimate."""
    sc, ctl = case1
    s0 = State(*sc.initial)
    tilted = np.asarray(Rotation.from_rotvec([0.0, 2.0, 0.0]).as_matrix()) @ np.asarray(s0.R)
    est0 = State(np.asarray(s0.x) + 0.3, np.asarray(s0.v), tilted, np.asarray(s0.w))
    timing = Timing(0.1, 1e-3, "digital", 1000.0)
    two = State(*(np.stack([np.asarray(a)] * 2) for a in s0))
    start = BatchStart(two, estimate0=State(*(np.stack([np.asarray(a)] * 2) for a in est0)), seeds=np.array([0, 3]))
    out, _ = batch_summaries(
        ctl,
        ctl.vehicle,
        start,
        timing,
        Perturbations(sensors=SENSORS, estimator=AIDED),
        tolerance=Tolerance(eps_x=0.1, eps_R_deg=5.0),
        engine="xla",
    )
    for i, seed in enumerate((0, 3)):
        traj = simulate(
            ctl,
            sc.initial,
            timing=Timing(t_final=0.1),
            perturbations=Perturbations(sensors=SENSORS, estimator=AIDED),
            estimate0=est0,
            seed=seed,
        )
        d = traj.diagnostics
        np.testing.assert_allclose(
            out["estimate_error"][i], np.linalg.norm(d["estimate_x"][-1] - traj.x[-1]), rtol=1e-9
        )
        cos = (np.trace(d["estimate_R"][-1].T @ traj.R[-1]) - 1.0) / 2.0
        np.testing.assert_allclose(out["estimate_cos"][i], cos, rtol=1e-9)
    assert np.all(out["estimate_cos"] < np.cos(np.radians(5.0)))  # 0.1 s from 115 degrees off: not there yet


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(sensors=Sensors(imu_rate=300.0)), "imu_rate period .* whole number of plant steps"),
        (dict(sensors=Sensors(position=PositionSensor(rate=300.0))), "PositionSensor rate period .* IMU periods"),
        (dict(sensors=Sensors(position=PositionSensor(rate=10.0, latency=0.3))), "latency = 0.3 s must be shorter"),
        (dict(sensors=None), "estimator needs sensors"),
        (dict(measurement=MeasurementNoise(gyro_bound=0.1)), "measurement noise and an estimator exclude"),
        (dict(estimate0=State(np.zeros(3), np.zeros(3), np.ones((3, 3)), np.zeros(3))), "estimate0"),
    ],
)
def test_bad_observer_settings_are_refused(case1, kw, match):
    sc, ctl = case1
    kw = dict(sensors=SENSORS, estimator=OBSERVER) | kw
    estimate0 = kw.pop("estimate0", None)
    with pytest.raises(ValueError, match=match):
        simulate(ctl, sc.initial, Timing(t_final=0.2), Perturbations(**kw), estimate0=estimate0)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Gyroscope(noise_density=-1e-3), "Gyroscope noise_density must be a finite number >= 0"),
        (lambda: Accelerometer(noise_density=-1.0), "Accelerometer noise_density must be"),
        (lambda: Gyroscope(bias_walk=-1.0), "bias_walk must be"),
        (lambda: Magnetometer(field=[0.0, 0.0, 2.0]), "parallel to gravity .* heading is unobservable"),
        (lambda: PositionSensor(rate=100.0, latency=0.015), "latency = 0.015 s must be a whole number"),
        (lambda: PositionSensor(rate=0.0), "rate must be a finite rate in Hz > 0"),
    ],
)
def test_bad_sensors_are_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_sensor_model_reads_what_it_says():
    """Noise-free sensors: the gyro reads ``w + b``, the accelerometer the specific force, the
    magnetometer ``R^T m0``, the position sensor ``x`` of ``latency`` samples ago."""
    s = Sensors(
        Gyroscope(0.0, bias=[0.1, 0.2, 0.3]),
        Accelerometer(0.0),
        Magnetometer(noise=0.0),
        PositionSensor(0.0, latency=0.02),
    )
    periods = s.periods(1e-3, 1.0)
    assert periods == (1, 10, 10, 2)
    R = np.eye(3)
    x0 = np.array([1.0, 2.0, 3.0])
    state = s.start(State(x0, np.zeros(3), R, np.zeros(3)), periods)
    key = jax.random.PRNGKey(0)
    read = jax.jit(lambda st, k, truth, f, key: s.read(st, k, truth, f, 1e-3, key, periods))
    for j, k in enumerate((10, 20, 30)):
        truth = State(x0 + k, np.zeros(3), R, np.array([1.0, 0.0, 0.0]))
        state, m = read(state, k, truth, np.array([0.0, 0.0, -9.81]), key)
        np.testing.assert_allclose(np.asarray(m.gyro), [1.1, 0.2, 0.3])
        np.testing.assert_allclose(np.asarray(m.accel), [0.0, 0.0, -9.81])
        np.testing.assert_allclose(np.asarray(m.mag), np.asarray(s.mag.field))
        np.testing.assert_allclose(np.asarray(m.position), x0 + (10 * (j - 1) if j >= 2 else 0))


@pytest.mark.parametrize(
    "table, match",
    [
        ("[sensors.gyro]\nnoise_density = -0.1\n", r"sensors\.gyro\.noise_density"),
        ("[sensors.mag]\nfield = [0.0, 0.0, 1.0]\n", "field 'sensors.mag': .*heading is unobservable"),
        (
            "[estimator.position]\nP0 = [[1.0, 2.0], [2.0, 1.0]]\n",
            "field 'estimator.position': .*P0 must be positive definite",
        ),
        ("[estimator.position]\naccel_error_walk = -0.5\n", r"estimator\.position\.accel_error_walk"),
        (
            "[estimator.position]\naccel_error_walk = 0.5\nP0 = [[1.0, 0.0], [0.0, 1.0]]\n",
            "field 'estimator.position': .*P0 must be a finite 3x3 matrix",
        ),
    ],
)
def test_observer_scenario_file_errors_name_the_field(table, match):
    text = scenario_toml("paper-case1-observer")
    head, _, _ = text.partition("[sensors]")
    good = "[sensors]\n[estimator]\n"
    with pytest.raises(ScenarioFileError, match=match):
        parse_scenario_toml(head + good + table)


def test_position_aided_estimator_survives_a_scenario_file():
    """The Kalman filter's ``accel_error_walk`` and its 3x3 ``P0`` are written and read back."""
    base = vtolpc.get_scenario("observer-mocap")
    aided = Observer(
        base.perturbations.estimator.attitude,
        PositionKalmanFilter(2.0, 5e-4, P0=[1.0, 2.0, 3.0], accel_error_walk=0.25),
    )
    sc = parse_scenario_toml(scenario_toml(base.replace(perturbations=base.perturbations.replace(estimator=aided))))
    kf = sc.perturbations.estimator.position
    assert float(kf.accel_error_walk) == 0.25
    np.testing.assert_array_equal(np.asarray(kf.P0), np.diag([1.0, 2.0, 3.0]))


def test_the_controller_flies_on_the_estimate(case1):
    """The first command is the controller's at the estimator's initial estimate, not at the true
    state: the controller sees only the estimates (the thrust ``u = |Td|`` reads the position and
    velocity, here 0.37 m and 0.2 m/s off)."""
    sc, ctl = case1
    s0 = State(*sc.initial)
    est0 = State(
        np.asarray(s0.x) + np.array([0.3, -0.2, 0.1]), np.asarray(s0.v) + 0.2, np.asarray(s0.R), np.asarray(s0.w)
    )
    traj = simulate(
        ctl,
        sc.initial,
        timing=Timing(t_final=0.05),
        perturbations=Perturbations(sensors=SENSORS, estimator=OBSERVER),
        estimate0=est0,
    )
    on_estimate = float(ctl(est0, ctl.initial_state(est0)).thrust)
    on_truth = float(ctl(s0, ctl.initial_state(s0)).thrust)
    assert abs(on_estimate - on_truth) > 0.1
    np.testing.assert_allclose(float(np.asarray(traj.u)[0]), on_estimate, rtol=1e-12)


def test_the_estimate_moves_only_at_the_imu_samples(case1):
    """With the IMU at half the plant rate (1 kHz, ``dt = 0.5 ms``) the estimator updates at every
    second plant step and holds its estimate in between."""
    sc, ctl = case1
    traj = simulate(
        ctl,
        sc.initial,
        timing=Timing(t_final=0.04, dt=5e-4),
        perturbations=Perturbations(sensors=SENSORS, estimator=OBSERVER),
    )
    moved = np.any(np.diff(np.asarray(traj.diagnostics["estimate_x"]), axis=0) != 0, axis=1)
    assert moved[1::2].any() and not moved[0::2].any() or moved[0::2].any() and not moved[1::2].any()


class _SensorProbe(vtolpc.estimation.AbstractEstimator):
    """The true state with one field replaced by one sensor's last reading (a probe of what the
    loop hands the estimator): ``field`` of the state, ``reading`` of the measurements."""

    field: str = eqx.field(static=True)
    reading: str = eqx.field(static=True)

    def init(self, initial: State):
        return initial

    def update(self, state, measurements, dt):
        return measurements.truth._replace(**{self.field: getattr(measurements, self.reading)})

    def estimate(self, state) -> State:
        return state


def test_the_accelerometer_reads_the_thrust_and_the_disturbance_force(case1):
    """With a constant inertial force ``F`` the noise-free accelerometer reads the specific force
    ``(-u e3 + R^T F) / m`` at each sample: the thrust held over the step that just ended, the
    attitude reached (not ``-u e3 / m`` alone)."""
    sc, ctl = case1
    F = np.array([3.0, -2.0, 1.0])
    quiet = Sensors(Gyroscope(0.0), Accelerometer(0.0), Magnetometer(noise=0.0), PositionSensor(0.0), imu_rate=1000.0)
    traj = simulate(
        ctl,
        sc.initial,
        timing=Timing(t_final=0.01),
        perturbations=Perturbations(
            disturbance=vtolpc.ConstantDisturbance(force=F), sensors=quiet, estimator=_SensorProbe("x", "accel")
        ),
    )
    read = np.asarray(traj.diagnostics["estimate_x"])[1:]
    u, R, m = np.asarray(traj.u)[:-1], np.asarray(traj.R)[1:], float(ctl.vehicle.mass)
    want = (-u[:, None] * np.array([0.0, 0.0, 1.0]) + np.einsum("kji,j->ki", R, F)) / m
    np.testing.assert_allclose(read, want, rtol=1e-12, atol=1e-12)
    assert np.abs(want - (-u[:, None] * np.array([0.0, 0.0, 1.0]) / m)).min() > 0.1


@pytest.mark.parametrize("seed", [0, 7])
def test_the_sensors_draw_from_the_documented_stream(case1, seed):
    """The sensors' noise comes from ``fold_in(PRNGKey(seed), 2)`` (the disturbance's is stream 0
    and the measurement noise's 1): the first gyro reading of a run is the sensor model's reading
    of the state after the first step with that key, and not with another stream's."""
    sc, ctl = case1
    noisy = Sensors(Gyroscope(7e-3), Accelerometer(0.0), Magnetometer(noise=0.0), PositionSensor(0.0), imu_rate=1000.0)
    dt = 1e-3
    traj = simulate(
        ctl,
        sc.initial,
        timing=Timing(t_final=0.005, dt=dt),
        perturbations=Perturbations(sensors=noisy, estimator=_SensorProbe("w", "gyro")),
        seed=seed,
    )
    periods = noisy.periods(dt, 0.005)
    s0 = State(*sc.initial)
    truth = State(*(np.asarray(a)[1] for a in (traj.x, traj.v, traj.R, traj.w)))
    force = np.array([0.0, 0.0, -float(np.asarray(traj.u)[0])]) / float(ctl.vehicle.mass)

    def gyro(stream):
        key = jax.random.fold_in(jax.random.PRNGKey(seed), stream)
        return np.asarray(noisy.read(noisy.start(s0, periods), 1, truth, force, dt, key, periods)[1].gyro)

    read = np.asarray(traj.diagnostics["estimate_w"])[1]
    np.testing.assert_allclose(read, gyro(2), rtol=1e-12, atol=1e-15)
    assert all(np.abs(read - gyro(s)).max() > 1e-5 for s in (0, 1, 3))
