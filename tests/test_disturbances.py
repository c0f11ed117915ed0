"""Disturbances, measurement noise, digital delay, seeds.

Distribution checks use many samples drawn by the same pure functions the simulator calls.
Closed-loop runs share a few compiled simulators (module-scoped fixtures, 750 steps, as in
test_simulate.py); the paper's disturbed case over several seeds is marked slow.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import vtolpc as v
from vtolpc.model.disturbances import sample_index, uniform_ball, uniform_box
from vtolpc.sim.spec import Perturbations, SpecError, Timing

T_SHORT = 0.75  # 750 steps of 1 ms: shares the compiled plain simulator with test_simulate.py
N_SAMPLES = 20000


def _draw(fn, n=N_SAMPLES):
    return np.asarray(jax.jit(jax.vmap(fn))(jnp.arange(n)))


# ----------------------------------------------------------------------------- distributions
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_uniform_ball_bound_and_moments(dtype):
    key = jax.random.PRNGKey(3)
    p = _draw(lambda i: uniform_ball(jax.random.fold_in(key, i), np.asarray(0.5, dtype)))
    assert p.dtype == dtype
    r = np.linalg.norm(p.astype(np.float64), axis=1)
    assert r.max() <= 0.5 * (1 + 4 * np.finfo(dtype).eps)
    # uniform in the ball: mean 0, per-component variance R^2/5, P(|p| <= R/2) = 1/8
    se = np.sqrt(0.05 / N_SAMPLES)
    assert np.all(np.abs(p.mean(axis=0)) < 5 * se)
    np.testing.assert_allclose(p.var(axis=0), 0.25 / 5, rtol=0.05)
    assert abs(np.mean(r <= 0.25) - 1 / 8) < 0.01


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_uniform_box_bound_and_moments(dtype):
    key = jax.random.PRNGKey(4)
    half = jnp.array([0.5, 0.2, 1.0], dtype)
    p = _draw(lambda i: uniform_box(jax.random.fold_in(key, i), half))
    assert p.dtype == dtype and np.all(np.abs(p) <= np.asarray(half))
    np.testing.assert_allclose(p.var(axis=0), np.asarray(half) ** 2 / 3, rtol=0.05)
    assert np.all(np.abs(p.mean(axis=0)) < 5 * np.asarray(half) / np.sqrt(3 * N_SAMPLES))


def _random_bit_widths(jaxpr) -> set:
    """The ``bit_width`` of every ``random_bits`` in ``jaxpr`` and the jaxprs nested in it."""
    widths = set()
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "random_bits":
            widths.add(eqn.params["bit_width"])
        for sub in eqn.params.values():
            inner = getattr(sub, "jaxpr", sub)
            if hasattr(inner, "eqns"):
                widths |= _random_bit_widths(inner)
    return widths


@pytest.mark.parametrize("draw", [uniform_ball, uniform_box])
@pytest.mark.parametrize("dtype, width", [(np.float64, 64), (np.float32, 32)])
def test_a_sample_is_drawn_in_its_bounds_dtype(draw, dtype, width):
    """A float32 bound (a float32 run's modules) draws from 32-bit random words, a float64 bound
    from 64-bit ones: a float32 loop holds no 64-bit value, so it fits the native engine's lanes."""
    bound = np.full(3, 0.5, dtype)
    jaxpr = jax.make_jaxpr(draw)(jax.random.PRNGKey(0), bound).jaxpr
    assert _random_bit_widths(jaxpr) == {width}


def test_measurement_noise_within_bounds_and_uniform():
    m = v.MeasurementNoise(
        attitude_bound=[0.5, 0.3, 0.1],
        gyro_bound=0.5,
        gyro_bias=[0.1, 0.1, 0.1],
        position_bound=0.2,
        velocity_bound=0.3,
    )
    key = jax.random.PRNGKey(0)
    nx, nv, rpy, nw = (np.asarray(a) for a in jax.jit(jax.vmap(lambda i: m.sample(i, key)))(jnp.arange(N_SAMPLES)))
    assert np.all(np.abs(rpy) <= [0.5, 0.3, 0.1])
    np.testing.assert_allclose(rpy.var(axis=0), np.array([0.5, 0.3, 0.1]) ** 2 / 3, rtol=0.05)
    assert np.linalg.norm(nw, axis=1).max() <= 0.5 + 1e-12
    np.testing.assert_allclose(nw.var(axis=0), 0.25 / 5, rtol=0.05)
    assert np.linalg.norm(nx, axis=1).max() <= 0.2 + 1e-12 and np.linalg.norm(nv, axis=1).max() <= 0.3 + 1e-12
    # independent streams: the sources are uncorrelated
    assert abs(np.corrcoef(rpy[:, 0], nw[:, 0])[0, 1]) < 0.05


def test_measured_attitude_is_the_rpy_perturbation():
    m = v.MeasurementNoise(attitude_bound=0.5, gyro_bias=[0.1, -0.2, 0.3])
    R = np.asarray(v.rotation_from_rpy(0.3, -0.2, 1.0))
    state = v.State(jnp.ones(3), jnp.zeros(3), jnp.asarray(R), jnp.array([0.5, 0.0, 0.0]))
    noise = m.sample(7, jax.random.PRNGKey(1))
    meas = m.apply(state, noise)
    rpy = np.asarray(noise[2])
    np.testing.assert_allclose(meas.R, R @ np.asarray(v.rotation_from_rpy(*rpy)), atol=1e-14)
    assert v.is_rotation(np.asarray(meas.R))
    np.testing.assert_allclose(meas.w, [0.5, 0.0, 0.0] + np.asarray(noise[3]) + [0.1, -0.2, 0.3], atol=1e-15)
    # each angle of the perturbation is within its bound (the yaw-pitch-roll of R^T R_meas)
    np.testing.assert_allclose(np.asarray(v.rpy_from_rotation(R.T @ np.asarray(meas.R))), rpy, atol=1e-12)


def test_random_disturbance_is_piecewise_constant_and_deterministic():
    d = v.RandomDisturbance(0.5, 0.5, rate=100.0)
    key = jax.random.PRNGKey(5)
    hold = jax.jit(lambda t, k: d.hold(t, k))
    a = hold(0.010, key)  # sample 1 holds on [0.01, 0.02)
    for t in (0.0105, 0.015, 0.0199, 0.01 - 1e-12):  # a rounding of k dt below 0.01 counts as 0.01
        np.testing.assert_array_equal(hold(t, key)[0], a[0])
    assert not np.array_equal(hold(0.02, key)[0], a[0])
    np.testing.assert_array_equal(hold(0.010, key)[1], a[1])
    assert not np.array_equal(a[0], a[1])  # force and torque are independent streams
    assert not np.array_equal(hold(0.010, jax.random.PRNGKey(6))[0], a[0])
    assert int(sample_index(0.003 * 1000 / 1000, 1000.0)) == 3
    assert all(int(sample_index(k * 1e-3, 1000.0)) == k for k in range(0, 30001, 997))


def test_deterministic_disturbances():
    s = v.State(jnp.zeros(3), jnp.zeros(3), jnp.eye(3), jnp.zeros(3))
    c = v.ConstantDisturbance([1.0, 0.0, 0.0], [0.0, 0.5, 0.0])
    np.testing.assert_array_equal(c(0.3, s, c.hold(0.3, None))[0], [1.0, 0.0, 0.0])
    st = v.StepDisturbance(1.0, force=[0.0, 0.0, -2.0])
    assert np.all(np.asarray(st(0.9, s, st.hold(0.9, None))[0]) == 0)
    np.testing.assert_array_equal(st(1.0, s, st.hold(1.0, None))[0], [0.0, 0.0, -2.0])
    g = v.SinusoidalGust(2.0, 0.5, phase=0.25, direction=[0.0, 3.0, 0.0])
    f, m = g(0.7, s, ())
    np.testing.assert_allclose(f, [0.0, 2.0 * np.sin(2 * np.pi * 0.5 * 0.7 + 0.25), 0.0], atol=1e-15)
    assert np.all(np.asarray(m) == 0)
    fn = v.FunctionDisturbance(lambda t, st_: (-0.1 * st_.v, jnp.zeros(3)))
    s2 = s._replace(v=jnp.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(fn(0.0, s2, ())[0], [-0.1, -0.2, -0.3])
    total = v.Sum(c, st, g, fn)
    key = jax.random.PRNGKey(0)
    F, M = total(1.2, s2, total.hold(1.2, key))
    parts = [d(1.2, s2, d.hold(1.2, key)) for d in (c, st, g, fn)]
    np.testing.assert_allclose(F, sum(p[0] for p in parts), atol=1e-15)
    np.testing.assert_allclose(M, sum(p[1] for p in parts), atol=1e-15)


def test_sum_gives_each_term_its_own_stream():
    r = v.RandomDisturbance(0.5, 0.5)
    total = v.Sum(r, r)
    key = jax.random.PRNGKey(2)
    h = total.hold(0.004, key)
    assert not np.array_equal(h[0][0], h[1][0])
    np.testing.assert_array_equal(h[0][0], r.hold(0.004, jax.random.fold_in(key, 0))[0])


@pytest.mark.parametrize(
    "build, field",
    [
        (lambda: v.RandomDisturbance(force_bound=-0.1), "force_bound"),
        (lambda: v.RandomDisturbance(rate=0.0), "rate"),
        (lambda: v.RandomDisturbance(shape="cube"), "shape"),
        (lambda: v.MeasurementNoise(gyro_bound=-1.0), "gyro_bound"),
        (lambda: v.MeasurementNoise(attitude_bound=4.0), "attitude_bound"),
        (lambda: v.MeasurementNoise(gyro_bias=[0.1, 0.1]), "gyro_bias"),
        (lambda: v.StepDisturbance(-1.0), "time"),
        (lambda: v.SinusoidalGust(1.0, 1.0, direction=[0.0, 0.0, 0.0]), "direction"),
        (lambda: v.ConstantDisturbance(force=[np.nan, 0.0, 0.0]), "force"),
    ],
)
def test_bad_parameters_name_the_field(build, field):
    with pytest.raises(ValueError, match=field):
        build()


# ----------------------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def case1():
    sc = v.get_scenario("paper-case1")
    return sc, sc.build_controller()


@pytest.fixture(scope="module")
def plain(case1):
    sc, ctl = case1
    return v.simulate(ctl, sc.initial, timing=Timing(t_final=T_SHORT))


def _forced(case1, bound, seed, engine="auto"):
    """Random force and torque plus an unlimited mixer: one compiled perturbed simulator."""
    sc, ctl = case1
    return v.simulate(
        ctl,
        sc.initial,
        timing=Timing(t_final=T_SHORT),
        perturbations=Perturbations(disturbance=v.RandomDisturbance(bound, bound), actuator=v.QuadrotorMixer()),
        seed=seed,
        engine=engine,
    )


@pytest.fixture(scope="module")
def forced(case1):
    return {seed: _forced(case1, 0.5, seed) for seed in (0, 1)}


_FIELDS = ("t", "x", "v", "R", "w", "u", "tau")


def _same_z(a, b) -> bool:
    """The two trajectories' controller states are bit-identical, part by part."""
    (la, ta), (lb, tb) = jax.tree_util.tree_flatten(a.z), jax.tree_util.tree_flatten(b.z)
    return ta == tb and all(np.array_equal(x, y) for x, y in zip(la, lb))


def _z_at(tr, k):
    """The controller state logged at sample ``k``."""
    return jax.tree_util.tree_map(lambda a: a[k], tr.z)


def test_all_off_is_identical_to_the_undisturbed_run(case1):
    """A zero disturbance through the perturbed simulator, an unlimited mixer and an all-zero
    measurement model reproduce the undisturbed run bit for bit (on the same engine, XLA: the
    native engine's perturbed and unperturbed kernels are different programs, which agree to
    rounding, tests/test_native_random.py)."""
    zero = _forced(case1, 0.0, 0, engine="xla")
    sc, ctl = case1
    plain = v.simulate(ctl, sc.initial, timing=Timing(t_final=T_SHORT), engine="xla")
    meas_off = v.simulate(
        ctl,
        sc.initial,
        timing=Timing(t_final=T_SHORT),
        perturbations=Perturbations(measurement=v.MeasurementNoise()),
        engine="xla",
    )
    for tr in (zero, meas_off):
        for k in _FIELDS:
            assert np.array_equal(getattr(tr, k), getattr(plain, k)), k
        assert _same_z(tr, plain)
        for k, a in plain.diagnostics.items():
            assert np.array_equal(tr.diagnostics[k], a), k
    np.testing.assert_array_equal(zero.diagnostics["disturbance_force"], 0.0)


def test_same_seed_bit_identical_different_seed_different(case1, forced):
    again = _forced(case1, 0.5, 0)
    for k in _FIELDS:
        assert np.array_equal(getattr(again, k), getattr(forced[0], k)), k
    assert _same_z(again, forced[0])
    assert not np.array_equal(forced[0].x, forced[1].x)
    assert forced[0].meta["perturbations"]["seed"] == 0


def test_logged_disturbance_within_bounds_and_held_per_millisecond(forced):
    tr = forced[0]
    F, M = tr.diagnostics["disturbance_force"], tr.diagnostics["disturbance_torque"]
    assert np.linalg.norm(F, axis=1).max() <= 0.5 + 1e-12 and np.linalg.norm(M, axis=1).max() <= 0.5 + 1e-12
    assert len(np.unique(F[:, 0])) > 0.9 * len(F)  # resampled every 1 ms step
    # the applied torque of an unlimited mixer is the commanded one
    np.testing.assert_array_equal(tr.tau, tr.diagnostics["torque_command"])


def test_perturbed_trajectory_saves_with_its_perturbation_metadata(forced, tmp_path):
    path = forced[1].save(tmp_path / "forced.npz")
    back = v.Trajectory.load(path)
    np.testing.assert_array_equal(back.x, forced[1].x)
    p = back.meta["perturbations"]
    assert (
        p["seed"] == 1
        and p["disturbance"]["type"] == "vtolpc.RandomDisturbance"
        and p["disturbance"]["force_bound"] == 0.5
    )


def test_disturbance_changes_the_motion_by_the_expected_amount(case1, plain, forced):
    """Over T = 0.75 s a force <= F = 0.5 N on m = 2 kg moves the vehicle by at most (F/m) T^2/2, and a
    torque <= 0.5 N m tilts its thrust by at most (M/J) t^2/2, which moves it by at most
    g (M/J) T^4/24 (the worst case, held in one direction; the loop only opposes it); and visibly
    more than the rounding of a 1 ms step (1e-12 m)."""
    veh = case1[1].vehicle
    m, g, J = float(veh.mass), float(veh.gravity), float(np.min(np.linalg.eigvalsh(np.asarray(veh.inertia))))
    bound = 0.5 / m * T_SHORT**2 / 2 + g * (0.5 / J) * T_SHORT**4 / 24
    for run in forced.values():
        dx = np.abs(run.x - plain.x).max()
        assert 1e-9 < dx < bound, (dx, bound)


def test_invalid_perturbation_arguments(case1):
    sc, ctl = case1
    with pytest.raises(ValueError, match="delay") as err:
        v.simulate(ctl, sc.initial, timing=Timing(t_final=T_SHORT), perturbations=Perturbations(delay=True))
    assert isinstance(err.value, SpecError) and err.value.field == "delay"
    with pytest.raises(ValueError, match="seed"):
        v.simulate(
            ctl,
            sc.initial,
            timing=Timing(t_final=T_SHORT),
            perturbations=Perturbations(disturbance=v.ConstantDisturbance()),
            seed=-1,
        )
    # a perturbation of the wrong type is refused when the Perturbations are made, naming the field
    with pytest.raises(SpecError, match="disturbance must be an AbstractDisturbance, got float") as err:
        Perturbations(disturbance=0.5)
    assert err.value.field == "disturbance"
    with pytest.raises(TypeError, match="perturbations must be Perturbations"):
        v.simulate(
            ctl, sc.initial, timing=Timing(t_final=T_SHORT), perturbations={"disturbance": v.ConstantDisturbance()}
        )


@pytest.fixture(scope="module")
def digital_delayed(case1):
    sc, ctl = case1
    mixer = v.QuadrotorMixer(c=50.0, d=0.25, rotor_min=0.0, rotor_max=0.2, time_constant=0.02)
    return mixer, v.simulate(
        ctl,
        sc.initial,
        timing=Timing(t_final=T_SHORT, control="digital", control_rate=500.0),
        perturbations=Perturbations(actuator=mixer, delay=True),
    )


def test_digital_delay_uses_the_previous_sample(case1, digital_delayed):
    """With the one-sample delay the command of sample j is the feedback at the state of sample j-1
    (and the integral state of sample j)."""
    _, ctl = case1
    _, tr = digital_delayed
    call = jax.jit(lambda s, z: ctl(s, z))
    for j in (1, 5, 100, 374):
        k, kp = 2 * j, 2 * (j - 1)  # 500 Hz with dt = 1 ms: two plant steps per sample
        out = call(v.State(tr.x[kp], tr.v[kp], tr.R[kp], tr.w[kp]), _z_at(tr, k))
        np.testing.assert_allclose(tr.diagnostics["thrust_command"][k], out.thrust, rtol=1e-12)
        np.testing.assert_allclose(tr.diagnostics["torque_command"][k], out.torque, rtol=1e-10, atol=1e-10)
        assert tr.diagnostics["thrust_command"][k + 1] == tr.diagnostics["thrust_command"][k]  # held


def test_rotor_lag_states_within_limits_and_map_to_the_applied_input(digital_delayed):
    mixer, tr = digital_delayed
    r = tr.diagnostics["rotor_torques"]
    assert r.shape == (len(tr), 4)
    assert r.min() >= -1e-15 and r.max() <= 0.2 + 1e-15
    u, tau = jax.vmap(mixer.wrench)(jnp.asarray(r))
    np.testing.assert_allclose(tr.u, u, rtol=1e-13)
    np.testing.assert_allclose(tr.tau, tau, atol=1e-13)
    # the rotors start at hover and lag the (saturated) command: the thrust does not jump
    np.testing.assert_allclose(tr.u[0], 2.0 * 9.81, rtol=1e-12)
    assert np.abs(np.diff(tr.u)).max() < 4 * 50 * 0.2 * 1e-3 / 0.02 + 1e-9


def test_rotor_lag_is_first_order_with_its_time_constant(digital_delayed):
    """Over each plant step the rotor torques follow ``r' = (a - r) / T`` towards the allocation
    ``a`` of the command in force, integrated by RK4: ``r_{k+1} = a + (r_k - a) P(-dt / T)`` with
    RK4's stability polynomial ``P(z) = 1 + z + z^2/2 + z^3/6 + z^4/24`` (exact for this linear
    equation with ``a`` held over the step)."""
    mixer, tr = digital_delayed
    r = np.asarray(tr.diagnostics["rotor_torques"])
    z = -float(tr.t[1] - tr.t[0]) / 0.02
    P = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
    for k in (0, 1, 7, 150, 600):
        a = np.asarray(mixer.allocate(tr.diagnostics["thrust_command"][k], tr.diagnostics["torque_command"][k]))
        np.testing.assert_allclose(r[k + 1], a + (r[k] - a) * P, rtol=0, atol=1e-15)
    assert np.abs(r[1] - r[0]).max() > 1e-4  # the rotors move: the check sees the rate


# ----------------------------------------------------------------------------- paper's disturbed case
# Observed over seeds 0-5 (t_final = 30 s, dt = 1 ms, continuous): max |x - x*| on [20, 30] s
# 0.16-0.26 m; max attitude error 8.5-10.4 deg; max |w| 3.0-3.6 rad/s.
NEIGHBOURHOOD_M = 0.35
ATTITUDE_DEG = 15.0
RATE_RAD_S = 5.0


SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def disturbed():
    sc = v.get_scenario("paper-case1-disturbed")
    ctl = sc.build_controller()
    return (
        sc,
        ctl,
        {seed: sc.simulate(ctl, seed=seed) for seed in SEEDS},
    )


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_paper_case1_disturbed_converges_to_a_neighbourhood(disturbed, seed):
    tr = disturbed[2][seed]
    late = tr.t >= 20.0
    err = tr.position_error()
    assert err[late].max() < NEIGHBOURHOOD_M, err[late].max()
    assert err[late].max() < 0.3 * err[0]  # it left x0 = (1, 1, 1) m (|x0| = 1.73 m) and stays near x*
    assert tr.attitude_error_deg()[late].max() < ATTITUDE_DEG
    assert np.linalg.norm(tr.w[late], axis=1).max() < RATE_RAD_S
    F = tr.diagnostics["disturbance_force"]
    assert np.linalg.norm(F, axis=1).max() <= 0.5 + 1e-12
    assert tr.meta["perturbations"]["measurement"]["gyro_bias"] == [0.1, 0.1, 0.1]


@pytest.mark.slow
def test_disturbed_runs_differ_by_seed(disturbed):
    runs = disturbed[2]
    assert not np.array_equal(runs[0].x, runs[1].x) and not np.array_equal(runs[1].x, runs[2].x)


@pytest.mark.slow
def test_controller_sees_the_measured_state(disturbed):
    """The command logged at step k is the feedback at the measured state of step k (noise sample k
    of the stream fold_in(PRNGKey(seed), 1), 1 kHz) with the integral state of step k."""
    sc, ctl, runs = disturbed
    tr = runs[0]
    m = sc.perturbations.measurement
    key = jax.random.fold_in(jax.random.PRNGKey(0), 1)

    @jax.jit
    def command(state, z, k):
        out = ctl(m.apply(state, m.sample(k, key)), z)
        return out.thrust, out.torque

    true_command = jax.jit(lambda st, z: ctl(st, z).torque)
    for k in (0, 1, 999, 12345, 29999):
        s = v.State(tr.x[k], tr.v[k], tr.R[k], tr.w[k])
        u, tau = command(s, _z_at(tr, k), k)
        np.testing.assert_allclose(u, tr.diagnostics["thrust_command"][k], rtol=1e-10)
        np.testing.assert_allclose(tau, tr.diagnostics["torque_command"][k], rtol=1e-9, atol=1e-9)
        # the attitude and gyro noise matter: the torque at the true state is different
        assert np.abs(np.asarray(true_command(s, _z_at(tr, k))) - tr.diagnostics["torque_command"][k]).max() > 1e-3


@pytest.mark.slow
def test_figure3_trajectories_three_columns(tmp_path):
    runs = v.figure3_trajectories(seed=0)
    assert list(runs) == [label for label, _ in v.FIGURE3_CASES]
    assert [len(tr) for tr in runs.values()] == [30001, 30001, 45001]
    disturbed = runs["Case 1 (disturbed)"]
    assert disturbed.meta["perturbations"]["seed"] == 0
    assert disturbed.position_error()[-1] < NEIGHBOURHOOD_M
    assert not np.array_equal(disturbed.x, runs["Case 1 (upright)"].x)
    paths = v.write_figure3(runs, tmp_path)
    assert len(paths) == 4 and all(p.stat().st_size > 0 for p in paths)


def test_a_constant_force_accelerates_by_f_over_m(case1):
    """Over the first plant step of a digital loop (the command held from the same sample in both
    runs) a constant inertial force ``F`` adds exactly ``F / m`` to the acceleration: the velocity
    differs from the undisturbed run's by ``F dt / m`` and the position by ``F dt^2 / (2 m)``."""
    sc, ctl = case1
    F, dt = np.array([0.6, -0.4, 0.2]), 1e-3
    timing = Timing(t_final=dt, dt=dt, control="digital", control_rate=1.0 / dt)
    pushed = v.simulate(ctl, sc.initial, timing, Perturbations(disturbance=v.ConstantDisturbance(F, [0.0, 0.0, 0.0])))
    plain = v.simulate(ctl, sc.initial, timing)
    m = float(sc.vehicle.mass)
    np.testing.assert_allclose(pushed.v[1] - plain.v[1], F * dt / m, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(pushed.x[1] - plain.x[1], F * dt**2 / (2 * m), rtol=1e-6, atol=1e-15)


def test_a_gust_acts_at_the_stage_times_as_an_independent_integration_agrees(case1):
    """Continuous control under a sinusoidal gust (2 N at 3 Hz): the loop evaluates the gust at
    each Runge-Kutta stage's time, so its run is SciPy's DOP853 integration (rtol = atol = 1e-12)
    of ``v' = g e3 - (u/m) R e3 + F(t)/m`` to RK4's accuracy at ``dt = 1 ms``."""
    from scipy.integrate import solve_ivp

    from _support import closed_loop_rhs, pack

    sc, ctl = case1
    gust = v.SinusoidalGust(2.0, 3.0, phase=0.4, direction=[1.0, -2.0, 0.5])
    traj = v.simulate(ctl, sc.initial, timing=Timing(t_final=1.0), perturbations=Perturbations(disturbance=gust))
    rhs, m = closed_loop_rhs(ctl), float(ctl.vehicle.mass)
    s0 = v.State(*(jnp.zeros(3),) * 2, jnp.eye(3), jnp.zeros(3))

    def field(t, y):
        dy = np.array(rhs(y))
        dy[3:6] += np.asarray(gust(t, s0, ())[0]) / m
        return dy

    sol = solve_ivp(field, (0.0, 1.0), pack(sc.initial), method="DOP853", rtol=1e-12, atol=1e-12, t_eval=[0.5, 1.0])
    assert sol.success, sol.message
    for j, k in enumerate((500, 1000)):
        np.testing.assert_allclose(traj.x[k], sol.y[0:3, j], atol=1e-9)
        np.testing.assert_allclose(traj.v[k], sol.y[3:6, j], atol=1e-9)
    assert (
        np.abs(traj.x[1000] - v.simulate(ctl, sc.initial, timing=Timing(t_final=1.0)).x[1000]).max() > 1e-3
    )  # the gust matters


@pytest.mark.parametrize("control", ["continuous", "digital"])
def test_a_step_disturbance_switches_at_the_first_step_starting_at_its_time(case1, control):
    """``StepDisturbance(time)`` is held per plant step from the step's start time ``k dt``: zero
    on the steps that start before ``time``, on from the first that starts at or after it."""
    sc, ctl = case1
    step = v.StepDisturbance(0.0105, force=[0.0, 0.0, -2.0], torque=[0.1, 0.0, 0.0])
    rate = None if control == "continuous" else 500.0
    traj = v.simulate(
        ctl,
        sc.initial,
        timing=Timing(t_final=0.03, control=control, control_rate=rate),
        perturbations=Perturbations(disturbance=step),
    )
    on = np.any(np.asarray(traj.diagnostics["disturbance_force"]) != 0, axis=1)
    first = int(np.argmax(on))
    assert first == 11 and np.all(on[first:]) and not np.any(on[:first])  # t = 0.011 s, the first k dt >= 0.0105
    np.testing.assert_array_equal(np.asarray(traj.diagnostics["disturbance_torque"])[first], [0.1, 0.0, 0.0])
