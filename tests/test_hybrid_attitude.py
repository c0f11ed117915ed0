"""The hybrid AC laws on their own: potentials, gradients, jump maps, Lyapunov identities.

* The synergistic law's closed-form gradient equals the derivative of its potential along
  ``R exp(s hat(e_i))`` (AD), and ``V = k_R U_q + w.Jw/2`` has ``V' = -w.K_w w`` on the rigid
  body with the logic held (computed by AD along the vector field, not from the code's formula).
* The computed critical points of each warped potential are critical (central differences of the
  potential vanish) with the value ``2 (tr A - a_i)``; the synergy gap is what its definition says.
* A run starts on the lowest potential (``q(0) = argmin_p U_p(R(0))``, the potentials computed
  independently with SciPy's matrix exponential), a state of the flow set: no jump at the start.
* Jump maps: a jump lowers the potential by at least ``delta`` and lands in the flow set (no jump
  right after a jump: no chattering); the hysteretic quaternion law's projector is ``Q Q^T`` of
  SciPy's quaternion, its jumps obey ``h eta < -delta`` and lower ``V`` by more than ``4 c delta``.
* A hybrid law has no memoryless torque: ``torque(R, w)`` refuses (TypeError); between jumps it is
  ``at(logic)``, the flow torque at the logic held; ``jump(R, logic, jumps)`` counts the jumps.
* Bad parameters: a family without a synergy gap, a margin at or above it, ``k tr A >= 1``, a
  non-positive gain or margin are refused with a message naming the condition and the values.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm
from scipy.spatial.transform import Rotation as SciRot

import vtolpc as v
from vtolpc.control.attitude.hybrid import AbstractHybridAC, HeldLogic
from vtolpc.control.attitude.hysteretic import HystereticQuaternionAttitude
from vtolpc.control.attitude.synergistic import SynergisticAttitude, synergy_gap, warped_critical_points
from vtolpc.geometry.rotations import exp_so3, hat, quaternion_projector

SYN = SynergisticAttitude()
BERKANE = SynergisticAttitude(flat=0.0, ramp=0.0, delta=0.6)  # s(U) = U: Berkane et al.'s central family
HYS = HystereticQuaternionAttitude()
J = np.asarray(v.Vehicle.paper().inertia)
VEH = v.Vehicle.paper()

rotations = st.integers(0, 2**31 - 1).map(lambda s: SciRot.random(random_state=s).as_matrix())
vectors = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(np.array)
modes = st.integers(0, SYN.family_size - 1).map(float)


def _rigid_body_V_dot(V, torque):
    """``dV/dt(R, w, logic)`` along ``R' = R hat(w)``, ``J w' = tau - w x J w`` with the logic held
    (forward-mode AD)."""

    def rate(R, w, logic):
        w_dot = np.linalg.solve(J, np.eye(3)) @ (torque(R, w, logic) - jnp.cross(w, J @ w))
        return jax.jvp(lambda RR, ww: V(RR, ww, logic), (R, w), (R @ hat(w), w_dot))[1]

    return jax.jit(rate)


@jax.jit
def _syn_directional(R, q):
    return jnp.stack([jax.jvp(lambda s: SYN.potential(R @ exp_so3(s * e), q), (0.0,), (1.0,))[1] for e in jnp.eye(3)])


@jax.jit
def _berkane_directional(R, q):
    return jnp.stack(
        [jax.jvp(lambda s: BERKANE.potential(R @ exp_so3(s * e), q), (0.0,), (1.0,))[1] for e in jnp.eye(3)]
    )


_berkane_gradient = jax.jit(lambda R, q: BERKANE.gradient(R, q))
_syn_potentials = jax.jit(lambda R: jnp.stack(SYN.potentials(R)))
_syn_potential = jax.jit(lambda R, q: SYN.potential(R, q))
_syn_gradient = jax.jit(lambda R, q: SYN.gradient(R, q))
_syn_switch = jax.jit(lambda R, logic: SYN.switch(R, logic))
_syn_V_dot = _rigid_body_V_dot(
    lambda R, w, logic: SYN.lyapunov(R, w, logic[0], J), lambda R, w, logic: SYN.flow_torque(R, w, logic, VEH)
)


@settings(max_examples=10)
@given(rotations, modes)
def test_synergistic_gradient_is_the_derivative_of_the_potential(R, q):
    np.testing.assert_allclose(_syn_gradient(R, q), _syn_directional(R, q), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(_berkane_gradient(R, q), _berkane_directional(R, q), rtol=1e-9, atol=1e-9)


@settings(max_examples=10)
@given(rotations, vectors, st.integers(0, 3))
def test_synergistic_lyapunov_decreases_between_jumps(R, w, q):
    K_w = np.asarray(SYN.K_w)
    np.testing.assert_allclose(_syn_V_dot(R, w, jnp.array([float(q)])), -w @ K_w @ w, rtol=1e-9, atol=1e-7)


def test_warped_critical_points_are_critical_with_the_trace_values():
    a, k = np.asarray(SYN.a), float(SYN.k)
    for q in range(SYN.family_size):
        Rs = warped_critical_points(a, k, np.asarray(SYN.directions[q]), float(SYN.flat), float(SYN.ramp))
        for i, R in enumerate(Rs):
            h = 1e-5  # central differences of U_q along the three body directions
            g = [
                (float(_syn_potential(R @ exp_so3(h * e), q)) - float(_syn_potential(R @ exp_so3(-h * e), q))) / (2 * h)
                for e in np.eye(3)
            ]
            assert np.max(np.abs(g)) < 1e-7
            assert float(_syn_potential(R, q)) == pytest.approx(2 * (a.sum() - a[i]), abs=1e-12)


@pytest.mark.parametrize("law", [SYN, BERKANE], ids=["warped", "berkane"])
def test_synergy_gap_is_the_smallest_undercut_at_the_critical_points(law):
    """``delta* = min_{q,i} (U_q - min_p U_p)(R_{q,i})`` over the warped critical points, from
    the law's potentials; ``synergy_gap`` without ``flat, ramp`` is the family without a flat zone."""
    a, k, dirs = np.asarray(law.a), float(law.k), np.asarray(law.directions)
    worst = np.inf
    for q in range(len(dirs)):
        for R in warped_critical_points(a, k, dirs[q], float(law.flat), float(law.ramp)):
            U = [float(law.potential(jnp.asarray(R), float(p))) for p in range(len(dirs))]
            worst = min(worst, U[q] - min(U))
    assert synergy_gap(a, k, dirs, float(law.flat), float(law.ramp)) == pytest.approx(worst, abs=1e-12)
    assert law.gap() == pytest.approx(worst, abs=1e-12)
    assert 0 < float(law.delta) < worst
    if float(law.flat) == 0.0 and float(law.ramp) == 0.0:
        assert synergy_gap(a, k, dirs) == pytest.approx(worst, abs=1e-12)
        np.testing.assert_array_equal(
            warped_critical_points(a, k, dirs[0]), warped_critical_points(a, k, dirs[0], 0.0, 0.0)
        )


@settings(max_examples=20)
@given(rotations, modes)
def test_synergistic_jump_lowers_the_potential_by_delta_and_lands_in_the_flow_set(R, q):
    new, jumped = _syn_switch(R, jnp.array([q]))
    q = int(q)
    U = np.asarray(_syn_potentials(R))
    if jumped:
        assert U[q] - U[int(new[0])] >= float(SYN.delta)
        assert int(new[0]) == int(np.argmin(U))
        again, twice = _syn_switch(R, new)
        assert not twice and float(again[0]) == float(new[0])  # no chattering
    else:
        assert float(new[0]) == q and U[q] - min(U) < float(SYN.delta)


def _level(U, flat, ramp):
    """The warping level ``s(U)`` as the module docstring defines it."""
    if U <= flat:
        return 0.0
    if U >= flat + ramp:
        return U - flat - ramp / 2
    x = (U - flat) / ramp
    return ramp * (x**3 - x**4 / 2)


def _scipy_potentials(law, R):
    """``U_q(R) = tr(A (I - R expm(k s(U_0(R)) hat u_q)))`` for every ``q``, with SciPy's ``expm``."""
    A, k = np.diag(np.asarray(law.a)), float(law.k)
    theta = k * _level(np.trace(A @ (np.eye(3) - R)), float(law.flat), float(law.ramp))
    return np.array(
        [np.trace(A @ (np.eye(3) - R @ expm(theta * np.asarray(hat(u))))) for u in np.asarray(law.directions)]
    )


@settings(max_examples=10)
@given(rotations, modes)
def test_potentials_are_the_documented_formula(R, q):
    for law in (SYN, BERKANE):
        assert float(law.potential(R, q)) == pytest.approx(_scipy_potentials(law, R)[int(q)], abs=1e-12)
        # the warp angle k s(U_0(R)): the angle of the rotation R^T D_q(R) = expm(theta hat u_q), any q
        U = _scipy_potentials(law, R)
        theta = float(law.warp_angle(R))
        u = np.asarray(law.directions)[int(q)]
        A = np.diag(np.asarray(law.a))
        assert np.trace(A @ (np.eye(3) - R @ expm(theta * np.asarray(hat(u))))) == pytest.approx(U[int(q)], abs=1e-12)


@settings(max_examples=10)
@given(vectors, modes)
def test_near_the_target_every_potential_is_the_trace_potential_of_eq13(phi, q):
    """Where ``U_0 <= flat`` the warping is off: ``U_q = U_0`` and its gradient is eq. (13)'s
    ``2 vee(skew(A R))``, so a symmetric noise about ``I`` averages to no torque."""
    R = np.asarray(exp_so3(phi * (0.6 / max(np.linalg.norm(phi), 1e-9))))  # 0.6 rad: U_0 <= 2 (1 - cos 0.6) < 0.8
    A = np.diag(np.asarray(SYN.a))
    U0 = np.trace(A @ (np.eye(3) - R))
    assert U0 < float(SYN.flat)
    assert float(SYN.potential(R, q)) == pytest.approx(U0, abs=1e-12)
    skew = A @ R - (A @ R).T
    np.testing.assert_allclose(_syn_gradient(R, q), [skew[2, 1], skew[0, 2], skew[1, 0]], atol=1e-12)


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9])
def test_on_the_warping_ramp_the_potentials_are_the_documented_formula(fraction):
    """Attitudes with ``U_0`` on the ramp ``flat < U_0 < flat + ramp`` (where the level is the
    quartic ``w (x^3 - x^4/2)``): every ``U_q`` against SciPy's ``expm``, and the gradient against
    the potential's directional derivatives. A random attitude is rarely on the ramp."""
    U0 = float(SYN.flat) + fraction * float(SYN.ramp)
    a = np.asarray(SYN.a)
    R = SciRot.from_rotvec(np.arccos(1.0 - U0 / (a[0] + a[1])) * np.array([0.0, 0.0, 1.0])).as_matrix()
    assert np.trace(np.diag(a) @ (np.eye(3) - R)) == pytest.approx(U0, abs=1e-12)
    np.testing.assert_allclose(np.asarray(_syn_potentials(R)), _scipy_potentials(SYN, R), rtol=0, atol=1e-12)
    for q in range(SYN.family_size):
        np.testing.assert_allclose(_syn_gradient(R, float(q)), _syn_directional(R, float(q)), rtol=1e-9, atol=1e-9)


_syn_start = jax.jit(lambda R: SYN.initial_logic_at(R))


@settings(max_examples=20)
@given(rotations)
def test_synergistic_run_starts_on_the_lowest_potential_in_the_flow_set(R):
    logic = np.asarray(_syn_start(R))
    U = _scipy_potentials(SYN, R)
    assert logic.shape == (SYN.logic_dim,) == (1,)
    assert int(logic[0]) == int(np.argmin(U)) and U[int(logic[0])] == pytest.approx(U.min(), abs=1e-12)
    assert not _syn_switch(R, jnp.asarray(logic))[1]  # the first jump map leaves it


@settings(max_examples=10)
@given(rotations)
def test_quaternion_projector_is_q_q_transpose(R):
    x, y, z, w = SciRot.from_matrix(R).as_quat()  # SciPy: scalar last
    Q = np.array([w, x, y, z])
    np.testing.assert_allclose(_projector(R), np.outer(Q, Q), atol=1e-12)


_projector = jax.jit(quaternion_projector)
_hys_switch = jax.jit(lambda R, logic: HYS.switch(R, logic))
_hys_lift = jax.jit(lambda R, m: HYS.lift(R, m))


@settings(max_examples=20)
@given(rotations, st.sampled_from([-1.0, 1.0]))
def test_hysteretic_jump_rule_and_decrease(R, h):
    x, y, z, w = SciRot.from_matrix(R).as_quat()
    Q = np.array([w, x, y, z])
    m = h * Q  # the memory of a lift that has followed the motion
    p = np.asarray(_hys_lift(R, m))
    np.testing.assert_allclose(p, m, atol=1e-12)
    new, jumped = _hys_switch(R, jnp.asarray(m))
    assert bool(jumped) == (p[0] < -float(HYS.delta))
    c, zero = float(HYS.c), np.zeros(3)
    if jumped:
        np.testing.assert_allclose(new, -p, atol=1e-12)
        drop = float(HYS.lyapunov(R, zero, m, J)) - float(HYS.lyapunov(R, zero, new, J))
        assert drop > 4 * c * float(HYS.delta)
        assert not _hys_switch(R, new)[1]  # after a jump, h eta > delta: in the flow set
    else:
        np.testing.assert_allclose(new, p, atol=1e-12)


def test_hysteretic_lift_at_an_error_of_exactly_pi():
    R = np.diag([1.0, -1.0, -1.0])  # Q = (0, 1, 0, 0): orthogonal to the initial memory (1, 0, 0, 0)
    p = np.asarray(_hys_lift(R, jnp.asarray(HYS.initial_logic())))
    assert np.all(np.isfinite(p)) and abs(abs(p[1]) - 1.0) < 1e-12
    tau = HYS.flow_torque(jnp.asarray(R), jnp.zeros(3), jnp.asarray(HYS.initial_logic()), VEH)
    assert np.linalg.norm(tau) == pytest.approx(float(HYS.c))  # full torque, where smooth laws give none


_hys_V_dot = _rigid_body_V_dot(lambda R, w, m: HYS.lyapunov(R, w, m, J), lambda R, w, m: HYS.flow_torque(R, w, m, VEH))


@settings(max_examples=10)
@given(rotations, vectors)
def test_hysteretic_lyapunov_decreases_between_jumps(R, w):
    K_w = np.asarray(HYS.K_w)
    x, y, z, q0 = SciRot.from_matrix(R).as_quat()
    m = jnp.array([q0, x, y, z])
    np.testing.assert_allclose(_hys_V_dot(R, w, m), -w @ K_w @ w, rtol=1e-9, atol=1e-7)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(directions=[(1, 0, 0), (-1, 0, 0)]), ["synergy gap", "<= 0", "directions"]),
        (dict(delta=2.0), ["delta = 2", "synergy gap 0.97"]),
        (dict(delta=0.9703), ["delta = 0.9703", "synergy gap 0.9703"]),
        (dict(flat=0.5, ramp=0.0), ["ramp = 0", "flat = 0.5"]),
        (dict(flat=-1.0), ["flat", ">= 0"]),
        (dict(flat=3.9), ["synergy gap", "<= 0", "lower flat"]),
        (dict(K_w=-1.0), ["K_w"]),
        (dict(k=0.4), ["k tr(A) = 1.2", "< 1", "take k < 0.3333"]),
        (dict(k_R=0.0), ["k_R", "> 0"]),
        (dict(delta=-0.1), ["delta", "> 0"]),
        (dict(a=(1.0, 1.0, 2.0)), ["distinct"]),
        (dict(directions=[(1, 1, 1)]), ["at least two"]),
        (dict(directions=[(0, 0, 0), (1, 0, 0)]), ["directions must be finite and nonzero", "[0.0, 0.0, 0.0]"]),
        (dict(directions=[(np.inf, 0, 0), (1, 0, 0)]), ["directions must be finite and nonzero", "inf"]),
    ],
)
def test_synergistic_bad_parameters(kwargs, words):
    with pytest.raises(ValueError) as err:
        SynergisticAttitude(**kwargs)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("SynergisticAttitude")
    for word in words:
        assert word in msg


@pytest.mark.parametrize(
    "kwargs, words",
    [(dict(delta=1.0), ["delta = 1", "< 1"]), (dict(c=-1.0), ["c", "> 0"]), (dict(delta=0.0), ["delta"])],
)
def test_hysteretic_bad_parameters(kwargs, words):
    with pytest.raises(ValueError) as err:
        HystereticQuaternionAttitude(**kwargs)
    for word in words:
        assert word in str(err.value)


_HYBRID_MEMBERS = {
    "logic_dim": property(lambda self: 1),
    "initial_logic": lambda self: jnp.zeros((1,)),
    "flow_torque": lambda self, R, w, logic, vehicle: -w,
    "switch": lambda self, R, logic: (logic, jnp.zeros(())),
}


@pytest.mark.parametrize("missing", sorted(_HYBRID_MEMBERS))
def test_a_hybrid_law_must_define_each_abstract_member(missing):
    """``AbstractHybridAC`` is abstract in its logic size, initial logic, flow torque and jump map:
    a subclass without one of them cannot be built (with all four it can)."""
    complete = type("Complete", (AbstractHybridAC,), dict(_HYBRID_MEMBERS))
    assert complete().logic_dim == 1
    partial = type("Partial", (AbstractHybridAC,), {k: f for k, f in _HYBRID_MEMBERS.items() if k != missing})
    with pytest.raises(TypeError, match=missing):
        partial()


def test_a_hybrid_law_starts_from_its_initial_logic_unless_it_says_otherwise():
    """The default logic for a run from a known attitude is the initial logic; a composition
    flying the law holds it in the state's dtype as ``z.logic``, with the jump counter
    ``z.jumps`` at zero."""
    members = dict(_HYBRID_MEMBERS, initial_logic=lambda self: jnp.array([3.0]))
    law = type("Complete", (AbstractHybridAC,), members)()
    R = jnp.asarray(SciRot.from_rotvec([2.0, -1.0, 0.5]).as_matrix(), jnp.float32)
    np.testing.assert_array_equal(np.asarray(law.initial_logic_at(R)), [3.0])
    np.testing.assert_array_equal(np.asarray(law.initial_logic()), [3.0])
    ctl = v.PositionController(v.NestedSaturation(), v.FixedHeadingExtraction(), law, VEH)
    assert ctl.hybrid
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    z = ctl.initial_state(v.State(f32([1.0, -2.0, 0.5]), f32([0.3, 0.0, -0.1]), R, f32([0.2, 0.1, 0.0])))
    assert z.hybrid and z.logic.dtype == jnp.float32 and z.jumps.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(z.logic), [3.0])
    assert float(z.jumps) == 0.0
    unknown = ctl.initial_state()
    np.testing.assert_array_equal(np.asarray(unknown.logic), [3.0])
    assert float(unknown.jumps) == 0.0


@pytest.mark.parametrize("name", ["synergistic", "hysteretic", "minimal"])
def test_a_hybrid_law_has_no_memoryless_torque(name):
    """A hybrid law's torque depends on its logic: ``torque(R, w)`` refuses with a TypeError
    that says what to do instead, for the library's laws and any subclass alike."""
    law = {
        "synergistic": SYN,
        "hysteretic": HYS,
        "minimal": type("Complete", (AbstractHybridAC,), dict(_HYBRID_MEMBERS))(),
    }[name]
    R, w = jnp.eye(3), jnp.array([0.1, -0.2, 0.3])
    with pytest.raises(TypeError, match=r"is a hybrid attitude law: its torque needs its logic state") as err:
        law.torque(R, w, VEH)
    assert "flow_torque(R, w, logic, vehicle)" in str(err.value) and "\n" not in str(err.value)
    # with its logic held it is a smooth AC module again
    held = law.at(jnp.asarray(law.initial_logic()))
    np.testing.assert_array_equal(
        np.asarray(held.torque(R, w, VEH)), np.asarray(law.flow_torque(R, w, jnp.asarray(law.initial_logic()), VEH))
    )


@settings(max_examples=10)
@given(rotations, st.floats(-2.0, 2.0), st.floats(0.0, 2 * np.pi))
def test_the_held_law_is_the_flow_torque_at_its_logic(R, rate, angle):
    """``law.at(logic)`` (the AC module the composition evaluates between jumps) is the flow
    torque at the logic variables ``logic``: the hysteretic law's four-entry quaternion memory
    and the synergistic law's index."""
    w = np.array([rate, -0.5 * rate, 0.3])
    for law, logic in ((HYS, [np.cos(angle), 0.0, np.sin(angle), 0.0]), (SYN, [2.0])):
        assert len(logic) == law.logic_dim
        held = law.at(jnp.asarray(logic))
        assert isinstance(held, v.AbstractAC) and isinstance(held, HeldLogic)
        want = law.flow_torque(jnp.asarray(R), jnp.asarray(w), jnp.asarray(logic), VEH)
        np.testing.assert_array_equal(np.asarray(held.torque(jnp.asarray(R), jnp.asarray(w), VEH)), np.asarray(want))


@pytest.mark.parametrize(("overlap", "uses_memory"), [(-0.25, True), (-0.2499, False)])
def test_the_lift_follows_the_memory_down_to_an_overlap_of_a_quarter(overlap, uses_memory):
    """At ``R = I`` (``Q = +-(1, 0, 0, 0)``) with a memory ``m`` whose overlap ``Q . m`` is
    negative: down to ``|Q . m| = 1/4`` (included) the lift is the quaternion nearest to ``m``,
    ``-(1, 0, 0, 0)``; below it the fallback's sign, ``+(1, 0, 0, 0)``."""
    m = jnp.asarray([overlap, np.sqrt(1.0 - overlap**2), 0.0, 0.0])
    lift = np.asarray(HYS.lift(jnp.eye(3), m))
    np.testing.assert_array_equal(lift, [-1.0 if uses_memory else 1.0, 0.0, 0.0, 0.0])


def test_the_lifts_fallback_takes_the_first_of_equal_largest_components():
    """At the turn by pi about ``(1, -1, 0)/sqrt 2`` (``Q = (0, 1, -1, 0)/sqrt 2``, so ``P``'s
    diagonal is ``(0, 1/2, 1/2, 0)`` exactly) from a memory orthogonal to ``Q``, the fallback
    takes the column of the first largest entry: the lift is ``+Q``, not ``-Q``."""
    R = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    np.testing.assert_array_equal(np.diag(np.asarray(quaternion_projector(jnp.asarray(R)))), [0.0, 0.5, 0.5, 0.0])
    lifted = np.asarray(HYS.lift(jnp.asarray(R), jnp.asarray([1.0, 0.0, 0.0, 0.0])))
    np.testing.assert_allclose(lifted, np.array([0.0, 1.0, -1.0, 0.0]) / np.sqrt(2.0), rtol=1e-15)


def _in_the_jump_set(name):
    """A hybrid law, an attitude in the jump set of the logic given, and that logic: the
    synergistic law's first warped critical point of ``U_0`` (``q = 0``), and for the
    hysteretic law the turn by 4 rad about ``e1`` from the logic of the turn by 3 rad (its lift
    then has ``eta = cos 2 < -delta``)."""
    if name == "synergistic":
        R = warped_critical_points(SYN.a, float(SYN.k), SYN.directions[0], float(SYN.flat), float(SYN.ramp))[0]
        return SYN, R, np.array([0.0])
    law = HystereticQuaternionAttitude()
    R = SciRot.from_rotvec([4.0, 0.0, 0.0]).as_matrix()
    return law, R, np.array([np.cos(1.5), np.sin(1.5), 0.0, 0.0])


@pytest.mark.parametrize("name", ["synergistic", "hysteretic"])
def test_a_jump_counts_one_and_a_flow_none(name):
    """The jump map in the jump set changes the logic and adds exactly one to the counter (2 -> 3);
    at the target (the flow set) it changes nothing."""
    law, R, logic = _in_the_jump_set(name)
    jumped, count = law.jump(jnp.asarray(R), jnp.asarray(logic), jnp.asarray(2.0))
    assert float(count) == 3.0
    assert not np.array_equal(np.asarray(jumped), logic)
    start = np.asarray(law.initial_logic())
    held, count = law.jump(jnp.eye(3), jnp.asarray(start), jnp.asarray(2.0))
    np.testing.assert_array_equal(np.asarray(held), start)
    assert float(count) == 2.0


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 3.0), st.floats(0.0, 1.0), st.floats(0.05, 1.0))
def test_the_gaps_level_is_the_flows_level(U, flat, ramp):
    """The warping level ``s`` of the synergy-gap computation (NumPy, at construction) is the
    loop's (JAX) on the flat part, the ramp and the slope-1 part alike."""
    from vtolpc.control.attitude.synergistic import _level, _np_level

    assert _np_level(U, flat, ramp) == pytest.approx(float(_level(jnp.asarray(U), flat, ramp)), rel=1e-12, abs=1e-15)


def test_a_memory_orthogonal_to_both_quaternions_lifts_to_the_one_with_positive_largest_component():
    """The lift's fallback: with the memory ``m`` orthogonal to ``+-Q`` (no nearer one), the lift is
    ``P e_j`` normalised for the largest diagonal entry ``P_jj = Q_j^2``: the quaternion whose
    largest component is positive, deterministically (here ``Q = (0.8, 0, 0, -0.6)``)."""
    Q = np.array([0.8, 0.0, 0.0, -0.6])
    R = SciRot.from_quat([Q[1], Q[2], Q[3], Q[0]]).as_matrix()  # SciPy's order: vector part first
    np.testing.assert_allclose(np.asarray(quaternion_projector(jnp.asarray(R))), np.outer(Q, Q), atol=1e-12)
    m = np.array([0.6, 0.0, 0.0, 0.8])  # m . Q = 0
    lifted = np.asarray(HystereticQuaternionAttitude().lift(jnp.asarray(R), jnp.asarray(m)))
    np.testing.assert_allclose(lifted, Q, atol=1e-12)
    np.testing.assert_allclose(
        np.asarray(HystereticQuaternionAttitude().lift(jnp.asarray(R), jnp.asarray(-m))), Q, atol=1e-12
    )
