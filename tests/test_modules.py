"""The three modules on their own: the attitude extraction map satisfies Def. 4.3, the nested
saturation law satisfies the bounds of Def. 4.1 (and stabilises the point mass), and the Chaturvedi
stabiliser (gradient form) is the exact gradient of its potential, so that V' = -w.K_w w along the
bare rigid body, which an independent RK4 integration confirms."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation as SciRot

import vtolpc as v
from _support import E3, hat_np, rodrigues_np, rot_z, upward_thrusts
from vtolpc.control.attitude.paper import lyapunov

VEH = v.Vehicle.paper()
Z0 = jnp.zeros(0)


@st.composite
def quaternions(draw):
    q = draw(arrays(np.float64, 4, elements=st.floats(-1, 1)).filter(lambda a: np.linalg.norm(a) > 1e-2))
    return q / np.linalg.norm(q)


rotations = quaternions().map(lambda q: SciRot.from_quat(np.r_[q[1:], q[0]]).as_matrix())
headings = st.floats(-np.pi, np.pi)


# ----------------------------------------------------------------------------- extraction map (Def. 4.3)
@functools.cache
def _extract():
    ex = v.FixedHeadingExtraction()
    return jax.jit(lambda T, x, tgt: ex.reference_attitude(T, x, tgt))


@given(upward_thrusts(), headings, arrays(np.float64, 3, elements=st.floats(-100, 100)))
def test_extraction_points_thrust_axis_along_T(T, psi, x):
    tgt = v.Target(np.zeros(3), rot_z(psi))
    Rr = np.asarray(_extract()(T, x, tgt))
    assert v.is_rotation(Rr, tol=1e-12)
    # (a) |T| Rr e3 = -T
    np.testing.assert_allclose(np.linalg.norm(T) * Rr[:, 2], -T, rtol=1e-12, atol=1e-12 * np.linalg.norm(T))
    # heading law of eq. (12): b1 is normal to R* e2, and never points backwards: b1 . R* e1 = -e3.T/|T x R*e2| > 0
    Rs = rot_z(psi)
    assert abs(Rr[:, 0] @ Rs[:, 1]) < 1e-12
    assert Rr[:, 0] @ Rs[:, 0] > 0
    np.testing.assert_allclose(Rr, np.asarray(v.extract_attitude(T, Rs[:, 1])), atol=0)


@given(headings, st.floats(0.1, 100.0), st.floats(0.1, 50.0))
def test_extraction_hover_gives_target_attitude(psi, mass, g):
    # (b) Rr(-m g e3, x*) = R* for any heading R*, any vehicle
    x_star = np.array([3.0, -1.0, 2.0])
    tgt = v.Target(x_star, rot_z(psi))
    Rr = np.asarray(_extract()(-mass * g * E3, x_star, tgt))
    np.testing.assert_allclose(Rr, rot_z(psi), atol=1e-14)


def test_extraction_is_smooth_up_to_horizontal_thrust():
    ex = v.FixedHeadingExtraction()
    tgt = v.Target(np.zeros(3), rot_z(0.3))
    for T in ([1e3, -1e3, -1e-3], [0.0, 0.0, -1e-6], [5.0, 5.0, -0.01]):
        J = np.asarray(jax.jacfwd(lambda T: ex.reference_attitude(T, jnp.zeros(3), tgt))(jnp.asarray(T)))
        assert np.all(np.isfinite(J))


# ----------------------------------------------------------------------------- saturation
# (XLA on CPU flushes subnormal numbers to zero, so inputs whose s/M is subnormal are left out)
normal_or_zero = st.floats(-1e300, 1e300, allow_subnormal=False).filter(lambda s: s == 0 or abs(s) > 1e-290)


@given(arrays(np.float64, 3, elements=normal_or_zero), arrays(np.float64, 3, elements=st.floats(0.1, 20)))
def test_tanh_saturation_properties(s, M):
    sat = v.TanhSaturation(M)
    out = np.asarray(sat(s))
    assert np.all(np.abs(out) <= M)
    assert np.all(out * s >= 0) and np.all((out != 0) | (s == 0))
    np.testing.assert_array_equal(np.asarray(sat(-s)), -out)  # odd
    np.testing.assert_allclose(np.asarray(jax.jacfwd(sat)(jnp.zeros(3))), np.eye(3), atol=1e-15)  # sigma'(0) = I
    np.testing.assert_allclose(np.asarray(sat.scaled(0.5).bound), 0.5 * M)


# ----------------------------------------------------------------------------- nested saturation (eq. 9)
big = st.floats(-1e300, 1e300, allow_nan=False, allow_infinity=False)
moderate = st.floats(-1e3, 1e3)


@functools.cache
def _thrust(pmpc_gains):
    K1, K2, K3, lam, M = pmpc_gains
    pm = v.NestedSaturation(K1, K2, K3, lam, v.TanhSaturation(M))
    return pm, jax.jit(lambda xt, vv: pm.thrust(xt, vv, Z0, VEH))


gains = st.tuples(st.floats(0.1, 10), st.floats(0.01, 5), st.floats(0.01, 5), st.floats(0.05, 5), st.floats(0.5, 9.5))


@given(
    st.one_of(arrays(np.float64, 3, elements=big), arrays(np.float64, 3, elements=moderate)),
    st.one_of(arrays(np.float64, 3, elements=big), arrays(np.float64, 3, elements=moderate)),
    st.one_of(st.just((2.0, 0.4, 0.2, 0.4, 5.0)), gains),
)
@settings(max_examples=150)
def test_nested_saturation_thrust_is_bounded_and_points_up(xt, vel, g):
    pm, thrust = _thrust(g)
    m, grav, M = float(VEH.mass), float(VEH.gravity), g[4]
    T = np.asarray(thrust(xt, vel))
    assert np.all(np.isfinite(T)), (xt, vel, T)
    # e3 . Td <= -m (g - M3) < 0 : the thrust always has an upward component (Def. 4.1 (1))
    assert T[2] <= -m * (grav - M) * (1 - 1e-12)
    assert T[2] >= -m * (grav + M) * (1 + 1e-12)
    assert np.all(np.abs(T[:2]) <= m * M * (1 + 1e-12))
    assert np.linalg.norm(T) <= m * np.sqrt(2 * M**2 + (grav + M) ** 2) * (1 + 1e-12)


def test_nested_saturation_hover_and_linearisation():
    pm = v.NestedSaturation(K1=[2.0, 1.5, 1.0], K2=[0.4, 0.3, 0.2], K3=[0.2, 0.1, 0.3], lam=0.4)
    m, g = float(VEH.mass), float(VEH.gravity)
    assert pm.integral_dim == 0 and pm.initial_integral_state().shape == (0,)
    np.testing.assert_array_equal(np.asarray(pm.integral_rate(jnp.ones(3), jnp.ones(3), Z0, VEH)), np.zeros(0))
    np.testing.assert_allclose(np.asarray(pm.thrust(jnp.zeros(3), jnp.zeros(3), Z0, VEH)), -m * g * E3, atol=0)
    # sigma'(0) = I: Td ~ -m g e3 - m (K2 xt + (K1 + K3) v) near the set point
    dx = np.asarray(jax.jacfwd(lambda xt: pm.thrust(xt, jnp.zeros(3), Z0, VEH))(jnp.zeros(3)))
    dv = np.asarray(jax.jacfwd(lambda vv: pm.thrust(jnp.zeros(3), vv, Z0, VEH))(jnp.zeros(3)))
    np.testing.assert_allclose(dx, -m * np.diag([0.4, 0.3, 0.2]), atol=1e-14)
    np.testing.assert_allclose(dv, -m * np.diag([2.2, 1.6, 1.3]), atol=1e-14)
    # the law uses the vehicle it is given (the controller's nominal mass)
    heavy = v.Vehicle(3.0, np.eye(3))
    np.testing.assert_allclose(
        np.asarray(pm.thrust(jnp.ones(3), jnp.ones(3), Z0, heavy)),
        1.5 * np.asarray(pm.thrust(jnp.ones(3), jnp.ones(3), Z0, VEH)),
    )


def test_nested_saturation_stabilises_the_point_mass_globally():
    """Def. 4.1 (2): x' = v, m v' = m g e3 + Td(x, v) converges to (0, 0) from far away."""
    pm = v.NestedSaturation()
    m, g = float(VEH.mass), float(VEH.gravity)

    def f(y):
        return jnp.concatenate([y[3:], g * E3 + pm.thrust(y[:3], y[3:], Z0, VEH) / m])

    @jax.jit
    def final(y0):
        h = 0.01

        def step(y, _):
            k1 = f(y)
            k2 = f(y + h / 2 * k1)
            k3 = f(y + h / 2 * k2)
            k4 = f(y + h * k3)
            return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

        return jax.lax.scan(step, y0, None, length=10000)[0]  # 100 s

    starts = [
        [1, 1, 1, 0, 0, 0],
        [20, -30, 10, 5, 5, -5],
        [-3, 2, 1, 10, 10, 10],
        [0, 0, -40, 0, 0, 15],  # 40 m up, falling
        [30, 30, 30, -10, 0, 10],
    ]
    for y0 in starts:
        yT = np.asarray(final(jnp.asarray(y0, dtype=float)))
        assert np.linalg.norm(yT) < 1e-3, (y0, yT)


# ----------------------------------------------------------------------------- Chaturvedi stabiliser (eq. 13)
def _grad_term(R, a):
    """sum_i a_i (R^T e_i) x e_i, written independently of the library."""
    return sum(a[i] * np.cross(R[i, :], np.eye(3)[i]) for i in range(3))


@given(rotations, arrays(np.float64, 3, elements=st.floats(-2, 2)))
def test_gradient_form_is_riemannian_gradient_of_potential(R, xi):
    a = np.array([0.9, 1.0, 1.1])
    K_R = np.array([[3.0, 0.5, 0.0], [0.5, 2.0, 0.2], [0.0, 0.2, 1.0]])  # SPD, not scalar
    ac = v.ChaturvediAttitude(K_R=K_R, K_w=8.0, a=a)
    # dU(R)[R hat(xi)] = d/ds U(R exp(s hat xi)) at s = 0, by forward-mode autodiff
    _, dU = jax.jvp(ac.potential, (jnp.asarray(R),), (jnp.asarray(R @ hat_np(xi)),))
    G = _grad_term(R, a)
    assert float(dU) == pytest.approx(xi @ G, abs=1e-12)
    # ... and by a finite difference along the exponential curve
    h = 1e-5
    fd = (float(ac.potential(R @ rodrigues_np(h * xi))) - float(ac.potential(R @ rodrigues_np(-h * xi)))) / (2 * h)
    assert fd == pytest.approx(xi @ G, abs=1e-8)
    # tau_d(R, 0) = -K_R grad U ; tau_d is affine in w with slope -K_w
    tau0 = np.asarray(ac.torque(jnp.asarray(R), jnp.zeros(3), VEH))
    np.testing.assert_allclose(tau0, -K_R @ G, atol=1e-12)
    np.testing.assert_allclose(np.asarray(ac.torque(jnp.asarray(R), jnp.asarray(xi), VEH)), tau0 - 8.0 * xi, atol=1e-12)


@given(rotations)
def test_potential_is_positive_away_from_identity(R):
    ac = v.ChaturvediAttitude()
    U = float(ac.potential(jnp.asarray(R)))
    assert U == pytest.approx(np.sum([0.9, 1.0, 1.1] * (1 - np.diag(R))), abs=1e-14)
    assert U >= 0.0
    if v.geodesic_angle(R) > 1e-3:
        assert U > 0.0
    assert float(ac.potential(jnp.eye(3))) == 0.0
    np.testing.assert_allclose(np.asarray(ac.torque(jnp.eye(3), jnp.zeros(3), VEH)), np.zeros(3), atol=0)


def test_printed_form_agrees_to_first_order_but_is_not_the_gradient():
    grad, printed = v.ChaturvediAttitude(), v.ChaturvediAttitude(form="printed")
    axis = np.array([0.3, -0.8, 0.52]) / np.linalg.norm([0.3, -0.8, 0.52])
    diffs = []
    for angle in (1e-2, 5e-3, 2.5e-3):
        R = jnp.asarray(rodrigues_np(angle * axis))
        d = np.asarray(grad.torque(R, jnp.zeros(3), VEH)) - np.asarray(printed.torque(R, jnp.zeros(3), VEH))
        diffs.append(np.linalg.norm(d))
    # the difference is O(angle^2): it shrinks 4x when the angle halves (first-order agreement)
    assert 3.5 < diffs[0] / diffs[1] < 4.5 and 3.5 < diffs[1] / diffs[2] < 4.5
    # the printed form: -K_R sum a_i e_i x (R e_i) - K_w w, independently
    R = rodrigues_np(1.5 * axis)
    a = np.array([0.9, 1.0, 1.1])
    expected = -200 * sum(a[i] * np.cross(np.eye(3)[i], R[:, i]) for i in range(3))
    np.testing.assert_allclose(np.asarray(printed.torque(jnp.asarray(R), jnp.zeros(3), VEH)), expected, atol=1e-12)
    assert np.linalg.norm(expected - (-200 * _grad_term(R, a))) > 1.0  # really different at large angles


def _lyapunov_rate(ac, J, R, w):
    """dV/dt along R' = R hat(w), J w' + w x J w = tau_d(R, w), by autodiff, of the library's
    ``V = K_R U + w.Jw/2`` (``lyapunov``; a scalar ``K_R``)."""
    Jinv = jnp.linalg.inv(J)

    def V(R, w):
        return lyapunov(ac, R, w, J)

    w_dot = Jinv @ (ac.torque(R, w, VEH) - jnp.cross(w, J @ w))
    return jax.jvp(V, (R, w), (R @ v.hat(w), w_dot))[1]


@st.composite
def spd(draw, lo, hi):
    L = draw(arrays(np.float64, (3, 3), elements=st.floats(-1, 1)))
    return L @ L.T + draw(st.floats(lo, hi)) * np.eye(3)


@st.composite
def distinct_weights(draw):
    a = draw(
        st.lists(st.floats(0.3, 2.0), min_size=3, max_size=3).filter(
            lambda a: np.min(np.abs(np.subtract.outer(a, a)) + 9 * np.eye(3)) > 0.05
        )
    )
    return np.array(a)


@given(
    rotations,
    arrays(np.float64, 3, elements=st.floats(-3, 3)),
    st.floats(1, 300),
    spd(0.5, 10),
    distinct_weights(),
    spd(0.3, 2),
)
def test_lyapunov_rate_identity_pointwise(R, w, K_R, K_w, a, J):
    """V' = -w . K_w w exactly for the gradient form and scalar K_R (the eq. (13) erratum, docs/derivations.md)."""
    ac = v.ChaturvediAttitude(K_R=K_R, K_w=K_w, a=a)
    dV = float(_lyapunov_rate(ac, jnp.asarray(J), jnp.asarray(R), jnp.asarray(w)))
    assert dV == pytest.approx(-w @ K_w @ w, abs=1e-9 * (1 + K_R + w @ K_w @ w))


def test_printed_form_breaks_the_lyapunov_identity():
    ac = v.ChaturvediAttitude(form="printed")
    R = jnp.asarray(rodrigues_np(np.array([1.2, -0.7, 0.4])))
    w = jnp.array([0.5, -1.0, 0.3])
    dV = float(_lyapunov_rate(ac, jnp.asarray(VEH.inertia), R, w))
    assert abs(dV + 8.0 * float(w @ w)) > 1.0


# --- the bare rigid body under tau_d, integrated by an RK4 of the test's own (R as 9 entries)
_RB_DT, _RB_STEPS = 5e-4, 6000  # 3 s


@jax.jit
def _rigid_body_energy(ac, J, K_R, R0, w0):
    """V along the trajectory and the dissipated energy E = int w.K_w w, integrated alongside."""
    Jinv = jnp.linalg.inv(J)

    def f(y):
        R, w = y[:9].reshape(3, 3), y[9:12]
        tau = ac.torque(R, w, VEH)
        return jnp.concatenate([(R @ v.hat(w)).ravel(), Jinv @ (tau - jnp.cross(w, J @ w)), (w @ ac.K_w @ w)[None]])

    def V(y):
        R, w = y[:9].reshape(3, 3), y[9:12]
        return K_R * ac.potential(R) + 0.5 * w @ J @ w

    h = _RB_DT

    def step(y, _):
        k1 = f(y)
        k2 = f(y + h / 2 * k1)
        k3 = f(y + h / 2 * k2)
        k4 = f(y + h * k3)
        y1 = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return y1, (V(y1), y1[12])

    y0 = jnp.concatenate([R0.ravel(), w0, jnp.zeros(1)])
    _, (Vs, E) = jax.lax.scan(step, y0, None, length=_RB_STEPS)
    return jnp.concatenate([V(y0)[None], Vs]), jnp.concatenate([jnp.zeros(1), E])


@given(
    rotations,
    arrays(np.float64, 3, elements=st.floats(-3, 3)),
    st.floats(1, 300),
    spd(0.5, 10),
    distinct_weights(),
    spd(0.5, 2),
)
@settings(max_examples=25)
def test_lyapunov_decreases_along_simulated_rigid_body(R0, w0, K_R, K_w, a, J):
    ac = v.ChaturvediAttitude(K_R=K_R, K_w=K_w, a=a)
    # not an equilibrium (w = 0 at a critical point of U: I or one of the three half-turn saddles)
    assume(np.linalg.norm(w0) > 1e-3 or np.linalg.norm(_grad_term(R0, a)) > 1e-3)
    Vs, E = (np.asarray(o) for o in _rigid_body_energy(ac, jnp.asarray(J), K_R, jnp.asarray(R0), jnp.asarray(w0)))
    V0 = Vs[0]
    # never increases (beyond RK4 error, tiny at h = 0.5 ms) ...
    assert np.max(np.diff(Vs)) <= 1e-9 * V0
    # ... follows V(t) = V(0) - int_0^t w.K_w w exactly (both integrated by the same RK4) ...
    np.testing.assert_allclose(Vs + E, V0, rtol=0, atol=1e-8 * V0)
    # ... and decreases overall
    assert Vs[-1] < V0 * (1 - 1e-6)


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_distinct_weights_tolerance_is_relative(scale):
    """Whether two weights count as equal does not depend on the units of ``a``: the same relative
    gap is refused (or accepted) at every scale."""
    with pytest.raises(ValueError, match="distinct"):
        v.ChaturvediAttitude(a=scale * np.array([1.0, 1.0 + 1e-13, 2.0]))
    v.ChaturvediAttitude(a=scale * np.array([1.0, 1.0 + 1e-9, 2.0]))


@settings(max_examples=20)
@given(arrays(np.float64, 3, elements=st.floats(-20, 20)), arrays(np.float64, 3, elements=st.floats(-20, 20)))
def test_saturated_pd_thrust_is_its_formula(xt, vel):
    """``Td = -m g e3 - m sigma(Kp xt + Kd v)`` with distinct gains per axis, against the formula in NumPy."""
    veh = v.Vehicle(1.7, np.diag([0.02, 0.03, 0.04]))
    Kp, Kd = np.array([0.5, 1.0, 2.0]), np.array([1.5, 2.5, 3.0])
    law = v.SaturatedPD(Kp=Kp, Kd=Kd)
    s = Kp * xt + Kd * vel
    want = -veh.mass * (veh.gravity * E3 + np.asarray(law.saturation(jnp.asarray(s))))
    np.testing.assert_allclose(
        law.thrust(jnp.asarray(xt), jnp.asarray(vel), jnp.zeros(0), veh), want, rtol=1e-12, atol=1e-12
    )


def test_the_hover_authority_method_checks_the_documented_default_mass_range():
    """``law.check_hover_authority(vehicle)`` covers ``rho`` in [0.8, 1.25], as the function does."""
    law, veh = v.NestedSaturation(), v.Vehicle.paper()
    ratios = [e.mass_ratio for e in law.check_hover_authority(veh, raise_on_failure=False)]
    assert min(ratios) == pytest.approx(0.8) and max(ratios) == pytest.approx(1.25)
    assert ratios == [e.mass_ratio for e in v.check_hover_authority(law, veh, raise_on_failure=False)]


def test_saturated_pd_defaults_put_a_double_pole_at_minus_one():
    """The documented defaults ``Kp = 1, Kd = 2``: every axis's linearisation
    ``s^2 + Kd s + Kp`` has its double root at -1 (critically damped, time constant 1 s)."""
    law = v.SaturatedPD()
    for kp, kd in zip(np.asarray(law.Kp).reshape(-1), np.asarray(law.Kd).reshape(-1)):
        np.testing.assert_allclose(np.roots([1.0, kd, kp]), [-1.0, -1.0], atol=1e-7)


@settings(max_examples=30)
@given(st.floats(0.0, 50.0), st.floats(0.0, 50.0))
def test_an_authority_level_reports_its_margin_and_shortfall(needed, available):
    """``margin = available - needed``, ``shortfall = max(0, needed - available)``, and the level
    is ``ok`` exactly when it can output strictly more than is needed."""
    from vtolpc.control.pmpc.authority import AuthorityLevel

    level = AuthorityLevel("lam1 M3", needed, available)
    assert level.margin == pytest.approx(available - needed)
    assert level.shortfall == pytest.approx(max(0.0, needed - available))
    assert level.ok == (needed < available)


class _NoHoverAnalysis(v.AbstractPMPC):
    """A PMPC law with only its thrust: no hover-authority analysis."""

    def thrust(self, xt, vv, z, vehicle):
        return -vehicle.mass * (vehicle.gravity * jnp.array([0.0, 0.0, 1.0]) + xt + vv)


def test_a_law_without_the_hover_analysis_says_so():
    with pytest.raises(NotImplementedError, match="_NoHoverAnalysis does not implement the hover-authority analysis"):
        _NoHoverAnalysis().check_hover_authority(v.Vehicle.paper())


class _StatefulExtraction(v.AbstractExtraction):
    """An extraction map with a two-entry state and no state rule of its own: the defaults."""

    @property
    def state_dim(self):
        return 2

    def reference_attitude(self, thrust, x, target, state=None):
        return v.FixedHeadingExtraction().reference_attitude(thrust, x, target)


def test_an_extraction_state_starts_at_zero_and_stays_there_by_default():
    """Without its own rules a map's state starts at zeros and has rate zero, in the dtype of the
    attitude it is differentiated along."""
    ext = _StatefulExtraction()
    np.testing.assert_array_equal(np.asarray(ext.initial_state(v.Target(), np.eye(3))), [0.0, 0.0])
    R = jnp.eye(3, dtype=jnp.float32)
    rate = ext.state_rate(jnp.ones(2, jnp.float32), R, v.Target())
    assert rate.dtype == jnp.float32 and rate.shape == (2,) and not np.any(np.asarray(rate))
