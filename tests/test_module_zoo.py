"""Interchangeable modules: more AC laws, extraction maps and position laws.

* every AC law makes the bare rigid-body error dynamics (eq. 8) converge from random attitudes,
  except its documented equilibria at 180 deg, where it stays;
* every extraction map satisfies Def. 4.3 (a) and (b) on random inputs (a map with a state, e.g.
  heading-hold, at its initial state ``h = R* e1``; see test_heading_hold.py for every ``h``), and
  its first and second derivatives (what the composition's ``Rr'``, ``Rr''`` need) are finite on the domain;
* the saturated PD is class PMPC (bounded, upward thrust), the linear PD is not and says so;
* every registered composition builds and evaluates with no other change.
"""

from __future__ import annotations

import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import vtolpc as v
from _support import hat_np, rodrigues_np, rot_z, upward_thrusts
from vtolpc.analysis import build_comparison_controller
from vtolpc.control import (
    LeeAttitude,
    LinearPD,
    OutsideClassWarning,
    QuaternionAttitude,
    SaturatedPD,
    TargetFacingExtraction,
)
from vtolpc.control.attitude.hybrid import AbstractHybridAC
from vtolpc.control.registry import (
    ATTITUDE_LAWS,
    CONTROLLERS,
    EXTRACTION_MAPS,
    build_attitude,
    build_extraction,
    build_position_law,
    controller_kind,
)
from vtolpc.sim.integrate import rkmk4_step

VEH = v.Vehicle.paper()
J_ODD = v.Vehicle(2.0, np.diag([1.0, 1.5, 2.2]))  # a non-spherical body for the rigid-body runs


# ----------------------------------------------------------------------------- AC laws
@functools.cache
def _bare_rigid_body(name: str, n_steps: int, dt: float, vehicle=J_ODD):
    """Batched simulation of R' = R hat(w), J w' + w x J w = tau_d(R, w) (eq. 8) on SO(3).

    A hybrid law flies as the loop flies it: its logic starts at ``initial_logic_at(R(0))``, its
    jump map acts at the start of every step and the step flows with the logic held (``at``)."""
    ac = build_attitude(name)
    J, Jinv = vehicle.inertia, vehicle.inertia_inv
    hybrid = isinstance(ac, AbstractHybridAC)

    def one(R0, w0):
        def step(c, _):
            R, y, logic = c
            law = ac
            if hybrid:
                logic, _ = ac.jump(R, logic, jnp.zeros(()))
                law = ac.at(logic)

            def field(RR, yy):
                (w,) = yy
                tau = law.torque(RR, w, vehicle)
                return w, (Jinv @ (tau - jnp.cross(w, J @ w)),), None

            R1, y1, _ = rkmk4_step(field, R, y, dt)
            return (R1, y1, logic), None

        logic0 = jnp.asarray(ac.initial_logic_at(R0) if hybrid else jnp.zeros(0), R0.dtype)
        (R, (w,), _), _ = jax.lax.scan(step, (R0, (w0,), logic0), None, length=n_steps)
        return R, w

    return jax.jit(jax.vmap(one))


@pytest.mark.parametrize("name", list(ATTITUDE_LAWS))
def test_ac_law_stabilises_bare_rigid_body_from_random_attitudes(name):
    if isinstance(build_attitude(name), AbstractHybridAC):  # no memoryless torque: it needs its logic
        with pytest.raises(TypeError, match="hybrid attitude law"):
            build_attitude(name).torque(jnp.eye(3), jnp.zeros(3), J_ODD)
    rng = np.random.default_rng(6)
    n = 24
    R0 = np.asarray(v.random_rotation(jax.random.PRNGKey(6), (n,)))
    w0 = rng.uniform(-2.0, 2.0, size=(n, 3))
    R, w = _bare_rigid_body(name, 2400, 0.005)(jnp.asarray(R0), jnp.asarray(w0))  # 12 s
    angle = np.degrees(np.asarray(v.geodesic_angle(R)))
    assert np.all(np.asarray(v.geodesic_angle(R0)) > 0)
    assert angle.max() < 1e-3, (name, angle.max())
    assert np.abs(np.asarray(w)).max() < 1e-3


@pytest.mark.parametrize("name", ["lee", "quaternion", "chaturvedi"])
def test_ac_law_documented_180_degree_equilibrium_and_its_instability(name):
    """A rotation by exactly pi about e3 (a heading reversal) is an equilibrium; nearby it leaves."""
    ac = build_attitude(name)
    Rpi = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_array_equal(np.asarray(ac.torque(jnp.asarray(Rpi), jnp.zeros(3), VEH)), 0.0)
    R, _ = _bare_rigid_body(name, 2400, 0.005)(
        jnp.asarray(np.stack([Rpi, Rpi @ rodrigues_np([0.0, 0.0, 1e-3])])), jnp.zeros((2, 3))
    )
    angle = np.degrees(np.asarray(v.geodesic_angle(R)))
    assert angle[0] == pytest.approx(180.0, abs=1e-9)  # stays on the equilibrium
    assert angle[1] < 1e-3  # a 1 mrad perturbation converges


def test_lee_180_degree_torque_vanishes_like_sin_theta():
    ac = LeeAttitude(k_R=10.0, K_w=1.0)
    for theta in (0.5, 2.0, 3.0, np.pi - 1e-3):
        R = rodrigues_np([theta, 0.0, 0.0])
        tau = np.asarray(ac.torque(jnp.asarray(R), jnp.zeros(3), VEH))
        np.testing.assert_allclose(tau, [-10.0 * np.sin(theta), 0.0, 0.0], atol=1e-13)


@given(arrays(np.float64, 3, elements=st.floats(-3.1, 3.1)), arrays(np.float64, 3, elements=st.floats(-5, 5)))
def test_quaternion_law_is_lee_with_half_gain_and_sign_free(phi, w):
    R = rodrigues_np(phi)
    q = np.asarray(v.quaternion_from_rotation(jnp.asarray(R)))
    tq = np.asarray(QuaternionAttitude(k_q=300.0, K_w=4.0).torque(jnp.asarray(R), jnp.asarray(w), VEH))
    tl = np.asarray(LeeAttitude(k_R=150.0, K_w=4.0).torque(jnp.asarray(R), jnp.asarray(w), VEH))
    np.testing.assert_allclose(tq, tl, rtol=1e-12, atol=1e-12)
    # -k_q q_w q_v - K_w w from an explicit quaternion, and the same for -q
    for qq in (q, -q):
        np.testing.assert_allclose(tq, -300.0 * qq[0] * qq[1:] - 4.0 * w, rtol=1e-10, atol=1e-10)


@given(arrays(np.float64, 3, elements=st.floats(-3.1, 3.1)), arrays(np.float64, 3, elements=st.floats(-5, 5)))
def test_lee_lyapunov_rate_identity(phi, w):
    """V = k_R Psi + w.Jw/2 has V' = -w.K_w w along R' = R hat(w), J w' + w x Jw = tau_d."""
    ac = LeeAttitude(k_R=37.0, K_w=np.diag([1.0, 2.0, 3.0]))
    R, J = rodrigues_np(phi), np.asarray(J_ODD.inertia)
    tau = np.asarray(ac.torque(jnp.asarray(R), jnp.asarray(w), J_ODD))
    w_dot = np.linalg.solve(J, tau - np.cross(w, J @ w))
    assert float(ac.potential(R)) == pytest.approx(0.5 * (3.0 - np.trace(R)), abs=1e-12)  # a NumPy R too
    _, psi_dot = jax.jvp(ac.potential, (jnp.asarray(R),), (jnp.asarray(R @ hat_np(w)),))
    v_dot = 37.0 * float(psi_dot) + w @ J @ w_dot
    assert v_dot == pytest.approx(-w @ np.diag([1.0, 2.0, 3.0]) @ w, rel=1e-9, abs=1e-9)
    # the library's own V: its value and its rate along the same flow
    V, V_dot = jax.jvp(
        lambda RR, ww: ac.lyapunov(RR, ww, jnp.asarray(J)),
        (jnp.asarray(R), jnp.asarray(w)),
        (jnp.asarray(R @ hat_np(w)), jnp.asarray(w_dot)),
    )
    assert float(V) == pytest.approx(37.0 * 0.5 * (3.0 - np.trace(R)) + 0.5 * w @ J @ w, rel=1e-12, abs=1e-12)
    assert float(V_dot) == pytest.approx(v_dot, rel=1e-9, abs=1e-9)


@given(arrays(np.float64, 3, elements=st.floats(-3.0, 3.0)))
def test_lee_attitude_error_is_sine_of_the_angle_times_the_axis(phi):
    """``e_R = vee(R - R^T)/2 = sin(theta) n`` for ``R`` the turn by ``theta = |phi|`` about ``n``."""
    R = rodrigues_np(phi)
    theta = np.linalg.norm(phi)
    n = phi / theta if theta > 0 else np.zeros(3)
    np.testing.assert_allclose(np.asarray(LeeAttitude.attitude_error(jnp.asarray(R))), np.sin(theta) * n, atol=1e-12)


def test_ac_registry_and_validation():
    assert set(ATTITUDE_LAWS) == {
        "chaturvedi",
        "chaturvedi-printed",
        "lee",
        "quaternion",
        "synergistic",
        "hysteretic-quaternion",
    }
    assert build_attitude("chaturvedi-printed").form == "printed"
    with pytest.raises(v.UnknownLaw, match="known: chaturvedi"):
        build_attitude("nope")
    with pytest.raises(ValueError, match="LeeAttitude k_R"):
        LeeAttitude(k_R=-1.0)
    with pytest.raises(ValueError, match="LeeAttitude K_w"):
        LeeAttitude(K_w=np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="QuaternionAttitude k_q"):
        QuaternionAttitude(k_q=0.0)


# ----------------------------------------------------------------------------- extraction maps (Def. 4.3)
@functools.cache
def _extraction_fns(name):
    ex = build_extraction(name)
    f = lambda T, x, p, R: ex.reference_attitude(T, x, _tgt(p, R))  # noqa: E731
    jac = jax.jacfwd(f, argnums=(0, 1))
    hess = jax.jacfwd(jax.jacfwd(f, argnums=(0, 1)), argnums=(0, 1))
    return jax.jit(f), jax.jit(jac), jax.jit(hess)


def _tgt(p, R):
    """A Target built from traced arrays (the constructor validates with NumPy)."""
    t = object.__new__(v.Target)
    object.__setattr__(t, "position", p)
    object.__setattr__(t, "attitude", R)
    return t


@pytest.mark.parametrize("name", list(EXTRACTION_MAPS))
@given(
    T=upward_thrusts(),
    x=arrays(np.float64, 3, elements=st.floats(-100, 100)),
    xs=arrays(np.float64, 3, elements=st.floats(-100, 100)),
    psi=st.floats(-np.pi, np.pi),
    mass=st.floats(0.1, 20),
    g=st.floats(1.0, 20.0),
)
def test_extraction_map_satisfies_definition_4_3(name, T, x, xs, psi, mass, g):
    f, jac, hess = _extraction_fns(name)
    Rs = rot_z(psi)
    Rr = np.asarray(f(T, x, xs, Rs))
    assert v.is_rotation(Rr, tol=1e-11)
    # (a) |T| Rr e3 = -T
    np.testing.assert_allclose(np.linalg.norm(T) * Rr[:, 2], -T, rtol=1e-11, atol=1e-11 * np.linalg.norm(T))
    # (b) Rr(-m g e3, x*) = R*
    np.testing.assert_allclose(np.asarray(f(-mass * g * np.array([0.0, 0.0, 1.0]), xs, xs, Rs)), Rs, atol=1e-12)
    # smooth on the domain: first and second derivatives finite
    for d in jax.tree_util.tree_leaves((jac(T, x, xs, Rs), hess(T, x, xs, Rs))):
        assert np.all(np.isfinite(np.asarray(d)))


def test_target_facing_turns_toward_far_target_near_hover_only():
    ex = TargetFacingExtraction(alpha=0.9, length=1.0)
    tgt = v.Target(np.array([0.0, 100.0, 0.0]), np.eye(3))  # target abeam (+e2), R* e1 = e1
    hover = np.array([0.0, 0.0, -19.62])
    b1 = np.asarray(ex.reference_attitude(jnp.asarray(hover), jnp.zeros(3), tgt))[:, 0]
    assert np.degrees(np.arctan2(b1[1], b1[0])) == pytest.approx(
        np.degrees(np.arctan(0.9 * 100 / np.sqrt(1e4 + 1))), abs=1e-9
    )
    tilted = np.array([30.0, 0.0, -5.0])  # strongly tilted demand: beta = 25/925, little turn
    beta = 25.0 / 925.0
    np.testing.assert_allclose(
        np.asarray(ex.heading(jnp.asarray(tilted), jnp.zeros(3), tgt)),
        [1.0, 0.9 * beta * 100 / np.sqrt(1e4 + 1), 0.0],  # h = R* e1 + alpha beta d / sqrt(|d|^2 + l^2)
        rtol=1e-12,
    )
    b1t = np.asarray(ex.reference_attitude(jnp.asarray(tilted), jnp.zeros(3), tgt))[:, 0]
    assert abs(np.degrees(np.arctan2(b1t[1], np.hypot(b1t[0], b1t[2])))) < 2.0
    # the blend length enters as l^2: d = (3, 4, 0) at l = 2.5 and alpha = 0.5, near a target
    near = TargetFacingExtraction(alpha=0.5, length=2.5)
    tgt_near = v.Target(np.array([3.0, 4.0, 7.0]), np.eye(3))
    np.testing.assert_allclose(
        np.asarray(near.heading(jnp.asarray(tilted), jnp.zeros(3), tgt_near)),
        [1.0 + 0.5 * beta * 3.0 / np.sqrt(25.0 + 6.25), 0.5 * beta * 4.0 / np.sqrt(25.0 + 6.25), 0.0],
        rtol=1e-12,
    )
    with pytest.raises(ValueError, match="alpha must be < 1"):
        TargetFacingExtraction(alpha=1.0)
    with pytest.raises(ValueError, match="length"):
        TargetFacingExtraction(length=0.0)
    with pytest.raises(v.UnknownLaw):
        build_extraction("keep-b1")


# ----------------------------------------------------------------------------- position laws
@given(
    xt=arrays(np.float64, 3, elements=st.floats(-1e4, 1e4)),
    vel=arrays(np.float64, 3, elements=st.floats(-1e3, 1e3)),
)
def test_saturated_pd_is_bounded_with_upward_thrust(xt, vel):
    law = SaturatedPD()
    Td = np.asarray(law.thrust(jnp.asarray(xt), jnp.asarray(vel), jnp.zeros(0), VEH))
    m, g = 2.0, 9.81
    assert Td[2] <= -m * (g - 5.0) + 1e-12
    assert np.linalg.norm(Td) <= m * (g + 5.0 * np.sqrt(3.0)) + 1e-9


def test_saturated_pd_validation_and_hover_offset():
    with pytest.raises(ValueError, match="M3"):
        v.PositionController(
            SaturatedPD(saturation=v.TanhSaturation(10.0)), v.FixedHeadingExtraction(), v.ChaturvediAttitude(), VEH
        )
    with pytest.raises(ValueError, match="SaturatedPD Kd"):
        SaturatedPD(Kd=0.0)
    eq = SaturatedPD().hover_equilibrium(10 / 9, VEH)
    d = 9.81 / 9
    assert eq.exists
    np.testing.assert_allclose(eq.offset, [0.0, 0.0, 5.0 * np.arctanh(d / 5.0)], rtol=1e-9)
    assert not SaturatedPD().hover_equilibrium(1.6, VEH).exists  # d = 5.9 > M3


def test_linear_pd_is_outside_class_pmpc():
    law = LinearPD()
    with pytest.warns(OutsideClassWarning, match="not class PMPC"):
        v.PositionController(law, v.FixedHeadingExtraction(), v.ChaturvediAttitude(), VEH)
    # at rest the upward thrust is lost where Kp xt3 = -g: g / Kp3 above the target, named in the warning
    stiff = LinearPD(Kp=[1.0, 1.0, 4.0])
    with pytest.warns(OutsideClassWarning, match=f"{float(VEH.gravity) / 4.0:.3g} m above"):
        v.PositionController(stiff, v.FixedHeadingExtraction(), v.ChaturvediAttitude(), VEH)
    # 10 m above the target at rest: e3 . Td >= 0 (no upward thrust); 1 km away: 1000 m/s^2
    assert float(law.thrust(jnp.array([0.0, 0.0, -10.0]), jnp.zeros(3), jnp.zeros(0), VEH)[2]) > 0
    assert float(jnp.linalg.norm(law.thrust(jnp.array([1e3, 0.0, 0.0]), jnp.zeros(3), jnp.zeros(0), VEH))) > 1e3
    assert isinstance(build_position_law("linear-pd"), LinearPD)
    assert isinstance(build_position_law("nested-integral"), v.NestedSaturationIntegral)
    with pytest.raises(v.UnknownLaw, match="saturated-pd"):
        build_position_law("pd")


# ----------------------------------------------------------------------------- compositions
@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_registered_controller_builds_and_evaluates(name):
    sc = v.get_scenario("paper-case2")
    with warnings.catch_warnings():
        warnings.simplefilter("error", OutsideClassWarning)  # the factory itself must not leak it
        ctl = build_comparison_controller(name, sc)
    z = ctl.initial_state()
    state = v.State(
        np.array([1.0, -2.0, 0.5]),
        np.array([0.3, 0.1, -0.2]),
        rodrigues_np([0.4, -0.3, 2.0]),
        np.array([0.5, -1.0, 2.0]),
    )
    out = ctl(v.State(*(jnp.asarray(a) for a in state)), z)  # eager: compiling 11 controllers costs more than it saves
    for leaf in jax.tree_util.tree_leaves(out):
        assert np.all(np.isfinite(np.asarray(leaf)))
    # the rate has the state's flowing parts, by name and shape; logic and jumps change only at jumps
    shapes = lambda parts: {k: np.shape(a) for k, a in parts.items()}  # noqa: E731
    assert shapes(out.z_dot.feedback) == shapes(z.feedback) and shapes(out.z_dot.goal) == shapes(z.goal)
    assert out.z_dot.logic is None and out.z_dot.jumps is None
    assert z.hybrid == ctl.hybrid
    np.testing.assert_allclose(np.asarray(out.Rt), np.asarray(out.Rr).T @ state.R, atol=1e-12)
    kind = controller_kind(name, ctl)
    if kind.startswith("composition"):
        assert isinstance(ctl, v.PositionController)
        assert float(out.thrust) == pytest.approx(float(np.linalg.norm(out.Td)), rel=1e-14)
    else:
        assert not isinstance(ctl, v.PositionController)


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_exact_heading_reversal_is_an_equilibrium_of_every_smooth_law(name):
    """Scenario ``heading-reversal``: hover at x* with R* = Rz(pi). Every smooth composition (and Lee's
    geometric controller, whose e_R vanishes at pi) applies exactly the hover input there and
    stays; only the PX4 cascade (discontinuous hemisphere choice) and the hybrid laws, after their
    jump map, produce a torque (a yaw torque: the thrust is still the hover thrust)."""
    sc = v.get_scenario("heading-reversal")
    ctl = build_comparison_controller(name, sc)
    state = v.State(*(jnp.asarray(a) for a in sc.initial))
    z = ctl.jump(state, ctl.initial_state()) if ctl.hybrid else ctl.initial_state()
    out = ctl(state, z)
    assert float(out.thrust) == pytest.approx(2.0 * 9.81, rel=1e-14)
    if name == "px4":
        assert abs(float(out.torque[2])) > 1.0
    elif ctl.hybrid:  # it leaves the smooth laws' equilibrium: a torque with a yaw part
        assert abs(float(out.torque[2])) > 0.0
    else:
        np.testing.assert_array_equal(np.asarray(out.torque), 0.0)
        for leaf in jax.tree_util.tree_leaves(out.z_dot):
            np.testing.assert_array_equal(np.asarray(leaf), 0.0)


def test_the_quaternion_and_lee_defaults_linearise_alike():
    """The documented defaults ``QuaternionAttitude(k_q=400, K_w=8)`` and ``LeeAttitude(k_R=200,
    K_w=8)`` have the same stiffness and damping at the identity: near it ``q_v = theta/2`` and
    ``e_R = theta``, so their torques agree to second order in a small rotation and rate."""
    rng = np.random.default_rng(3)
    for _ in range(3):
        phi, w = 1e-4 * rng.standard_normal(3), 1e-4 * rng.standard_normal(3)
        R = jnp.asarray(rodrigues_np(phi))
        tq = np.asarray(QuaternionAttitude().torque(R, jnp.asarray(w), VEH))
        tl = np.asarray(LeeAttitude().torque(R, jnp.asarray(w), VEH))
        np.testing.assert_allclose(tq, tl, atol=1e-6 * np.abs(tl).max())
        assert np.abs(tl).max() > 1e-3  # the first-order terms themselves are compared


# ----------------------------------------------------------------------------- documented defaults
def _entries(value):
    """A gain's per-axis entries: a scalar or vector as it is, a diagonal matrix's diagonal (its
    off-diagonal entries must be zero)."""
    a = np.asarray(value, float)
    if a.ndim == 2:
        np.testing.assert_array_equal(a - np.diag(np.diag(a)), 0.0)
        return np.diag(a)
    return a


def _check_documented_defaults(cls, fields, phrases):
    """``cls()`` has the default ``fields`` and its docstring states them (``phrases``)."""
    law = cls()
    for name, want in fields.items():
        got = _entries(getattr(law, name))
        np.testing.assert_allclose(got, np.broadcast_to(want, got.shape), rtol=1e-15, err_msg=f"{cls.__name__}.{name}")
    doc = " ".join(cls.__doc__.split())
    for phrase in phrases:
        assert phrase in doc, f"{cls.__name__}'s docstring does not state {phrase!r}"


_ATTITUDE_DEFAULTS = [
    (
        v.ChaturvediAttitude,
        dict(K_R=200.0, K_w=8.0, a=(0.9, 1.0, 1.1)),
        ["``K_R = 200 I``", "``K_w = 8 I``", "``(0.9, 1, 1.1)``"],
    ),
    (
        v.SynergisticAttitude,
        dict(k_R=200.0, K_w=8.0, a=(0.9, 1.0, 1.1), k=0.3, delta=0.5, flat=0.8, ramp=0.4),
        [
            "Default 200",
            "Default ``8 I``",
            "Default ``(0.9, 1, 1.1)``",
            "Default 0.3",
            "Default 0.5",
            "Default 0.8 and 0.4",
        ],
    ),
    (
        v.HystereticQuaternionAttitude,
        dict(c=400.0, K_w=8.0, delta=0.4),
        ["Default 400", "Default ``8 I``", "Default 0.4"],
    ),
]


@pytest.mark.parametrize(("cls", "fields", "phrases"), _ATTITUDE_DEFAULTS, ids=lambda a: getattr(a, "__name__", ""))
def test_attitude_laws_have_their_documented_defaults(cls, fields, phrases):
    _check_documented_defaults(cls, fields, phrases)


def test_the_synergistic_default_directions_are_the_documented_tetrahedron():
    """``(1, 1, 1)/sqrt(3)`` and its images under the turns by pi about ``e1, e2, e3``."""
    u = np.ones(3) / np.sqrt(3.0)
    want = [u] + [np.diag(np.where(np.arange(3) == i, 1.0, -1.0)) @ u for i in range(3)]
    np.testing.assert_allclose(np.asarray(v.SynergisticAttitude().directions), want, rtol=1e-15)


@pytest.mark.parametrize(
    ("cls", "fields", "phrases"),
    [
        (TargetFacingExtraction, dict(alpha=0.9, length=1.0), ["Default 0.9.", "Default 1 m."]),
        (v.HeadingHoldExtraction, dict(k_h=1.0), ["Default 1."]),
    ],
    ids=lambda a: getattr(a, "__name__", ""),
)
def test_extraction_maps_have_their_documented_defaults(cls, fields, phrases):
    _check_documented_defaults(cls, fields, phrases)


@pytest.mark.parametrize(
    ("cls", "fields", "phrases"),
    [
        (
            v.NestedSaturation,
            dict(K1=2.0, K2=0.4, K3=0.2, lam=0.4),
            ["``K1 = 2 I``, ``K2 = 0.4 I``, ``K3 = 0.2 I``", '"2/5 I" is 0.4'],
        ),
        (
            v.NestedSaturationIntegral,
            dict(K11=2.0, K12=1.0, K22=1.0, K13=0.2, K23=0.6, K33=0.4, lam1=2.0, lam2=1.5),
            ["``K11 = 2, K12 = 1, K22 = 1, K13 = 0.2, K23 = 0.6, K33 = 0.4``", "``lam1 = 2``, ``lam2 = 1.5``"],
        ),
        (
            v.SaturatedPID,
            dict(KP=3.0, KD=3.0, KI=1.0, Kq=1.0, Kg=0.5, Kqd=2.0),
            ["``KP = 3, KD = 3, KI = 1``", "``Kq = 1, Kqd = 2``", "``Kg = 0.5``"],
        ),
    ],
    ids=lambda a: getattr(a, "__name__", ""),
)
def test_saturation_laws_have_their_documented_defaults(cls, fields, phrases):
    """The paper's gains for law (9), the documented ones for (10) and (11), and each with the
    documented ``TanhSaturation(5.0)`` (the paper's ``M_i = 5``)."""
    _check_documented_defaults(cls, fields, phrases + ["default ``TanhSaturation(5.0)``"])
    sat = cls().saturation
    assert isinstance(sat, v.TanhSaturation)
    np.testing.assert_array_equal(np.asarray(sat.bound), 5.0)
