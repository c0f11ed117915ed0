"""The heading-hold extraction map: an extraction map with its own state.

``HeadingHoldExtraction`` carries a horizontal heading ``h`` with ``h' = k_h P_h(b1_h)`` and gives
eq. (12) with ``b1d ∝ h``. Checked here:

* Def. 4.3 (a) for every thrust with an upward component and every ``h``, (b) at ``h ∝ R* e1``;
  ``b1d`` keeps the heading of ``h``; first and second derivatives finite on the whole domain;
* the state's rate: tangent to the circle ``|h| = const``, zero when ``b1`` is aligned with ``h``
  or vertical, of magnitude ``k_h |b1_h| sin(angle)`` (closed form);
* along a closed-loop run with this map the error obeys eq. (8) and ``wr, wr'`` are the time
  derivatives of the logged ``Rr`` (central differences, the tolerances of test_controller.py);
* the point of it: from a hover with a 60 deg yaw and a position error, the vehicle reaches the
  set point and keeps its yaw, while eq. (12) turns it back to ``R*``;
* the composition's internal state is the PMPC state ``z.feedback["pmpc"]`` and ``h`` as
  ``z.feedback["extraction"]``; float32 stays float32.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import vtolpc as v
from _support import E3, assert_eq8, eq8_residuals, rodrigues_np, rot_z, upward_thrusts
from vtolpc.control import HeadingHoldExtraction
from vtolpc.control.registry import EXTRACTION_MAPS, build_extraction
from vtolpc.sim.batch import cast_floats
from vtolpc.sim.spec import Timing

VEH = v.Vehicle.paper()
YAW0 = np.radians(60.0)
T_RUN, DT_RUN = 25.0, 1e-3


def _tgt(p, R):
    """A Target built from traced arrays (the constructor validates with NumPy)."""
    t = object.__new__(v.Target)
    object.__setattr__(t, "position", p)
    object.__setattr__(t, "attitude", R)
    return t


def _heading(angle, scale=1.0):
    return scale * np.array([np.cos(angle), np.sin(angle), 0.0])


@pytest.fixture(scope="module")
def fns():
    ex = HeadingHoldExtraction(k_h=0.7)
    f = lambda T, x, h, p, R: ex.reference_attitude(T, x, _tgt(p, R), h)  # noqa: E731
    rate = lambda h, R, p, Rs: ex.state_rate(h, R, _tgt(p, Rs))  # noqa: E731
    jac = jax.jacfwd(f, argnums=(0, 1, 2))
    hess = jax.jacfwd(jax.jacfwd(f, argnums=(0, 1, 2)), argnums=(0, 1, 2))
    drate = jax.jacfwd(jax.jacfwd(rate, argnums=(0, 1)), argnums=(0, 1))
    return ex, jax.jit(f), jax.jit(jac), jax.jit(hess), jax.jit(rate), jax.jit(drate)


@given(
    T=upward_thrusts(),
    x=arrays(np.float64, 3, elements=st.floats(-100, 100)),
    angle=st.floats(-np.pi, np.pi),
    scale=st.floats(1e-2, 1e2),
    psi=st.floats(-np.pi, np.pi),
    phi=arrays(np.float64, 3, elements=st.floats(-3.1, 3.1)),
)
def test_definition_4_3_a_heading_and_smoothness(fns, T, x, angle, scale, psi, phi):
    _, f, jac, hess, rate, drate = fns
    h, Rs, R = _heading(angle, scale), rot_z(psi), rodrigues_np(phi)
    Rr = np.asarray(f(T, x, h, np.zeros(3), Rs))
    assert v.is_rotation(Rr, tol=1e-11)
    # (a) |T| Rr e3 = -T, whatever h
    np.testing.assert_allclose(np.linalg.norm(T) * Rr[:, 2], -T, rtol=1e-11, atol=1e-11 * np.linalg.norm(T))
    # b1d is h turned about the horizontal axis e3 x h only: its horizontal part points along h
    b1h = Rr[:2, 0]
    assert abs(b1h[0] * h[1] - b1h[1] * h[0]) <= 1e-9 * scale and b1h @ h[:2] > 0
    # smooth on the domain: first and second derivatives in (T, x, h), and of the rate in (h, R), finite
    leaves = jax.tree_util.tree_leaves(
        (jac(T, x, h, np.zeros(3), Rs), hess(T, x, h, np.zeros(3), Rs), drate(h, R, np.zeros(3), Rs))
    )
    for d in leaves:
        assert np.all(np.isfinite(np.asarray(d)))


@given(
    xs=arrays(np.float64, 3, elements=st.floats(-100, 100)),
    psi=st.floats(-np.pi, np.pi),
    scale=st.floats(1e-2, 1e2),
    mass=st.floats(0.1, 20),
    g=st.floats(1.0, 20.0),
)
def test_definition_4_3_b_at_h_along_target_heading(fns, xs, psi, scale, mass, g):
    _, f, *_ = fns
    Rs = rot_z(psi)
    Rr = np.asarray(f(-mass * g * E3, xs, scale * Rs[:, 0], xs, Rs))
    np.testing.assert_allclose(Rr, Rs, atol=1e-12)
    # and any other heading gives that heading at hover, not R* (the map holds h)
    other = rot_z(psi + 1.0)
    np.testing.assert_allclose(np.asarray(f(-mass * g * E3, xs, other[:, 0], xs, Rs)), other, atol=1e-12)


@given(
    angle=st.floats(-np.pi, np.pi), phi=arrays(np.float64, 3, elements=st.floats(-3.1, 3.1)), scale=st.floats(0.1, 10.0)
)
def test_state_rate_is_the_tangent_projection(fns, angle, phi, scale):
    ex, _, _, _, rate, _ = fns
    h, R = _heading(angle, scale), rodrigues_np(phi)
    hd = np.asarray(rate(h, R, np.zeros(3), np.eye(3)))
    b1h = np.array([R[0, 0], R[1, 0], 0.0])
    k = float(ex.k_h)
    # |h| is conserved (h . h' = 0), h' is horizontal, and |h'| = k_h |b1_h| |sin(angle(b1_h, h))|
    assert abs(hd @ h) <= 1e-12 * (1 + scale)
    assert hd[2] == 0.0
    sin = np.cross(b1h, h / scale)[2] / max(np.linalg.norm(b1h), 1e-300)
    np.testing.assert_allclose(np.linalg.norm(hd), k * np.linalg.norm(b1h) * abs(sin), rtol=1e-9, atol=1e-12)
    # it turns h toward b1_h: d/dt of the cross product e3 . (h x b1_h) / |h| has the sign of -sin
    assert np.cross(h, hd)[2] * np.cross(h, b1h)[2] >= 0


def test_state_rate_vanishes_when_aligned_or_vertical(fns):
    ex, _, _, _, rate, _ = fns
    for psi in (0.3, -2.0):
        R = rot_z(psi) @ rodrigues_np([0.4, -0.2, 0.0])  # tilted, horizontal part of b1 along psi
        h = np.array([R[0, 0], R[1, 0], 0.0]) * 3.0
        np.testing.assert_allclose(np.asarray(rate(h, R, np.zeros(3), np.eye(3))), 0.0, atol=1e-15)
    # b1 vertical (pitched 90 deg): no horizontal heading to follow, h is held
    R = rodrigues_np([0.0, np.pi / 2, 0.0])
    np.testing.assert_allclose(np.asarray(rate(_heading(1.0), R, np.zeros(3), np.eye(3))), 0.0, atol=1e-15)


def test_initial_state_and_validation():
    tgt = v.Target(np.zeros(3), rot_z(0.5))
    ex = HeadingHoldExtraction()
    assert ex.state_dim == 3 and isinstance(build_extraction("heading-hold"), HeadingHoldExtraction)
    assert "heading-hold" in EXTRACTION_MAPS
    # no attitude known: R* e1; known: the horizontal heading of the initial b1 (unit); b1 vertical: R* e1
    np.testing.assert_allclose(np.asarray(ex.initial_state(tgt)), rot_z(0.5)[:, 0], atol=1e-15)
    R0 = rot_z(1.2) @ rodrigues_np([0.0, 0.7, 0.0])
    np.testing.assert_allclose(np.asarray(ex.initial_state(tgt, R0)), _heading(1.2), atol=1e-12)
    np.testing.assert_allclose(
        np.asarray(ex.initial_state(tgt, rodrigues_np([0.0, np.pi / 2, 0.0]))), rot_z(0.5)[:, 0], atol=1e-12
    )
    fixed = HeadingHoldExtraction(initial_heading=[0.0, -2.0, 5.0])
    np.testing.assert_allclose(np.asarray(fixed.initial_state(tgt, R0)), [0.0, -1.0, 0.0], atol=1e-15)
    # the composition's state: the PMPC state and h, by name
    ctl = v.PositionController(v.NestedSaturationIntegral(), ex, v.ChaturvediAttitude(), VEH, tgt)
    z0 = ctl.initial_state(v.State(np.zeros(3), np.zeros(3), R0, np.zeros(3)))
    assert set(z0.feedback) == {"pmpc", "extraction"} and z0.goal == {} and not z0.hybrid
    np.testing.assert_array_equal(np.asarray(z0.feedback["pmpc"]), np.zeros(3))
    np.testing.assert_allclose(np.asarray(z0.feedback["extraction"]), _heading(1.2), atol=1e-12)
    assert sum(p.size for p in ctl.state_layout()) == 6
    # no attitude known: h starts at R* e1
    np.testing.assert_allclose(np.asarray(ctl.initial_state().feedback["extraction"]), rot_z(0.5)[:, 0], atol=1e-15)
    with pytest.raises(ValueError, match="HeadingHoldExtraction k_h"):
        HeadingHoldExtraction(k_h=0.0)
    with pytest.raises(ValueError, match="initial_heading must have a horizontal part"):
        HeadingHoldExtraction(initial_heading=[0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="initial_heading"):
        HeadingHoldExtraction(initial_heading=[1.0, np.nan, 0.0])


def test_float32_controller_stays_float32():
    """No float64 constant in the traced code: a float32 controller and state give float32 outputs."""
    ctl = v.PositionController(
        v.NestedSaturationIntegral(), HeadingHoldExtraction(), v.ChaturvediAttitude(), VEH, v.Target()
    )
    ctl32 = cast_floats(ctl, jnp.float32)
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    state = v.State(
        f32([1.0, -0.5, 0.3]), f32([0.2, 0.1, -0.3]), f32(rodrigues_np([0.3, -0.2, 1.0])), f32([0.5, -0.4, 0.3])
    )
    parts = {"pmpc": [0.1, 0.0, -0.1], "extraction": _heading(0.4)}
    z = v.ControllerState.make(parts, dtype=jnp.float32)
    f = jax.jit(lambda c, s, zz: c(s, zz))
    out = f(ctl32, state, z)
    z64 = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float64), z)
    ref = f(ctl, v.State(*(jnp.asarray(a, jnp.float64) for a in state)), z64)
    assert set(out.z_dot.feedback) == {"pmpc", "extraction"}
    for name, a, b in zip(out._fields, out, ref):
        leaves_a, leaves_b = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
        assert len(leaves_a) == len(leaves_b) > 0, name
        for la, lb in zip(leaves_a, leaves_b):
            assert la.dtype == jnp.float32, name
            np.testing.assert_allclose(
                np.asarray(la), np.asarray(lb), rtol=2e-3, atol=2e-3 * (1 + np.abs(np.asarray(lb)).max()), err_msg=name
            )


# ----------------------------------------------------------------------------- closed loop
def _controller(extraction):
    return v.PositionController(v.NestedSaturation(), extraction, v.ChaturvediAttitude(), VEH, v.Target())


def _yaw_deg(R):
    return np.degrees(np.arctan2(R[:, 1, 0], R[:, 0, 0]))


INITIAL = v.State(np.array([1.0, 1.0, 1.0]), np.zeros(3), rot_z(YAW0), np.zeros(3))


@pytest.fixture(scope="module")
def held_run():
    """Hover 1.7 m from x* = 0 with a 60 deg yaw (R* = I); heading hold; 25 s at dt = 1 ms."""
    ctl = _controller(HeadingHoldExtraction())
    return ctl, v.simulate(ctl, INITIAL, timing=Timing(t_final=T_RUN, dt=DT_RUN))


def test_eq8_and_the_heading_state_along_a_heading_hold_run(held_run):
    ctl, traj = held_run
    assert_eq8(traj, ctl.vehicle.inertia, DT_RUN)
    # the run exercises the state: h moves while the attitude error is non-zero, so wr' includes h''
    h = traj.z.feedback["extraction"]
    assert np.ptp(np.degrees(np.arctan2(h[:, 1], h[:, 0]))) > 1e-3
    # and the tolerances are small against the signals they check (as in test_controller.py)
    for name, (_, tol, scale) in eq8_residuals(traj, ctl.vehicle.inertia, DT_RUN).items():
        assert np.max(tol) < 1e-3 * max(scale, 1e-3), name
    # the internal state is logged and follows its own rate
    np.testing.assert_allclose(h[0], _heading(YAW0), atol=1e-15)  # starts at the vehicle's heading
    assert traj.z.feedback["pmpc"].shape == (len(traj), 0)  # eq. (9): no PMPC state
    # |h| = 1 is conserved by the continuous flow (RK4 error only)
    assert np.abs(np.linalg.norm(h, axis=1) - 1.0).max() < 1e-9
    # h' = k_h P_h(b1_h) with the logged R: central differences of the logged h
    b1h = traj.R[:, :, 0] * [1.0, 1.0, 0.0]
    rate = float(ctl.extraction.k_h) * (
        b1h - np.einsum("ni,ni->n", b1h, h)[:, None] / np.einsum("ni,ni->n", h, h)[:, None] * h
    )
    fd = (h[2:] - h[:-2]) / (2 * DT_RUN)
    assert np.abs(fd - rate[1:-1]).max() < 1e-6 * (1 + np.abs(rate).max())


def test_heading_hold_keeps_the_yaw_while_eq12_turns_back(held_run):
    _, traj = held_run
    err = traj.position_error()
    yaw = _yaw_deg(traj.R)
    assert err[-1] < 0.02  # reached the set point (from 1.73 m)
    assert np.abs(yaw - 60.0).max() < 0.1  # and held its yaw all along
    fixed = v.simulate(_controller(v.FixedHeadingExtraction()), INITIAL, timing=Timing(t_final=10.0, dt=5e-3))
    yaw_f = _yaw_deg(fixed.R)
    assert abs(yaw_f[-1]) < 0.1 and abs(yaw_f[0] - 60.0) < 1e-9  # eq. (12) turns to R* = I


@pytest.mark.parametrize(("b1x", "measured"), [(1e-3, False), (0.0010000000000000002, True)])
def test_the_measured_heading_needs_a_horizontal_x_axis_longer_than_1e_3(b1x, measured):
    """The heading starts from the measurement when the body x axis has a horizontal part of
    length above 1e-3 (``|b1h|^2 > 1e-6``, the boundary excluded: ``0.001**2 == 1e-6`` exactly),
    else from the target's heading."""
    c = np.sqrt(1.0 - b1x**2)
    R = np.array([[b1x, 0.0, -c], [0.0, 1.0, 0.0], [c, 0.0, b1x]])  # columns b1, e2, b1 x e2
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    target = v.Target([0.0, 0.0, -1.0], rot_z(0.5))
    h = np.asarray(HeadingHoldExtraction().initial_state(target, R))
    want = [1.0, 0.0, 0.0] if measured else [np.cos(0.5), np.sin(0.5), 0.0]
    np.testing.assert_allclose(h, want, atol=1e-12)
