"""The composed position controller, class PC (paper Def. 4.5, eq. 6), over any goal.

:class:`PositionController` is the paper's composition of a PMPC (Def. 4.1), an attitude
extraction map (Def. 4.3) and an attitude stabiliser (Def. 4.2), written once for every goal
(:mod:`vtolpc.control.goals`): a set point, a reference tracked in time (law T1) or a path followed
at a speed (Remark V.5). The reference angular velocity and acceleration are obtained by
forward-mode automatic differentiation of whichever PMPC, extraction map and goal are plugged in,
along the closed-loop flow (docs/derivations.md). No module supplies derivative code and nothing
is differenced in time. A hybrid AC law keeps its logic in ``z.logic`` on every goal.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from vtolpc.control.attitude.base import AbstractAC
from vtolpc.control.attitude.hybrid import AbstractHybridAC
from vtolpc.control.base import AbstractController, ControlOutput, check_vehicle
from vtolpc.control.extraction.base import AbstractExtraction
from vtolpc.control.goals import AbstractGoal, GoalInstant, TrackReference, as_goal
from vtolpc.control.pmpc.base import AbstractPMPC
from vtolpc.control.state import ControllerState, state_rate
from vtolpc.geometry.linalg import E3_EXACT, cross, dot, inv_norm, matmul, matvec, norm, tmatmul, tmatvec
from vtolpc.geometry.rotations import hat, skew_part_vee
from vtolpc.geometry.types import Matrix3, Scalar, ScalarLike, Vector3
from vtolpc.model.target import Target
from vtolpc.model.vehicle import State, Vehicle

__all__ = ["PositionController", "compose", "reference_jet", "reference_initial_state", "tracking_thrust"]

_Flow = tuple[Float[Array, " p"], Float[Array, " h"], dict]
"""The flowing part of a composition's state: ``(PMPC state, extraction state, goal state)``."""


def _first_order(z: PyTree, s: Scalar, d1: PyTree) -> PyTree:
    """``z + s z'`` on a pytree."""
    return jax.tree_util.tree_map(lambda a, b: a + s * b, z, d1)


def _second_order(z: PyTree, s: Scalar, s2: Scalar, d1: PyTree, d2: PyTree) -> PyTree:
    """``z + s z' + s2 z''`` on a pytree (``s2 = s^2 / 2``)."""
    return jax.tree_util.tree_map(lambda a, b, c: a + s * b + s2 * c, z, d1, d2)


def reference_jet(
    reference: Callable[[Vector3, Vector3, PyTree], tuple[Vector3, PyTree]],
    pmpc_rate: Callable[..., PyTree],
    x: Vector3,
    v: Vector3,
    z: PyTree,
    R: Matrix3,
    w: Vector3,
    mass: ScalarLike,
    gravity: ScalarLike,
    *,
    rate_uses_attitude: bool = False,
) -> tuple[tuple[Vector3, PyTree], tuple[Vector3, PyTree], tuple[Vector3, PyTree], PyTree]:
    """Value and first two time derivatives of ``reference(x, v, z)`` along the closed loop.

    The flow of ``(x, v, z)`` under ``u = |Td|`` is known to second order from the state
    alone::

        x' = v,   v' = g e3 - (u/m) R e3,   z' = phi
        x'' = v', v'' = -(u'/m) R e3 - (u/m) R (w x e3),   z'' = d/dt phi,   u' = Td.Td'/|Td|

    Along the curve ``c(s) = c0 + s c' + s^2/2 c''`` the nested JVPs of ``F(c(s))`` at ``s = 0``
    give ``F``, ``DF[c']`` and ``D^2F[c', c'] + DF[c'']``, i.e. the exact first and second time
    derivatives.

    With ``rate_uses_attitude`` the internal state's rate may also depend on the measured attitude,
    ``z' = phi(x, v, z, R)`` (an extraction map with a state, :class:`vtolpc.HeadingHoldExtraction`);
    ``z'' = d/dt phi`` then differentiates it along ``R(s) = R + s R hat(w)`` too, which is exact for
    the first derivative. ``phi`` must not depend on ``w``: then ``z''`` contains ``w`` but not
    ``w'`` (the torque), and ``reference`` (a function of ``(x, v, z)``) has exact derivatives.

    Parameters
    ----------
    reference : callable ``(x, v, z) -> (Td, Y)``
        ``Td`` the desired thrust; ``Y`` any pytree to differentiate (e.g. ``Rr``).
    pmpc_rate : callable ``(x, v, z) -> z'``, or ``(x, v, z, R) -> z'`` with ``rate_uses_attitude``
    x, v, R, w : the (measured) state.
    z : pytree, the internal state that flows (any structure ``pmpc_rate`` returns a rate of).
    mass, gravity : the controller's nominal mass and gravity.
    rate_uses_attitude : bool
        Whether ``pmpc_rate`` takes the attitude ``R`` as a fourth argument.

    Returns
    -------
    (Td, Y), (Td', Y'), (Td'', Y''), z'
    """
    # in the state's dtype: a Python float times the float32 E3_EXACT would be float32 (NumPy's
    # promotion of a Python scalar), so v' would lose half its digits for a float64 state
    dtype = jnp.result_type(x, v)
    mass, gravity = jnp.asarray(mass, dtype), jnp.asarray(gravity, dtype)
    b3 = R[:, 2]
    b3_dot = matvec(R, cross(w, E3_EXACT))  # R (w x e3) = d/dt (R e3)
    if rate_uses_attitude:
        rate, R_dot = pmpc_rate, matmul(R, hat(w))
    else:
        rate, R_dot = (lambda xx, vv, zz, RR: pmpc_rate(xx, vv, zz)), None
    z_dot = rate(x, v, z, R)
    inv_mass = 1.0 / mass
    Td = reference(x, v, z)[0]
    inv_u = inv_norm(Td)
    u = dot(Td, Td) * inv_u
    v_dot = gravity * E3_EXACT - (u * inv_mass) * b3

    def first(s: Scalar) -> tuple[Vector3, PyTree]:
        # first-order curve through c0 with the exact velocity c' gives Td' and z''
        xs, vs, zs = x + s * v, v + s * v_dot, _first_order(z, s, z_dot)
        return reference(xs, vs, zs)[0], rate(xs, vs, zs, R if R_dot is None else R + s * R_dot)

    # s = 0 and ds = 1 in the state's dtype (Python floats would be float64 under float32 inputs)
    zero, one = jnp.zeros((), Td.dtype), jnp.ones((), Td.dtype)
    _, (Td_dot, z_ddot) = jax.jvp(first, (zero,), (one,))
    u_dot = dot(Td, Td_dot) * inv_u
    v_ddot = -(u_dot * inv_mass) * b3 - (u * inv_mass) * b3_dot

    def curve(s: Scalar) -> tuple[Vector3, PyTree]:
        s2 = 0.5 * s * s
        return reference(x + s * v + s2 * v_dot, v + s * v_dot + s2 * v_ddot, _second_order(z, s, s2, z_dot, z_ddot))

    def d_curve(s: Scalar) -> tuple[tuple[Vector3, PyTree], tuple[Vector3, PyTree]]:
        return jax.jvp(curve, (s,), (one,))

    (val, d1), (_, d2) = jax.jvp(d_curve, (zero,), (one,))
    return val, d1, d2, z_dot


def tracking_thrust(
    pmpc: AbstractPMPC, vehicle: Vehicle, x: Vector3, v: Vector3, z: Float[Array, " p"], instant: GoalInstant
) -> Vector3:
    """Eq. (T1): the law on the error to the goal's point, plus the feed-forward ``m_hat x*''``.

    For a set point (no velocity, no acceleration) this is the paper's ``Td(x - x*, v, z)``.

    Parameters
    ----------
    pmpc : AbstractPMPC
        A law ``Td = -m_hat g e3 - m_hat sigma(.)`` (eqs. 9-11).
    vehicle : Vehicle
        The nominal vehicle.
    x, v : (3,) the (measured) position and velocity.
    z : (p,) the law's integral state.
    instant : GoalInstant
        The goal's point ``x*``, its velocity ``x*'`` and acceleration ``x*''`` (``None`` at rest).
    """
    vt = v if instant.velocity is None else v - instant.velocity
    Td = pmpc.thrust(x - instant.position, vt, z, vehicle)
    return Td if instant.acceleration is None else Td + vehicle.mass * instant.acceleration


class PositionController(AbstractController):
    """The paper's composed feedback, eq. (6), from any PMPC, extraction map and AC, over any goal.

    Parameters
    ----------
    pmpc : AbstractPMPC
        Outer point-mass position controller (Def. 4.1), e.g. :class:`NestedSaturation`.
    extraction : AbstractExtraction
        Attitude extraction map (Def. 4.3), e.g. :class:`FixedHeadingExtraction`.
    attitude : AbstractAC
        Attitude stabiliser (Def. 4.2), e.g. :class:`ChaturvediAttitude`, or a hybrid one
        (:class:`~vtolpc.control.attitude.hybrid.AbstractHybridAC`).
    vehicle : Vehicle
        The controller's *nominal* vehicle (``m_hat``, ``J_hat``, ``g``); the plant may differ.
        Default: the paper's.
    goal : AbstractGoal or Target
        What it flies to (:mod:`vtolpc.control.goals`): a :class:`~vtolpc.HoldSetPoint` (a
        :class:`~vtolpc.Target` is taken as one; default ``x* = 0, R* = I``), a
        :class:`~vtolpc.TrackReference` (law T1) or a :class:`~vtolpc.FollowPath` (P1, P2, T1).

    Notes
    -----
    The goal's conditions on the law are checked here (:meth:`AbstractGoal.check_composition`:
    the tracking authority, eqs. A2 and T2), so a combination that cannot fly is refused before it
    flies. The internal state (:class:`~vtolpc.control.state.ControllerState`) has
    ``z.feedback = {"pmpc": PMPC state (p,), "extraction": extraction state (q,)}``, the goal's
    state in ``z.goal`` and, for a hybrid AC law, its logic in ``z.logic`` and its jump count in
    ``z.jumps`` (changed only by :meth:`jump`). With it the attitude error obeys exactly (eq. 8)
    ``Rt' = Rt hat(wt)``, ``J wt' + wt x J wt = tau_d(Rt, wt)`` (between jumps).
    """

    pmpc: AbstractPMPC
    extraction: AbstractExtraction
    attitude: AbstractAC
    vehicle: Vehicle
    goal: AbstractGoal

    def __init__(
        self,
        pmpc: AbstractPMPC,
        extraction: AbstractExtraction,
        attitude: AbstractAC,
        vehicle: Vehicle | None = None,
        goal: AbstractGoal | Target | None = None,
    ):
        for name, obj, cls in (
            ("pmpc", pmpc, AbstractPMPC),
            ("extraction", extraction, AbstractExtraction),
            ("attitude", attitude, AbstractAC),
        ):
            if not isinstance(obj, cls):
                raise TypeError(f"PositionController {name} must be an {cls.__name__}, got {type(obj).__name__}.")
        vehicle = check_vehicle("PositionController", vehicle)
        goal = as_goal(goal, "PositionController")
        pmpc.check_vehicle(vehicle)
        goal.check_composition("PositionController", pmpc, vehicle)
        self.pmpc = pmpc
        self.extraction = extraction
        self.attitude = attitude
        self.vehicle = vehicle
        self.goal = goal

    @property
    def hybrid(self) -> bool:
        """Whether the AC law is hybrid (an :class:`AbstractHybridAC`)."""
        return isinstance(self.attitude, AbstractHybridAC)

    # ------------------------------------------------------------------ state
    def initial_state(self, state: State | None = None) -> ControllerState:
        """``z(0)``: the PMPC's and extraction map's initial states, the goal's at the initial
        position; a hybrid AC law's logic starts from the attitude error ``Rr^T R`` at the
        initial (measured) ``state`` when it is known, else from its initial logic."""
        flow = (
            self.pmpc.initial_integral_state(),
            self.extraction.initial_state(self.goal.target, None if state is None else state.R),
            self.goal.initial_state(None if state is None else state.x),
        )
        dtype = jnp.result_type(float) if state is None else jnp.result_type(state.x)
        flow = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), flow)
        logic = None
        if self.hybrid:
            if state is None:
                logic = self.attitude.initial_logic()
            else:
                _, Rr = self._reference(state.x, state.v, flow)
                logic = self.attitude.initial_logic_at(tmatmul(Rr, state.R))
        return ControllerState.make({"pmpc": flow[0], "extraction": flow[1]}, flow[2], logic, dtype=dtype)

    @staticmethod
    def _flow(z: ControllerState) -> _Flow:
        """The flowing part ``(PMPC state, extraction state, goal state)`` the reference depends on."""
        return z.feedback["pmpc"], z.feedback["extraction"], z.goal

    # ------------------------------------------------------------------ the feedback
    def _reference(self, xx: Vector3, vv: Vector3, zz: _Flow) -> tuple[Vector3, Matrix3]:
        """``(Td, Rr)`` at ``(x, v)`` and the flowing state ``zz`` (law T1 on the goal's instant)."""
        ex = self.extraction
        instant = self.goal.instant(xx, zz[2])
        Td = tracking_thrust(self.pmpc, self.vehicle, xx, vv, zz[0], instant)
        if ex.state_dim > 0:
            return Td, ex.reference_attitude(Td, xx, instant.target, zz[1])
        return Td, ex.reference_attitude(Td, xx, instant.target)

    def _rate(self, xx: Vector3, vv: Vector3, zz: _Flow, RR: Matrix3 | None = None) -> _Flow:
        """The rate of the flowing state: the PMPC's ``phi``, the extraction map's ``psi(h, R)``, the goal's."""
        ex = self.extraction
        instant = self.goal.instant(xx, zz[2])
        vt = vv if instant.velocity is None else vv - instant.velocity
        z_dot = self.pmpc.integral_rate(xx - instant.position, vt, zz[0], self.vehicle)
        h_dot = ex.state_rate(zz[1], RR, instant.target) if ex.state_dim > 0 else jnp.zeros_like(zz[1])
        return z_dot, h_dot, instant.rate

    def __call__(self, state: State, z: ControllerState) -> ControlOutput:
        attitude = self.attitude.at(z.logic) if self.hybrid else self.attitude
        stateful = self.extraction.state_dim > 0 or self.goal.moving
        # the rate reads the attitude only through a stateful extraction map; a moving goal is
        # differentiated along the same curve (the set-point composition's jet is the simpler one)

        def as_rate(flow_rate: _Flow) -> ControllerState:
            z_pmpc, h_dot, goal_rate = flow_rate
            return state_rate(z, {"pmpc": z_pmpc, "extraction": h_dot}, goal_rate)

        return compose(self._reference, self._rate, stateful, state, self._flow(z), attitude, self.vehicle, as_rate)

    def jump(self, state: State, z: ControllerState) -> ControllerState:
        """``z`` with the hybrid AC law's logic after its jump map at the attitude error
        ``Rt = Rr^T R`` of the (measured) ``state`` (the jump sets depend on the attitude only, so
        the reference's derivatives are not needed); ``z`` itself for a smooth AC law."""
        if not self.hybrid:
            return z
        _, Rr = self._reference(state.x, state.v, self._flow(z))
        logic, jumps = self.attitude.jump(tmatmul(Rr, state.R), z.logic, z.jumps)
        return z.replace(logic=logic, jumps=jumps)


def compose(
    reference: Callable[[Vector3, Vector3, PyTree], tuple[Vector3, Matrix3]],
    rate: Callable[..., PyTree],
    rate_uses_attitude: bool,
    state: State,
    z: PyTree,
    attitude: AbstractAC,
    vehicle: Vehicle,
    as_rate: Callable[[PyTree], ControllerState],
) -> ControlOutput:
    r"""Eq. (6) from a thrust/attitude reference and the internal state's rate.

    ``Rr`` and its first two derivatives along the closed loop (:func:`reference_jet`) give
    ``wr = vee(Rr^T Rr')`` and ``wr' = vee(Rr'^T Rr' + Rr^T Rr'')``; then

    .. math:: \tau = \tau_d - \tilde w \times J \tilde w + w \times J w
              - J(\tilde w \times R_t^T w_r - R_t^T \dot w_r), \tag{6}

    with ``Rt = Rr^T R`` and ``wt = w - Rt^T wr``, so that the attitude error obeys eq. (8).

    Parameters
    ----------
    reference : callable ``(x, v, z) -> (Td, Rr)``
    rate : callable ``(x, v, z) -> z'`` (``(x, v, z, R) -> z'`` with ``rate_uses_attitude``)
    rate_uses_attitude : bool
    state : State
        The (measured) state.
    z : pytree, the flowing internal state.
    attitude : AbstractAC
        The stabiliser ``tau_d(Rt, wt)``.
    vehicle : Vehicle
        The nominal vehicle (``m_hat``, ``J_hat``, ``g``).
    as_rate : callable
        The rate of ``z`` (of ``z``'s structure) as the controller state's rate
        (:func:`~vtolpc.control.state.state_rate`).

    Returns
    -------
    ControlOutput
        With ``z_dot = as_rate(z')``.
    """
    x, v, R, w = state
    (Td, Rr), (_, Rr_dot), (_, Rr_ddot), z_dot = reference_jet(
        reference, rate, x, v, z, R, w, vehicle.mass, vehicle.gravity, rate_uses_attitude=rate_uses_attitude
    )
    wr = skew_part_vee(tmatmul(Rr, Rr_dot))
    wr_dot = skew_part_vee(tmatmul(Rr_dot, Rr_dot) + tmatmul(Rr, Rr_ddot))
    Rt = tmatmul(Rr, R)
    wr_b = tmatvec(Rt, wr)  # Rt^T wr
    wt = w - wr_b
    tau_d = attitude.torque(Rt, wt, vehicle)
    J = vehicle.inertia
    tau = tau_d - cross(wt, matvec(J, wt)) + cross(w, matvec(J, w)) - matvec(J, cross(wt, wr_b) - tmatvec(Rt, wr_dot))
    return ControlOutput(norm(Td), tau, as_rate(z_dot), Td, Rr, wr, wr_dot, Rt, wt, tau_d)


def reference_initial_state(controller: PositionController) -> State:
    """The state on the reference at ``t = 0`` of a composition tracking one: ``x*(0)``, ``x*'(0)``,
    ``R = Rr`` and ``w = wr``.

    There the tracking error and the attitude error of eq. (8) are zero. ``Rr`` is a function of
    ``(x, v, z)`` only; ``wr`` depends on the attitude only through ``v' = g e3 - (u/m) R e3``,
    which at ``R = Rr`` is ``x*''`` (so a second evaluation at ``Rr`` gives it exactly).
    """
    if not (isinstance(controller, PositionController) and isinstance(controller.goal, TrackReference)):
        raise TypeError(
            "reference_initial_state needs a PositionController tracking a reference (goal TrackReference), "
            f"got {type(controller).__name__}"
            + (f" with goal {type(controller.goal).__name__}" if isinstance(controller, AbstractController) else "")
            + "."
        )
    return State(*(np.asarray(a) for a in _on_reference(controller)))


@eqx.filter_jit
def _on_reference(controller: PositionController) -> tuple[Vector3, Vector3, Matrix3, Vector3]:
    """``(x*(0), x*'(0), Rr, wr)`` of :func:`reference_initial_state`, compiled: evaluated op by op,
    the two nested-jet evaluations of the composition compiled some 140 one-operation programs
    and took 5-6 s (every tracking scenario is built so)."""
    z0 = controller.initial_state()
    instant = controller.goal.instant(None, z0.goal)
    x0, v0 = instant.position, instant.velocity
    upright = controller(State(x0, v0, jnp.eye(3), jnp.zeros(3)), z0)
    on_ref = controller(State(x0, v0, upright.Rr, jnp.zeros(3)), z0)
    return x0, v0, upright.Rr, on_ref.wr
