"""The composed feedback of eq. (6) and the error dynamics of eq. (8).

Along closed-loop trajectories (the trajectory logs Rt, wt, tau_d, Rr, wr, wr_dot at every step)
central differences in time must satisfy

    Rt' = Rt hat(wt),    J wt' + wt x J wt = tau_d(Rt, wt)                  (eq. 8)
    wr = vee(Rr^T Rr'),  wr' = wr_dot

up to the central-difference error dt^2/6 |f'''| (estimated locally from third differences of the
same logs), for the paper's modules and for modules defined here and swapped in with no other
change. Independently, at random states the autodiff wr / wr_dot equal high-order finite
differences of Rr along a closed-loop path integrated by the test's own RK4.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation as SciRot

import vtolpc as v
from _support import (
    E3,
    assert_eq8,
    central_diff,
    closed_loop_rhs,
    eq8_residuals,
    flat_states,
    pack,
    rot_z,
    state_of,
    tT,
    vee_skew_np,
)
from vtolpc.sim.spec import Timing


# ============================================================================= modules defined here
class PDAttitude(v.AbstractAC):
    """tau = -k vee((R - R^T)/2) - k_w w: a PD law on SO(3), V = k (3 - tr R)/2 + w.Jw/2."""

    k: float = 40.0
    k_w: float = 10.0

    def torque(self, R, w, vehicle):
        s = 0.5 * jnp.stack([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        return -self.k * s - self.k_w * w


class YawingExtraction(v.AbstractExtraction):
    """A different heading law that also depends on x: b1d is the projection, on the plane normal
    to the thrust axis, of R* e1 turned about e3 by psi(x) = gain * tanh(x1 - x1*) (zero at x*)."""

    gain: float = 0.4

    def reference_attitude(self, thrust, x, target):
        b3 = -thrust / jnp.linalg.norm(thrust)
        psi = self.gain * jnp.tanh(x[0] - target.position[0])
        c, s = jnp.cos(psi), jnp.sin(psi)
        d = jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ target.attitude[:, 0]
        b1 = d - (d @ b3) * b3
        b1 = b1 / jnp.linalg.norm(b1)
        return jnp.stack([b1, jnp.cross(b3, b1), b3], axis=-1)


class IntegralSaturatedPD(v.AbstractPMPC):
    """A dynamic law (p = 3): z' = tanh(xt) (nonlinear, so z'' is nontrivial), and
    Td = -m g e3 - m sigma(K v + lam sigma((K2 xt + K3 v + ki z)/lam)) with a lower bound M = 3."""

    ki: float = 0.05
    sat: v.TanhSaturation = eqx.field(default_factory=lambda: v.TanhSaturation(3.0))

    @property
    def integral_dim(self):
        return 3

    def integral_rate(self, xt, vv, z, vehicle):
        return jnp.tanh(xt)

    def thrust(self, xt, vv, z, vehicle):
        inner = 0.5 * self.sat((0.3 * xt + 0.3 * vv + self.ki * z) / 0.5)
        return -vehicle.mass * (vehicle.gravity * E3 + self.sat(1.5 * vv + inner))

    def check_vehicle(self, vehicle):
        assert float(self.sat.bound[2]) < float(vehicle.gravity)


# ============================================================================= helpers
def assert_logged_composition(traj, controller, every=97):
    """The logged diagnostics are those of eq. (6), recomputed here in NumPy from the logs."""
    d = traj.diagnostics
    R, w = traj.R, traj.w
    Rt, wt, Rr, wr, wr_dot, Td, tau_d = (d[k] for k in ("Rt", "wt", "Rr", "wr", "wr_dot", "Td", "tau_d"))
    J = np.asarray(controller.vehicle.inertia)
    np.testing.assert_allclose(Rt, tT(Rr) @ R, atol=1e-12)
    wr_b = np.einsum("nji,nj->ni", Rt, wr)  # Rt^T wr
    np.testing.assert_allclose(wt, w - wr_b, atol=1e-12)
    np.testing.assert_allclose(traj.u, np.linalg.norm(Td, axis=1), rtol=1e-13)
    np.testing.assert_allclose(traj.u[:, None] * Rr[:, :, 2], -Td, atol=1e-11)  # Def. 4.3 (a)
    assert v.orthogonality_error(Rr) < 1e-12 and np.all(np.linalg.det(Rr) > 0)
    tau = (
        tau_d
        - np.cross(wt, wt @ J.T)
        + np.cross(w, w @ J.T)
        - (np.cross(wt, wr_b) - np.einsum("nji,nj->ni", Rt, wr_dot)) @ J.T
    )
    np.testing.assert_allclose(traj.tau, tau, atol=1e-9 * (1 + np.abs(traj.tau).max()))
    # tau_d is the stabiliser evaluated at the error, Td the PMPC at the state (subsampled)
    idx = np.arange(0, len(traj), every)
    ac = controller.attitude
    tau_ref = jax.vmap(lambda R_, w_: ac.torque(R_, w_, controller.vehicle))(Rt[idx], wt[idx])
    np.testing.assert_allclose(tau_d[idx], np.asarray(tau_ref), rtol=1e-12, atol=1e-12)
    xs = np.asarray(controller.target.position)
    Td_ref = jax.vmap(lambda x_, v_, z_: controller.pmpc.thrust(x_ - xs, v_, z_, controller.vehicle))(
        traj.x[idx], traj.v[idx], traj.z.feedback["pmpc"][idx]
    )
    np.testing.assert_allclose(Td[idx], np.asarray(Td_ref), rtol=1e-12, atol=1e-12)


# ============================================================================= the paper's modules
def test_eq8_holds_along_paper_trajectories(paper_case):
    _, ctl, traj = paper_case
    dt = traj.t[1] - traj.t[0]
    assert_eq8(traj, ctl.vehicle.inertia, dt)


def test_eq8_check_is_discriminating(traj1, controller1):
    """The same check rejects a torque that misses one term of eq. (6): with tau_d replaced by
    a slightly wrong value in the logs the J wt' equation fails by far more than its tolerance."""
    dt = traj1.t[1] - traj1.t[0]
    bad = dict(traj1.diagnostics)
    bad["tau_d"] = bad["tau_d"] * 1.01
    res, tol, _ = eq8_residuals(dataclasses.replace(traj1, diagnostics=bad), controller1.vehicle.inertia, dt)[
        "J wt' + wt x J wt = tau_d"
    ]
    assert np.any(res > 10 * tol)


def test_logged_diagnostics_are_eq6(paper_case):
    _, ctl, traj = paper_case
    assert_logged_composition(traj, ctl)


def test_tolerances_are_small(paper_case):
    """The dt^2 tolerances used above are small compared with the signals they check (at most
    0.1% of the signal's peak, typically 1e-5 of it), so eq. (8) is checked, not assumed."""
    _, ctl, traj = paper_case
    dt = traj.t[1] - traj.t[0]
    for name, (_res, tol, scale) in eq8_residuals(traj, ctl.vehicle.inertia, dt).items():
        assert np.max(tol) < 1e-3 * scale, name
        assert np.median(tol) < 1e-5 * scale, name


def test_equilibrium_output(controller1, scenario1):
    ctl = controller1
    Rs = np.asarray(scenario1.target.attitude)
    out = ctl(v.State(jnp.zeros(3), jnp.zeros(3), jnp.asarray(Rs), jnp.zeros(3)), ctl.initial_state())
    m, g = float(ctl.vehicle.mass), float(ctl.vehicle.gravity)
    assert float(out.thrust) == pytest.approx(m * g, rel=1e-15)
    np.testing.assert_allclose(np.asarray(out.Td), -m * g * E3, atol=1e-14)
    np.testing.assert_allclose(np.asarray(out.Rr), Rs, atol=1e-15)
    np.testing.assert_allclose(np.asarray(out.Rt), np.eye(3), atol=1e-15)
    for k in ("torque", "wr", "wr_dot", "wt", "tau_d"):
        np.testing.assert_allclose(np.asarray(getattr(out, k)), np.zeros(3), atol=1e-13, err_msg=k)
    # a static law and extraction map: nothing flows, and a rate has no logic or jump count
    assert out.z_dot.feedback["pmpc"].shape == (0,) and out.z_dot.feedback["extraction"].shape == (0,)
    assert out.z_dot.goal == {} and out.z_dot.logic is None and out.z_dot.jumps is None


def test_controller_uses_its_nominal_mass(scenario1):
    light = v.Vehicle(1.0, 1.2416 * np.eye(3))
    c2 = scenario1.build_controller()
    c1 = v.PositionController(c2.pmpc, c2.extraction, c2.attitude, light, scenario1.target)
    s = v.State(jnp.zeros(3), jnp.zeros(3), jnp.eye(3), jnp.zeros(3))
    z = c1.initial_state()
    assert float(c1(s, z).thrust) == pytest.approx(0.5 * float(c2(s, z).thrust), rel=1e-14)


# ============================================================================= swapping modules
@pytest.fixture(scope="module")
def dynamic_controller():
    """A composition with integral state (z' != 0), a yawing extraction and the printed AC."""
    return v.PositionController(
        IntegralSaturatedPD(),
        YawingExtraction(),
        v.ChaturvediAttitude(K_R=[150.0, 120.0, 90.0], K_w=6.0, a=(1.3, 1.0, 0.7), form="printed"),
        v.Vehicle(1.5, np.diag([0.8, 1.0, 1.4])),
        v.Target([0.5, -0.5, -1.0], rot_z(-0.6)),
    )


@pytest.fixture(scope="module")
def swapped_runs(scenario1, scenario2, dynamic_controller):
    """Compositions with modules defined in this file; 4 s each at dt = 1 ms."""
    runs = {}
    pd = scenario1.build_controller(attitude=PDAttitude())
    runs["PD attitude law"] = (pd, v.simulate(pd, scenario1.initial, timing=Timing(t_final=4.0, dt=1e-3)), None)
    dyn = dynamic_controller
    z0 = dyn.initial_state().replace(feedback={"pmpc": jnp.array([0.3, -0.2, 0.1]), "extraction": jnp.zeros(0)})
    runs["dynamic PMPC + yawing extraction + printed AC"] = (
        dyn,
        v.simulate(dyn, scenario2.initial, timing=Timing(t_final=4.0, dt=1e-3), z0=z0),
        z0,
    )
    return runs


@pytest.mark.parametrize("name", ["PD attitude law", "dynamic PMPC + yawing extraction + printed AC"])
def test_eq8_holds_with_swapped_modules(swapped_runs, name):
    ctl, traj, z0 = swapped_runs[name]
    assert_eq8(traj, ctl.vehicle.inertia, 1e-3)
    assert_logged_composition(traj, ctl)
    if z0 is not None:  # the integral state follows z' = phi (a smooth, logged signal)
        z = traj.z.feedback["pmpc"]
        np.testing.assert_array_equal(z[0], np.asarray(z0.feedback["pmpc"]))
        np.testing.assert_allclose(central_diff(z, 1e-3), np.tanh(traj.x[1:-1] - [0.5, -0.5, -1.0]), atol=1e-6)


def test_swapped_extraction_satisfies_def_4_3():
    ex = YawingExtraction()
    tgt = v.Target([0.5, -0.5, -1.0], rot_z(-0.6))
    Rr = np.asarray(ex.reference_attitude(-2.0 * 9.81 * E3, np.asarray(tgt.position), tgt))
    np.testing.assert_allclose(Rr, rot_z(-0.6), atol=1e-14)  # (b)
    T = np.array([3.0, -4.0, -5.0])
    Rr = np.asarray(ex.reference_attitude(T, np.array([2.0, 0.0, 0.0]), tgt))
    np.testing.assert_allclose(np.linalg.norm(T) * Rr[:, 2], -T, atol=1e-13)  # (a)
    assert v.is_rotation(Rr, tol=1e-13)


def test_pd_attitude_law_stabilises_the_composition(swapped_runs):
    _, traj, _ = swapped_runs["PD attitude law"]
    err = traj.attitude_error_deg()
    # the 90 degree heading error of case 1 is being removed and the vehicle approaches x*
    assert err[0] == pytest.approx(90.0, abs=1e-9)
    assert err[-1] < 20.0
    assert traj.position_error()[-1] < 0.7 * traj.position_error()[0]


# ============================================================================= independent pointwise check
_H = 2e-3  # stencil spacing
_SUB = 20  # RK4 substeps per stencil spacing


_STENCILS = {}


def _stencil(ctl):
    """Rr at t = -2h..2h along the closed loop through y0, integrated by RK4 on R^(18+p)
    (compiled once per controller: equinox modules holding arrays are not hashable)."""
    key = id(ctl)
    if key not in _STENCILS:
        _STENCILS[key] = (ctl, _make_stencil(ctl))
    return _STENCILS[key][1]


def _make_stencil(ctl):
    rhs = closed_loop_rhs(ctl)

    def rr(y):
        x, vv, R, w = y[0:3], y[3:6], y[6:15].reshape(3, 3), y[15:18]
        return ctl(v.State(x, vv, R, w), state_of(ctl, y[18:])).Rr

    def march(y0, h):
        def step(y, _):
            k1 = rhs(y)
            k2 = rhs(y + 0.5 * h * k1)
            k3 = rhs(y + 0.5 * h * k2)
            k4 = rhs(y + h * k3)
            return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

        def block(y, _):
            y1 = jax.lax.scan(step, y, None, length=_SUB)[0]
            return y1, rr(y1)

        return jax.lax.scan(block, y0, None, length=4)[1]  # Rr at 1h, 2h, 3h, 4h

    @jax.jit
    def f(y0):
        fwd = march(y0, _H / _SUB)
        bwd = march(y0, -_H / _SUB)
        out = ctl(v.State(y0[0:3], y0[3:6], y0[6:15].reshape(3, 3), y0[15:18]), state_of(ctl, y0[18:]))
        return jnp.concatenate([bwd[::-1], rr(y0)[None], fwd]), out  # Rr at -4h .. 4h

    return f


def _derivatives(Rs, c, h):
    """Fourth-order central stencils for Rr' and Rr'' at index c with spacing h (in samples s)."""
    return (
        (Rs[c - 2 * h] - 8 * Rs[c - h] + 8 * Rs[c + h] - Rs[c + 2 * h]) / (12 * h * _H),
        (-Rs[c - 2 * h] + 16 * Rs[c - h] - 30 * Rs[c] + 16 * Rs[c + h] - Rs[c + 2 * h]) / (12 * (h * _H) ** 2),
    )


def _check_pointwise(ctl, state, z):
    Rs, out = _stencil(ctl)(jnp.asarray(pack(state, z)))
    Rs = np.asarray(Rs)
    Rr = Rs[4]
    np.testing.assert_allclose(np.asarray(out.Rr), Rr, atol=1e-14)

    def reference(h):
        d1, d2 = _derivatives(Rs, 4, h)
        return vee_skew_np(Rr.T @ d1), vee_skew_np(d1.T @ d1 + Rr.T @ d2)

    (wr1, wrd1), (wr2, wrd2) = reference(1), reference(2)
    # the stencils' error is O(h^4): the Richardson estimate |D(2h) - D(h)| / 15 bounds it; allow 3x that
    # plus rounding (eps |Rr| / h^2 for the second derivative)
    wr, wr_dot = np.asarray(out.wr), np.asarray(out.wr_dot)
    tol_wr = 3 * np.abs(wr2 - wr1).max() / 15 + 1e-11 * (1 + np.abs(wr).max())
    tol_wrd = 3 * np.abs(wrd2 - wrd1).max() / 15 + 1e-9 * (1 + np.abs(wr_dot).max())
    np.testing.assert_allclose(wr, wr1, atol=tol_wr, rtol=0)
    np.testing.assert_allclose(wr_dot, wrd1, atol=tol_wrd, rtol=0)
    # and the estimates are tight, so this is a strong check
    assert tol_wr < 1e-6 * (1 + np.abs(wr).max()) and tol_wrd < 1e-4 * (1 + np.abs(wr_dot).max())


def _with_pmpc(ctl, z, h=None):
    """The controller's state with the PMPC state ``z`` (and the extraction state ``h``)."""
    z0 = ctl.initial_state()
    h = z0.feedback["extraction"] if h is None else jnp.asarray(h, dtype=float)
    return z0.replace(feedback={"pmpc": jnp.asarray(z, dtype=float), "extraction": h})


@st.composite
def random_states(draw):
    q = draw(arrays(np.float64, 4, elements=st.floats(-1, 1)).filter(lambda a: np.linalg.norm(a) > 1e-2))
    R = SciRot.from_quat(q / np.linalg.norm(q)).as_matrix()
    x = draw(arrays(np.float64, 3, elements=st.floats(-4, 4)))
    vel = draw(arrays(np.float64, 3, elements=st.floats(-3, 3)))
    w = draw(arrays(np.float64, 3, elements=st.floats(-2, 2)))
    return v.State(x, vel, R, w)


@given(random_states())
@settings(max_examples=15)
def test_autodiff_reference_matches_integrated_path_paper(controller1, state):
    _check_pointwise(controller1, state, controller1.initial_state())


@given(random_states(), arrays(np.float64, 3, elements=st.floats(-5, 5)))
@settings(max_examples=10)
def test_autodiff_reference_matches_integrated_path_swapped(dynamic_controller, state, z):
    _check_pointwise(dynamic_controller, state, _with_pmpc(dynamic_controller, z))


@pytest.fixture(scope="module")
def heading_hold_controller():
    """A composition whose extraction map has a state (h' depends on R): z.feedback = {PMPC z, h}."""
    return v.PositionController(
        IntegralSaturatedPD(),
        v.HeadingHoldExtraction(k_h=2.0),
        PDAttitude(),
        v.Vehicle(1.5, np.diag([0.8, 1.0, 1.4])),
        v.Target([0.5, -0.5, -1.0], rot_z(-0.6)),
    )


@given(random_states(), arrays(np.float64, 3, elements=st.floats(-5, 5)), st.floats(-np.pi, np.pi), st.floats(0.3, 3.0))
@settings(max_examples=10)
def test_autodiff_reference_matches_integrated_path_heading_hold(heading_hold_controller, state, z, angle, scale):
    """With a stateful extraction map, Rr depends on R through h: the autodiff wr, wr' (with h'' from
    differentiating h' = psi(h, R) along R hat(w)) match the derivatives of Rr along the integrated path."""
    h = scale * np.array([np.cos(angle), np.sin(angle), 0.0])
    _check_pointwise(heading_hold_controller, state, _with_pmpc(heading_hold_controller, z, h))


# ============================================================================= the integral state in the simulator
def test_swapped_dynamic_run_agrees_with_dop853(swapped_runs):
    """The continuous run of the dynamic composition (p = 3, non-paper vehicle and target, upside
    down start) against SciPy's DOP853 on R^21 with the same feedback: x, R and z agree to 1e-6."""
    from scipy.integrate import solve_ivp

    from _support import unpack

    ctl, traj, z0 = swapped_runs["dynamic PMPC + yawing extraction + printed AC"]
    rhs = closed_loop_rhs(ctl)
    t_eval = np.arange(0.0, 4.0 + 1e-9, 0.25)
    y0 = pack(v.State(traj.x[0], traj.v[0], traj.R[0], traj.w[0]), z0)
    sol = solve_ivp(
        lambda t, y: np.asarray(rhs(y)), (0.0, 4.0), y0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t_eval
    )
    assert sol.success
    ref, z_ref = unpack(sol.y.T)
    idx = np.round(t_eval / 1e-3).astype(int)
    assert np.abs(traj.x[idx] - ref.x).max() < 1e-6
    assert np.abs(traj.R[idx] - ref.R).max() < 1e-6
    assert z_ref.shape[1] == 3 and np.abs(flat_states(traj.z)[idx] - z_ref).max() < 1e-6


def test_digital_mode_updates_the_integral_state_by_forward_euler(scenario1):
    """In digital mode z_{k+1} = z_k + T_s phi(x_k, v_k, z_k) at the sample instants and z is held
    in between (here phi = tanh(x - x*))."""
    ctl = scenario1.build_controller(pmpc=IntegralSaturatedPD())
    z0 = _with_pmpc(ctl, [0.1, 0.2, -0.3])
    rate, dt = 250.0, 1e-3
    tr = v.simulate(ctl, scenario1.initial, Timing(1.0, dt, "digital", rate), z0=z0)
    sub = 4
    z = tr.z.feedback["pmpc"]
    zs, xs = z[::sub], tr.x[::sub]
    np.testing.assert_array_equal(zs[0], [0.1, 0.2, -0.3])
    np.testing.assert_allclose(np.diff(zs, axis=0), np.tanh(xs[:-1]) / rate, rtol=1e-12, atol=1e-15)
    blocks = z[:-1].reshape(-1, sub, 3)
    np.testing.assert_array_equal(blocks, np.broadcast_to(blocks[:, :1], blocks.shape))


@pytest.mark.parametrize("engine", ["native", "xla"])
def test_compile_feedback_matches_the_controller(engine):
    """The packed, compiled feedback for Python callers returns the controller's own (u, tau, z'),
    on either engine."""
    import vtolpc.engines.native as _native

    if engine == "native" and not _native.native_available()[0]:
        pytest.skip("no working C++ compiler")
    sc = v.get_scenario("mass-mismatch")
    ctl = sc.build_controller(pmpc=v.SaturatedPID())
    feedback = v.compile_feedback(ctl, engine=engine)
    assert feedback.engine == engine
    rng = np.random.default_rng(3)
    for _ in range(5):
        R = np.asarray(v.rotation_from_rpy(*rng.uniform(-1, 1, 3)))
        x, vel, w, z = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3), rng.normal(size=9)
        u, tau, z_dot = feedback(x, vel, R, w, z)
        out = ctl(v.State(x, vel, R, w), _with_pmpc(ctl, z))
        assert u == pytest.approx(float(out.thrust), rel=1e-12)
        np.testing.assert_allclose(tau, np.asarray(out.torque), rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(z_dot, np.asarray(out.z_dot.feedback["pmpc"]), rtol=1e-12, atol=1e-12)
    assert [(p.name, p.shape) for p in feedback.layout] == [("pmpc", (9,))]


def test_compile_feedback_refuses_a_hybrid_controller():
    """A compiled feedback (state, z) -> (u, tau, z') cannot carry a logic state that jumps: it is
    refused, naming the two ways that can (simulate, the C export whose step applies the jump map)."""
    ctl = v.build_controller("synergistic-ac", v.Vehicle.paper(), v.Target())
    with pytest.raises(TypeError, match="hybrid .* vtolpc.simulate, or export it with vtolpc.export_c"):
        v.compile_feedback(ctl, engine="xla")


def test_heading_hold_starts_from_the_measured_heading(heading_hold_controller):
    """``z(0)`` of a composition with a stateful extraction map: the heading state starts at the
    measured attitude's horizontal ``b1`` (here ``Rz(0.7)``, tilted), and without a state at the
    target's heading ``R* e1`` (``Rz(-0.6)``); the PMPC's integral starts at zero either way."""
    ctl = heading_hold_controller
    tilted = rot_z(0.7) @ SciRot.from_rotvec([0.0, 0.3, 0.0]).as_matrix()  # b1 leaves the horizontal
    state = v.State(np.zeros(3), np.zeros(3), tilted, np.zeros(3))
    z_at, z_none = ctl.initial_state(state), ctl.initial_state()
    np.testing.assert_array_equal(np.asarray(z_at.feedback["pmpc"]), np.zeros(3))
    np.testing.assert_allclose(np.asarray(z_at.feedback["extraction"]), [np.cos(0.7), np.sin(0.7), 0.0], atol=1e-12)
    np.testing.assert_allclose(np.asarray(z_none.feedback["extraction"]), [np.cos(-0.6), np.sin(-0.6), 0.0], atol=1e-12)


@given(random_states())
@settings(max_examples=15, deadline=None)
def test_composition_output_is_eq6_pointwise(controller1, state):
    """At any state the composition's output is eq. (6) of its own references: ``Rt = Rr^T R``,
    ``wt = w - Rt^T wr``, ``tau_d`` the AC law at ``(Rt, wt)``, ``u = |Td|`` and
    ``tau = tau_d - wt x J wt + w x J w - J (wt x Rt^T wr - Rt^T wr')`` (NumPy, from the logged
    ``Rr``, ``wr``, ``wr'``), on a vehicle with three distinct moments of inertia (the paper's is
    isotropic, where both gyroscopic terms vanish)."""
    ctl = eqx.tree_at(lambda c: c.vehicle, controller1, v.Vehicle(2.0, np.diag([0.8, 1.1, 1.6])))
    out = ctl(state, ctl.initial_state())
    R, w, J = np.asarray(state.R), np.asarray(state.w), np.asarray(ctl.vehicle.inertia)
    Rr, wr, wr_dot = (np.asarray(a) for a in (out.Rr, out.wr, out.wr_dot))
    Rt = Rr.T @ R
    wr_b = Rt.T @ wr
    wt = w - wr_b
    np.testing.assert_allclose(np.asarray(out.Rt), Rt, atol=1e-12)
    np.testing.assert_allclose(np.asarray(out.wt), wt, atol=1e-12)
    tau_d = np.asarray(ctl.attitude.torque(jnp.asarray(Rt), jnp.asarray(wt), ctl.vehicle))
    np.testing.assert_allclose(np.asarray(out.tau_d), tau_d, rtol=1e-12, atol=1e-9)
    tau = tau_d - np.cross(wt, J @ wt) + np.cross(w, J @ w) - J @ (np.cross(wt, wr_b) - Rt.T @ wr_dot)
    np.testing.assert_allclose(np.asarray(out.torque), tau, rtol=1e-11, atol=1e-9 * (1 + np.abs(tau).max()))
    assert float(out.thrust) == pytest.approx(np.linalg.norm(np.asarray(out.Td)), rel=1e-14)


def test_reference_jet_of_a_linear_reference_is_its_closed_form():
    """``reference_jet`` with a rate of ``(x, v, z)`` (the default, no attitude argument) on
    ``Td(x, v) = A x + B v`` (constant ``A, B``): ``Td' = A v + B v'`` with the flow's
    ``v' = g e3 - (|Td|/m) R e3``, and ``z' = phi(x, v, z)``."""
    A, B = np.diag([-1.0, -2.0, -3.0]), np.diag([-0.5, -0.25, -0.75])
    mass, g = 1.3, 9.81
    x, vel, z = np.array([0.3, -0.2, 0.5]), np.array([0.1, 0.4, -0.2]), np.array([0.7])
    R = SciRot.from_rotvec([0.2, -0.1, 0.3]).as_matrix()
    w = np.array([0.3, -0.4, 0.2])

    def reference(xx, vv, zz):
        Td = jnp.asarray(A) @ xx + jnp.asarray(B) @ vv - jnp.array([0.0, 0.0, mass * g])
        return Td, Td

    (Td, _), (Td_dot, _), _, z_dot = v.reference_jet(reference, lambda xx, vv, zz: -2.0 * zz, x, vel, z, R, w, mass, g)
    Td_np = A @ x + B @ vel - np.array([0.0, 0.0, mass * g])
    v_dot = g * np.array([0.0, 0.0, 1.0]) - np.linalg.norm(Td_np) / mass * R[:, 2]
    np.testing.assert_allclose(np.asarray(Td), Td_np, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(Td_dot), A @ vel + B @ v_dot, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(z_dot), -2.0 * z, rtol=1e-14)


def test_a_set_point_composition_follows_no_reference(controller1):
    """``follows_reference`` is a property, ``False`` for a set-point composition (the summaries
    then measure the errors against ``target``)."""
    assert controller1.follows_reference is False


# ============================================================================= hybrid compositions
@pytest.fixture(scope="module")
def hybrid_composition():
    """A composition whose ``z`` has all three parts: the PMPC's integral state (3), the heading
    state (3) and the synergistic law's logic and jump counter (2)."""
    return v.PositionController(
        IntegralSaturatedPD(),
        v.HeadingHoldExtraction(k_h=2.0),
        v.SynergisticAttitude(),
        v.Vehicle(1.5, np.diag([0.8, 1.0, 1.4])),
        v.Target([0.5, -0.5, -1.0], rot_z(-0.6)),
    )


def _far_state():
    """A state whose attitude is far from the reference (the synergistic logic then matters)."""
    return v.State(
        np.array([0.3, -0.2, 0.1]),
        np.array([0.2, 0.1, -0.3]),
        SciRot.from_rotvec(2.8 * np.array([0.6, 0.8, 0.0])).as_matrix(),
        np.array([0.4, -0.3, 0.2]),
    )


def _hybrid_state(ctl, pmpc, h, logic, jumps):
    """The hybrid composition's state with these parts (no goal state: a set point)."""
    f = lambda a: jnp.asarray(a, dtype=float)  # noqa: E731
    return v.ControllerState({"pmpc": f(pmpc), "extraction": f(h)}, {}, f(logic), f(jumps))


def test_hybrid_composition_layout_and_start(hybrid_composition):
    """The state has all four named parts: the PMPC's integral state, the heading state, the
    synergistic law's logic and its jump count; from a known state the heading starts at the
    measured one and the logic at the AC law's choice for the attitude error ``Rr^T R`` (here not
    its default), with the count at zero."""
    ctl, state = hybrid_composition, _far_state()
    assert ctl.hybrid
    layout = [(p.name, p.shape) for p in ctl.state_layout()]
    assert layout == [("extraction", (3,)), ("pmpc", (3,)), ("logic", (1,)), ("jumps", ())]
    z_none = ctl.initial_state()
    np.testing.assert_array_equal(np.asarray(z_none.feedback["pmpc"]), 0.0)
    np.testing.assert_allclose(
        np.asarray(z_none.feedback["extraction"]), ctl.extraction.initial_state(ctl.target, None), atol=1e-15
    )
    np.testing.assert_array_equal(np.asarray(z_none.logic), np.asarray(ctl.attitude.initial_logic(), float))
    z_at = ctl.initial_state(state)
    np.testing.assert_allclose(
        np.asarray(z_at.feedback["extraction"]), ctl.extraction.initial_state(ctl.target, state.R), atol=1e-15
    )
    Rr = np.asarray(ctl(state, z_at).Rr)
    want = np.asarray(ctl.attitude.initial_logic_at(jnp.asarray(Rr.T @ np.asarray(state.R))))
    np.testing.assert_array_equal(np.asarray(z_at.logic), want)
    assert want[0] != np.asarray(z_none.logic)[0] and float(z_at.jumps) == 0.0


@pytest.mark.parametrize("logic", [0.0, 1.0, 2.0, 3.0])
def test_hybrid_composition_flows_as_the_composition_of_its_held_law(hybrid_composition, logic):
    """Between jumps the hybrid composition is the smooth one whose AC law is the hybrid law at
    the held logic (eq. 6 with ``tau_d(Rt, wt, q)``), and the logic and counter do not flow."""
    ctl, state = hybrid_composition, _far_state()
    z = _hybrid_state(ctl, [0.1, -0.2, 0.3], [0.6, 0.8, 0.0], [logic], 5.0)
    out = ctl(state, z)
    held = ctl.attitude.at(z.logic)
    smooth = v.PositionController(ctl.pmpc, ctl.extraction, held, ctl.vehicle, ctl.target)
    assert not smooth.hybrid
    ref = smooth(state, z.replace(logic=jnp.zeros(0), jumps=jnp.zeros(())))
    np.testing.assert_allclose(np.asarray(out.torque), np.asarray(ref.torque), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(float(out.thrust), float(ref.thrust), rtol=1e-14)
    for part in ("pmpc", "extraction"):
        np.testing.assert_allclose(
            np.asarray(out.z_dot.feedback[part]), np.asarray(ref.z_dot.feedback[part]), rtol=1e-14, atol=1e-15
        )
    assert out.z_dot.logic is None and out.z_dot.jumps is None  # the logic and the count do not flow
    tau_d = ctl.attitude.flow_torque(out.Rt, out.wt, jnp.asarray([logic]), ctl.vehicle)
    np.testing.assert_allclose(np.asarray(out.tau_d), np.asarray(tau_d), rtol=1e-13, atol=1e-13)


def test_a_hybrid_law_has_no_memoryless_torque(hybrid_composition):
    """A hybrid law called as a smooth one (``torque(R, w)``, which keeps no logic) is refused:
    it can only fly with its logic held (``at(logic)``) or in a composition."""
    law = hybrid_composition.attitude
    with pytest.raises(TypeError, match="hybrid attitude law: its torque needs its logic state"):
        law.torque(jnp.eye(3), jnp.zeros(3), hybrid_composition.vehicle)


def test_hybrid_composition_jumps_at_the_attitude_error(hybrid_composition):
    """The jump map of the composition is the AC law's at ``Rt = Rr^T R``; it leaves the PMPC and
    heading states alone and counts the jump. A smooth composition's jump is the identity."""
    ctl, state = hybrid_composition, _far_state()
    z = _hybrid_state(ctl, [0.1, -0.2, 0.3], [0.6, 0.8, 0.0], [0.0], 2.0)
    Rt = ctl(state, z).Rt
    jumping = [q for q in range(ctl.attitude.family_size) if float(ctl.attitude.switch(Rt, jnp.asarray([float(q)]))[1])]
    assert jumping, "no logic value jumps at this attitude error: the test would not see the jump map"
    z = z.replace(logic=jnp.asarray([float(jumping[0])]))
    after = ctl.jump(state, z)
    for part in ("pmpc", "extraction"):
        np.testing.assert_array_equal(np.asarray(after.feedback[part]), np.asarray(z.feedback[part]))
    logic, jumps = ctl.attitude.jump(Rt, z.logic, z.jumps)
    np.testing.assert_array_equal(np.asarray(after.logic), np.asarray(logic))
    assert float(after.logic[0]) != jumping[0] and float(after.jumps) == 3.0
    smooth = v.PositionController(ctl.pmpc, ctl.extraction, PDAttitude(), ctl.vehicle, ctl.target)
    assert not smooth.hybrid
    flow = smooth.initial_state()
    assert smooth.jump(state, flow) is flow


# ============================================================================= the controller interface
class _Complete(v.AbstractController):
    """The smallest complete controller: every abstract member given, no final one touched."""

    vehicle: v.Vehicle
    goal: v.AbstractGoal

    @property
    def hybrid(self):
        return False

    def initial_state(self, state=None):
        return v.ControllerState.make({}, self.goal.initial_state(None if state is None else state.x))

    def __call__(self, state, z):
        raise NotImplementedError

    def jump(self, state, z):
        return z


def test_a_complete_controller_derives_its_final_members_from_its_goal():
    """The final members are the goal's: the set point's target and point, no reference samples
    or description; a tracked reference's start, its point at ``t`` and its description."""
    target = v.Target([1.0, 2.0, -3.0])
    ctl = _Complete(v.Vehicle.paper(), v.HoldSetPoint(target))
    z = ctl.initial_state(_far_state())
    assert ctl.follows_reference is False and ctl.target is target
    np.testing.assert_array_equal(np.asarray(ctl.reference_point(0.5, z)), [1.0, 2.0, -3.0])
    assert ctl.reference_samples(np.linspace(0, 1, 3), z) == {} and ctl.describe_reference() is None
    assert ctl.state_layout() == ()  # nothing flows, no logic: an empty flat state
    circle = v.Circle(np.zeros(3), 2.0, 8.0)
    tracking = _Complete(v.Vehicle.paper(), v.TrackReference(circle))
    zt = tracking.initial_state()
    assert tracking.follows_reference and [(p.name, p.shape) for p in tracking.state_layout()] == [("clock", ())]
    np.testing.assert_allclose(np.asarray(tracking.reference_point(1.5, zt)), np.asarray(circle.position(1.5)))
    np.testing.assert_allclose(np.asarray(tracking.target.position), np.asarray(circle.position(0.0)), atol=1e-15)
    assert tracking.describe_reference()["type"] == "Circle"


@pytest.mark.parametrize("missing", ["hybrid", "initial_state", "jump", "__call__"])
def test_a_controller_missing_an_abstract_member_fails_at_class_creation(missing):
    """Every abstract member of the interface must be given: leaving one out is a TypeError when
    the class is created (not a silent default, not a failure deep inside a run)."""
    body = {k: val for k, val in vars(_Complete).items() if k in ("hybrid", "initial_state", "jump", "__call__")}
    del body[missing]
    body["__annotations__"] = {"vehicle": v.Vehicle, "goal": v.AbstractGoal}
    with pytest.raises(TypeError, match=f"does not implement {missing} of AbstractController"):
        type("Partial", (v.AbstractController,), body)


def test_a_controller_without_a_goal_fails_at_class_creation():
    body = {k: val for k, val in vars(_Complete).items() if k in ("hybrid", "initial_state", "jump", "__call__")}
    body["__annotations__"] = {"vehicle": v.Vehicle}
    with pytest.raises(TypeError, match="does not implement goal of AbstractController"):
        type("Goalless", (v.AbstractController,), body)


@pytest.mark.parametrize("final", ["target", "follows_reference", "reference_point", "describe_reference"])
def test_a_controller_cannot_override_a_final_member(final):
    """The final members come from the goal; a subclass that redefines one (a stale ``target``,
    a ``reference_point`` of its own) is refused when the class is created."""
    with pytest.raises(TypeError, match=f"overrides {final} of AbstractController, which is final"):
        type("Overriding", (_Complete,), {final: property(lambda self: None)})


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            (v.FixedHeadingExtraction(), v.FixedHeadingExtraction(), PDAttitude()),
            "pmpc must be an AbstractPMPC, got FixedHeadingExtraction",
        ),
        (
            (IntegralSaturatedPD(), PDAttitude(), PDAttitude()),
            "extraction must be an AbstractExtraction, got PDAttitude",
        ),
        ((IntegralSaturatedPD(), v.FixedHeadingExtraction(), "PD"), "attitude must be an AbstractAC, got str"),
        (
            (IntegralSaturatedPD(), v.FixedHeadingExtraction(), PDAttitude(), "paper"),
            "vehicle must be a Vehicle, got str",
        ),
        (
            (IntegralSaturatedPD(), v.FixedHeadingExtraction(), PDAttitude(), None, [0.0, 0.0, 0.0]),
            "goal must be a HoldSetPoint, TrackReference or FollowPath \\(or a Target\\), got list",
        ),
    ],
    ids=["pmpc", "extraction", "attitude", "vehicle", "goal"],
)
def test_composition_refuses_a_module_in_the_wrong_slot(args, message):
    with pytest.raises(TypeError, match=f"PositionController {message}"):
        v.PositionController(*args)
