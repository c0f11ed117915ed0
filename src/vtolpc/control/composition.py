"""The composed position controller, class PC (paper Def. 4.5, eq. 6).

The reference angular velocity and acceleration are obtained by forward-mode automatic
differentiation of whichever PMPC and extraction map are plugged in, along the closed-loop
flow (docs/derivations.md). No module supplies derivative code and nothing is differenced in time.
"""

from __future__ import annotations

import abc
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from vtolpc.control.attitude.hybrid import AbstractHybridAC
from vtolpc.control.attitude.paper import AbstractAC
from vtolpc.control.extraction.paper import AbstractExtraction
from vtolpc.control.pmpc.paper import AbstractPMPC
from vtolpc.geometry.linalg import E3_EXACT, cross, dot, inv_norm, matmul, matvec, norm, tmatmul, tmatvec
from vtolpc.geometry.rotations import hat, skew_part_vee
from vtolpc.model.target import Target
from vtolpc.model.vehicle import State, Vehicle

__all__ = ["AbstractController", "PositionController", "ControlOutput", "compose", "reference_jet"]


class ControlOutput(NamedTuple):
    """What the composed feedback returns at one instant.

    Attributes
    ----------
    thrust : scalar ``u = |Td|`` (N).
    torque : (3,) body torque ``tau`` (N m), eq. (6).
    z_dot : (p,) internal-state derivative: the PMPC's ``phi(x, v, z)``, then the extraction
        map's state rate (if it has a state).
    Td : (3,) desired thrust vector (N, inertial).
    Rr : (3, 3) reference attitude ``Rr(Td, x)``.
    wr : (3,) reference angular velocity ``vee(Rr^T Rr')`` (reference frame).
    wr_dot : (3,) its time derivative ``vee(Rr'^T Rr' + Rr^T Rr'')``.
    Rt : (3, 3) attitude error ``Rr^T R``.
    wt : (3,) angular-velocity error ``w - Rt^T wr``.
    tau_d : (3,) the stabiliser's torque ``tau_d(Rt, wt)``.
    """

    thrust: jnp.ndarray
    torque: jnp.ndarray
    z_dot: jnp.ndarray
    Td: jnp.ndarray
    Rr: jnp.ndarray
    wr: jnp.ndarray
    wr_dot: jnp.ndarray
    Rt: jnp.ndarray
    wt: jnp.ndarray
    tau_d: jnp.ndarray


def reference_jet(reference, pmpc_rate, x, v, z, R, w, mass, gravity, *, rate_uses_attitude=False):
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
    x, v, z, R, w : the (measured) state and internal state.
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

    def first(s):
        # first-order curve through c0 with the exact velocity c' gives Td' and z''
        xs, vs, zs = x + s * v, v + s * v_dot, z + s * z_dot
        return reference(xs, vs, zs)[0], rate(xs, vs, zs, R if R_dot is None else R + s * R_dot)

    # s = 0 and ds = 1 in the state's dtype (Python floats would be float64 under float32 inputs)
    zero, one = jnp.zeros((), Td.dtype), jnp.ones((), Td.dtype)
    _, (Td_dot, z_ddot) = jax.jvp(first, (zero,), (one,))
    u_dot = dot(Td, Td_dot) * inv_u
    v_ddot = -(u_dot * inv_mass) * b3 - (u * inv_mass) * b3_dot

    def curve(s):
        s2 = 0.5 * s * s
        return reference(x + s * v + s2 * v_dot, v + s * v_dot + s2 * v_ddot, z + s * z_dot + s2 * z_ddot)

    def d_curve(s):
        return jax.jvp(curve, (s,), (one,))

    (val, d1), (_, d2) = jax.jvp(d_curve, (zero,), (one,))
    return val, d1, d2, z_dot


def nominal_vehicle_and_target(name: str, vehicle, target):
    """Defaults (the paper's vehicle, ``x* = 0, R* = I``) and type checks for a controller's
    ``vehicle`` and ``target`` arguments."""
    vehicle = Vehicle.paper() if vehicle is None else vehicle
    target = Target() if target is None else target
    if not isinstance(vehicle, Vehicle):
        raise TypeError(f"{name} vehicle must be a Vehicle, got {type(vehicle).__name__}.")
    if not isinstance(target, Target):
        raise TypeError(f"{name} target must be a Target, got {type(target).__name__}.")
    return vehicle, target


class AbstractController(eqx.Module):
    """Anything the simulator can fly: a feedback ``(measured state, z) -> ControlOutput``.

    :class:`PositionController` (the paper's composition) is one; complete controllers from
    outside the architecture (baselines) implement the same interface. ``vehicle`` is the
    controller's nominal vehicle and ``target`` the set point; ``z`` is the controller's internal
    state (integrators, filters), of dimension ``integral_dim``, with derivative
    ``ControlOutput.z_dot``; :func:`vtolpc.simulate` starts it at
    :meth:`initial_integral_state_at` of the initial state.
    Fields of :class:`ControlOutput` that a controller has no counterpart for are filled with its
    nearest equivalent (e.g. its desired attitude as ``Rr``) and documented by it.
    """

    vehicle: eqx.AbstractVar[Vehicle]
    target: eqx.AbstractVar[Target]

    @property
    def follows_reference(self) -> bool:
        """Whether the controller steers to a moving point (:meth:`reference_point`) rather than to
        the set point ``target``: what the simulator's summaries then measure the errors against."""
        return False

    @property
    def integral_dim(self) -> int:
        return 0

    def initial_integral_state(self):
        """Initial ``z`` when the initial state is not known (zeros by default)."""
        return jnp.zeros((self.integral_dim,))

    def initial_integral_state_at(self, state: State):
        """Initial ``z`` for a run that starts at the (measured) ``state``; :func:`vtolpc.simulate`
        uses it when no ``z0`` is given. Default :meth:`initial_integral_state`; controllers whose
        internal state should start from the measurement (a filter that must not kick at ``t = 0``,
        a heading to hold) override it."""
        return self.initial_integral_state()

    @abc.abstractmethod
    def __call__(self, state: State, z) -> ControlOutput:
        """Evaluate the feedback at a (measured) state."""

    @property
    def hybrid(self) -> bool:
        """Whether the controller has a logic state with a jump map (:meth:`jump`); ``False`` for a
        purely continuous feedback."""
        return False

    def jump(self, state: State, z):
        """The internal state after the jump map at the (measured) ``state``: ``z`` itself for a
        continuous feedback. The simulator calls it (for a :attr:`hybrid` controller only) at each
        plant step boundary (continuous control) or sample (digital control), before the feedback
        is evaluated there; the last entry of a hybrid controller's ``z`` counts its jumps."""
        return z

    def reference_samples(self, t, z=None) -> dict:
        """Samples of a time-varying reference at the times ``t`` (s), the internal states being
        ``z`` (N, p), for a trajectory's diagnostics (e.g. ``x_ref``); none for a set point."""
        return {}

    def describe_reference(self) -> dict | None:
        """A JSON-serialisable description of a time-varying reference; ``None`` for a set point."""
        return None

    def reference_point(self, t, z):
        """The point ``x*`` the controller steers the vehicle to at time ``t`` (s) with internal
        state ``z``: the set point ``target.position`` unless :attr:`follows_reference`."""
        return self.target.position


class PositionController(AbstractController):
    """The paper's composed feedback, eq. (6), from any PMPC, extraction map and AC.

    Parameters
    ----------
    pmpc : AbstractPMPC
        Outer point-mass position controller (Def. 4.1), e.g. :class:`NestedSaturation`.
    extraction : AbstractExtraction
        Attitude extraction map (Def. 4.3), e.g. :class:`FixedHeadingExtraction`.
    attitude : AbstractAC
        Attitude stabiliser (Def. 4.2), e.g. :class:`ChaturvediAttitude`.
    vehicle : Vehicle
        The controller's *nominal* vehicle (``m_hat``, ``J_hat``, ``g``); the plant may differ.
    target : Target
        Set point ``(x*, R*)``.

    Notes
    -----
    Calling the controller with a (measured) :class:`State` and internal state ``z`` returns a
    :class:`ControlOutput`; ``z`` is the PMPC's integral state followed by the extraction map's
    state, if it has one (:attr:`AbstractExtraction.state_dim`), then a hybrid AC law's state
    (:class:`~vtolpc.control.attitude.hybrid.AbstractHybridAC`: its logic variables and jump
    counter, rate zero, changed only by :meth:`jump`). With it the attitude error obeys
    exactly (eq. 8) ``Rt' = Rt hat(wt)``, ``J wt' + wt x J wt = tau_d(Rt, wt)`` (between jumps).
    """

    pmpc: AbstractPMPC
    extraction: AbstractExtraction
    attitude: AbstractAC
    vehicle: Vehicle
    target: Target

    def __init__(self, pmpc, extraction, attitude, vehicle=None, target=None):
        for name, obj, cls in (
            ("pmpc", pmpc, AbstractPMPC),
            ("extraction", extraction, AbstractExtraction),
            ("attitude", attitude, AbstractAC),
        ):
            if not isinstance(obj, cls):
                raise TypeError(f"PositionController {name} must be an {cls.__name__}, got {type(obj).__name__}.")
        vehicle, target = nominal_vehicle_and_target("PositionController", vehicle, target)
        pmpc.check_vehicle(vehicle)
        self.pmpc = pmpc
        self.extraction = extraction
        self.attitude = attitude
        self.vehicle = vehicle
        self.target = target

    @property
    def hybrid(self) -> bool:
        """Whether the AC law is hybrid (an :class:`AbstractHybridAC`)."""
        return isinstance(self.attitude, AbstractHybridAC)

    @property
    def flow_dim(self) -> int:
        """``p + q``: the PMPC's integral state, then the extraction map's state (the part of ``z``
        that the reference and its derivatives depend on)."""
        return self.pmpc.integral_dim + self.extraction.state_dim

    @property
    def integral_dim(self) -> int:
        """``p + q``, plus the hybrid AC law's state (logic variables and jump counter) if any."""
        return self.flow_dim + (self.attitude.state_dim if self.hybrid else 0)

    def initial_integral_state(self):
        return self._initial_state(None)

    def initial_integral_state_at(self, state: State):
        return self._initial_state(state)

    def _initial_state(self, state):
        """``z(0)``; a hybrid AC law's logic starts from the attitude error ``Rr^T R`` at the
        initial (measured) ``state`` when it is known."""
        z = self.pmpc.initial_integral_state()
        if self.extraction.state_dim:
            z = jnp.concatenate([z, self.extraction.initial_state(self.target, None if state is None else state.R)])
        if self.hybrid:
            if state is None:
                logic = self.attitude.initial_state()
            else:
                _, Rr = self._reference_and_rate()[0](state.x, state.v, z)
                logic = self.attitude.initial_state_at(tmatmul(Rr, state.R))
            z = jnp.concatenate([z, logic.astype(z.dtype)])
        return z

    def __call__(self, state: State, z) -> ControlOutput:
        if not self.hybrid:
            return self._compose(state, z, self.attitude)
        n = self.flow_dim
        out = self._compose(state, z[:n], self.attitude.at(z[n:]))
        return out._replace(z_dot=jnp.concatenate([out.z_dot, jnp.zeros((self.attitude.state_dim,), z.dtype)]))

    def jump(self, state: State, z):
        """``z`` with the hybrid AC law's state after its jump map at the attitude error
        ``Rt = Rr^T R`` of the (measured) ``state`` (the jump sets depend on the attitude only, so
        the reference's derivatives are not needed); ``z`` itself for a smooth AC law."""
        if not self.hybrid:
            return z
        n = self.flow_dim
        reference, _, _ = self._reference_and_rate()
        _, Rr = reference(state.x, state.v, z[:n])
        return jnp.concatenate([z[:n], self.attitude.jump(tmatmul(Rr, state.R), z[n:])])

    def _compose(self, state: State, z, attitude: AbstractAC) -> ControlOutput:
        reference, rate, stateful = self._reference_and_rate()
        return compose(reference, rate, stateful, state, z, attitude, self.vehicle)

    def _reference_and_rate(self):
        """``(reference, rate, rate_uses_attitude)`` for :func:`compose`."""
        veh, tgt = self.vehicle, self.target
        ex, p = self.extraction, self.pmpc.integral_dim
        stateful = ex.state_dim > 0  # z = (PMPC state, extraction state)

        def reference(xx, vv, zz):
            Td = self.pmpc.thrust(xx - tgt.position, vv, zz[:p] if stateful else zz, veh)
            return Td, (ex.reference_attitude(Td, xx, tgt, zz[p:]) if stateful else ex.reference_attitude(Td, xx, tgt))

        def pmpc_rate(xx, vv, zz):
            return self.pmpc.integral_rate(xx - tgt.position, vv, zz, veh)

        def rate(xx, vv, zz, RR):
            return jnp.concatenate([pmpc_rate(xx, vv, zz[:p]), ex.state_rate(zz[p:], RR, tgt)])

        return reference, (rate if stateful else pmpc_rate), stateful


def compose(reference, rate, rate_uses_attitude, state: State, z, attitude: AbstractAC, vehicle: Vehicle):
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
    z : (p,) internal state.
    attitude : AbstractAC
        The stabiliser ``tau_d(Rt, wt)``.
    vehicle : Vehicle
        The nominal vehicle (``m_hat``, ``J_hat``, ``g``).

    Returns
    -------
    ControlOutput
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
    return ControlOutput(norm(Td), tau, z_dot, Td, Rr, wr, wr_dot, Rt, wt, tau_d)
