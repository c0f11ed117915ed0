r"""Complete controllers from outside the paper's architecture, for comparison.

Both are :class:`~vtolpc.AbstractController` subclasses, so :func:`vtolpc.simulate` flies them
exactly like a :class:`~vtolpc.PositionController`. Neither is a PMPC + extraction + AC
composition: their thrust is not a bounded class-PMPC law and their attitude loops do not make
the error obey eq. (8).

:class:`LeeGeometricController`
    Lee, Leok & McClamroch, "Geometric tracking control of a quadrotor UAV on SE(3)", IEEE CDC
    2010 (arXiv:1003.2005), regulation to ``(x*, b1d = R* e1)``.
:class:`PX4Cascade`
    The PX4 autopilot's multicopter cascade (``mc_pos_control`` + ``mc_att_control`` +
    ``mc_rate_control``): P position -> PID velocity -> thrust with tilt limit and vertical
    priority -> quaternion attitude P with tilt priority -> PID rate loop (D terms on the filtered
    derivative of the measurement, as PX4).

Both fly every goal of :mod:`vtolpc.control.goals`, as the composition does: a set point, a
reference in time (the clock in ``z.goal``) or a path at a speed (the path parameter and its
rate in ``z.goal``, with the timing law P1). Lee's controller flies the goal's point ``x_d`` with
its feed-forward ``m x_d''`` and ``b1d = R*(t) e1 = (cos psi*, sin psi*, 0)``, the desired
attitude's ``Omega_c, Omega_c'`` (the goal's own flow included) by nested forward-mode AD along
the closed loop; the PX4 cascade with PX4's velocity and acceleration feed-forwards ``x*'``,
``x*''`` and the yaw setpoint of ``R*``. Every derivative of the goal comes from AD
(:func:`~vtolpc.references.base.time_derivatives`).

``ControlOutput`` fields: ``thrust``, ``torque``, ``z_dot`` as for the composition; ``Td`` is the
controller's desired thrust vector, ``Rr`` its desired attitude, ``Rt = Rr^T R``, ``wr`` /
``wr_dot`` its desired angular velocity and its derivative, ``wt = w - Rt^T wr`` and ``tau_d``
the feedback part of its torque; each class says where a field differs.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from vtolpc.control.base import AbstractController, ControlOutput, check_vehicle
from vtolpc.control.goals import AbstractGoal, InstantTarget, TrackReference, as_goal
from vtolpc.control.state import ControllerState, state_rate
from vtolpc.geometry.linalg import E3_EXACT, columns, cross, dot, matvec, norm, normalize, tmatmul, tmatvec
from vtolpc.geometry.rotations import quaternion_from_rotation, skew_part_vee
from vtolpc.geometry.types import Matrix3, Scalar, ScalarLike, Vector3
from vtolpc.model.target import Target
from vtolpc.model.vehicle import State, Vehicle
from vtolpc.references.base import require_continuity
from vtolpc.validation import nonnegative_scalar, positive_scalar, spd_matrix

__all__ = ["LeeGeometricController", "PX4Cascade"]


def _first_order(tree: PyTree, s: Scalar, rate: PyTree) -> PyTree:
    return jax.tree_util.tree_map(lambda a, b: a + s * b, tree, rate)


def _second_order(tree: PyTree, s: Scalar, s2: Scalar, rate: PyTree, rate_dot: PyTree) -> PyTree:
    return jax.tree_util.tree_map(lambda a, b, c: a + s * b + s2 * c, tree, rate, rate_dot)


# ============================================================================= Lee et al. 2010
class LeeGeometricController(AbstractController):
    r"""Geometric SE(3) controller of Lee, Leok & McClamroch (IEEE CDC 2010), set-point form.

    The paper uses the same frame as here (e3 **down**, thrust ``-f R e3``). With
    ``e_x = x - x*``, ``e_v = v`` (``x_d`` constant):

    .. math::
        A &= -k_x e_x - k_v e_v - m g e_3, \qquad f = -A \cdot R e_3, \\
        b_{3c} &= -A/|A|,\quad b_{2c} = \frac{b_{3c}\times b_{1d}}{|b_{3c}\times b_{1d}|},\quad
        R_c = [\,b_{2c}\times b_{3c},\ b_{2c},\ b_{3c}\,], \\
        e_R &= \tfrac12 \operatorname{vee}(R_c^T R - R^T R_c), \qquad e_\Omega = \Omega - R^T R_c \Omega_c, \\
        M &= -k_R e_R - k_\Omega e_\Omega + \Omega\times J\Omega
             - J\big(\hat\Omega R^T R_c \Omega_c - R^T R_c \dot\Omega_c\big),

    ``b1d = R* e1``, ``Omega_c = vee(R_c^T R_c')``. The paper assumes ``Omega_c, Omega_c'``
    available; here they are the exact time derivatives of ``R_c(x, v)`` along the closed loop
    with *this* controller's thrust ``f`` (which, unlike the composition's ``|Td|``, is the
    projection on the current thrust axis), by nested forward-mode JVPs as in
    :func:`vtolpc.reference_jet`.

    Differences from the architecture: ``A`` is unbounded (no saturation: a 50 m error asks for
    ``k_x 50 / m`` m/s^2 of acceleration); ``f`` is **not clipped** and is negative whenever the
    thrust axis points away from ``-A`` by more than 90 deg (e.g. upside down), as in the paper's
    model; ``R_c`` is singular where ``A`` is parallel to ``b1d`` (horizontal) or zero. The
    attitude result is almost global only for ``Psi(R_c^T R) < 2`` (error below 180 deg).

    ``ControlOutput``: ``Td = A`` (desired thrust vector), ``Rr = R_c``, ``wr = Omega_c``,
    ``wr_dot = Omega_c'``, ``wt = e_Omega``, ``tau_d = -k_R e_R - k_Omega e_Omega``.

    Parameters
    ----------
    vehicle : Vehicle
        The controller's nominal vehicle (``m``, ``J``, ``g``).
    goal : AbstractGoal or Target
        A set point ``(x*, R*)`` (a :class:`~vtolpc.Target` is one; ``b1d = R* e1``), a reference to
        track (Lee et al.'s tracking form, ``A = -k_x e_x - k_v e_v - m g e3 + m x_d''`` with
        ``e_v = v - x_d'`` and ``b1d = (cos psi*(t), sin psi*(t), 0)``) or a path to follow.
    k_x, k_v : float
        Position and velocity gains (N/m, N s/m). Default: the values of the paper's numerical example
        (``k_x = 16 m``, ``k_v = 5.6 m`` for ``m = 4.34`` kg) scaled to the vehicle's mass:
        ``k_x = 3.687 m``, ``k_v = 1.290 m``.
    k_R, k_Omega : float
        Attitude gains. Default: the paper's ``k_R = 8.81``, ``k_Omega = 2.54`` for
        ``J ~ 0.0845`` kg m^2, scaled by ``J_max / 0.0845`` (same angular-acceleration response).

    Its state has no feedback part: ``z.goal`` is the goal's (the clock of a reference).
    """

    vehicle: Vehicle
    goal: AbstractGoal
    k_x: jnp.ndarray
    k_v: jnp.ndarray
    k_R: jnp.ndarray
    k_Omega: jnp.ndarray

    PAPER_MASS = 4.34
    PAPER_INERTIA = (0.0820, 0.0845, 0.1377)
    PAPER_GAINS = dict(k_x=16.0, k_v=5.6, k_R=8.81, k_Omega=2.54)

    def __init__(
        self,
        vehicle: Vehicle | None = None,
        goal: AbstractGoal | Target | None = None,
        k_x: float | None = None,
        k_v: float | None = None,
        k_R: float | None = None,
        k_Omega: float | None = None,
    ):
        vehicle = check_vehicle("LeeGeometricController", vehicle)
        goal = as_goal(goal, "LeeGeometricController")
        m = float(vehicle.mass)
        j_scale = float(np.max(np.linalg.eigvalsh(np.asarray(vehicle.inertia)))) / self.PAPER_INERTIA[1]
        p = self.PAPER_GAINS
        defaults = dict(
            k_x=p["k_x"] * m / self.PAPER_MASS,
            k_v=p["k_v"] * m / self.PAPER_MASS,
            k_R=p["k_R"] * j_scale,
            k_Omega=p["k_Omega"] * j_scale,
        )
        given = dict(k_x=k_x, k_v=k_v, k_R=k_R, k_Omega=k_Omega)
        for key, val in given.items():
            val = defaults[key] if val is None else val
            setattr(self, key, jnp.asarray(positive_scalar(val, f"LeeGeometricController {key}")))
        if isinstance(goal, TrackReference) and not goal.check_smoothness:
            # Omega_c' is the snap of the reference, through b3c
            require_continuity("LeeGeometricController", goal.reference, can_allow=False)
        self.vehicle = vehicle
        self.goal = goal

    @classmethod
    def paper(cls, goal: AbstractGoal | Target | None = None) -> LeeGeometricController:
        """The paper's vehicle (``m = 4.34``, ``J = diag(0.0820, 0.0845, 0.1377)``) and gains."""
        veh = Vehicle(cls.PAPER_MASS, np.diag(cls.PAPER_INERTIA), 9.81)
        return cls(veh, goal, **cls.PAPER_GAINS)

    @property
    def hybrid(self) -> bool:
        return False

    def initial_state(self, state: State | None = None) -> ControllerState:
        """No feedback state; the goal's at the initial position."""
        dtype = jnp.result_type(float) if state is None else jnp.result_type(state.x)
        return ControllerState.make({}, self.goal.initial_state(None if state is None else state.x), dtype=dtype)

    def jump(self, state: State, z: ControllerState) -> ControllerState:
        return z

    def _desired(self, x: Vector3, v: Vector3, gs: dict) -> tuple[Vector3, Matrix3]:
        """``(A, Rc)`` at ``(x, v)`` and the goal state ``gs``."""
        veh = self.vehicle
        instant = self.goal.instant(x, gs)
        if instant.velocity is None:  # a point at rest: Lee et al.'s regulation form
            A = -self.k_x * (x - instant.position) - self.k_v * v - (veh.mass * veh.gravity) * E3_EXACT
        else:
            xd, vd, ad = instant.position, instant.velocity, instant.acceleration
            A = -self.k_x * (x - xd) - self.k_v * (v - vd) + veh.mass * (ad - veh.gravity * E3_EXACT)
        b1d = instant.target.attitude[:, 0]
        b3 = -normalize(A)
        b2 = normalize(cross(b3, b1d))
        return A, columns(cross(b2, b3), b2, b3)

    def _jet(
        self, x: Vector3, v: Vector3, R: Matrix3, w: Vector3, gs: dict
    ) -> tuple[tuple[Vector3, Matrix3], tuple[Vector3, Matrix3], tuple[Vector3, Matrix3], tuple[Scalar, dict]]:
        """``(A, Rc)`` and its first two time derivatives along the closed loop with ``f = -A.Re3``
        (the goal state ``gs`` flowing at its rate), and ``(f, goal rate)``."""
        m, g = self.vehicle.mass, self.vehicle.gravity
        b3 = R[:, 2]
        b3_dot = matvec(R, cross(w, E3_EXACT))
        A, _ = self._desired(x, v, gs)
        f = -dot(A, b3)
        v_dot = g * E3_EXACT - (f / m) * b3
        rate = self.goal.instant(x, gs).rate

        def first(s: Scalar) -> tuple[Vector3, dict]:
            xs, vs, gss = x + s * v, v + s * v_dot, _first_order(gs, s, rate)
            return self._desired(xs, vs, gss)[0], self.goal.instant(xs, gss).rate

        _, (A_dot, rate_dot) = jax.jvp(first, (0.0,), (1.0,))
        f_dot = -dot(A_dot, b3) - dot(A, b3_dot)
        v_ddot = -(f_dot / m) * b3 - (f / m) * b3_dot

        def curve(s: Scalar) -> tuple[Vector3, Matrix3]:
            s2 = 0.5 * s * s
            xs = x + s * v + s2 * v_dot
            return self._desired(xs, v + s * v_dot + s2 * v_ddot, _second_order(gs, s, s2, rate, rate_dot))

        (val, d1), (_, d2) = jax.jvp(lambda s: jax.jvp(curve, (s,), (1.0,)), (0.0,), (1.0,))
        return val, d1, d2, (f, rate)

    def __call__(self, state: State, z: ControllerState) -> ControlOutput:
        x, v, R, w = state
        J = self.vehicle.inertia
        (A, Rc), (_, Rc_dot), (_, Rc_ddot), (f, rate) = self._jet(x, v, R, w, z.goal)
        Wc = skew_part_vee(tmatmul(Rc, Rc_dot))
        Wc_dot = skew_part_vee(tmatmul(Rc_dot, Rc_dot) + tmatmul(Rc, Rc_ddot))
        Rt = tmatmul(Rc, R)  # Rc^T R
        e_R = skew_part_vee(Rt)  # vee(Rc^T R - R^T Rc)/2
        Wc_b = tmatvec(Rt, Wc)  # R^T Rc Wc
        e_W = w - Wc_b
        tau_d = -self.k_R * e_R - self.k_Omega * e_W
        M = tau_d + cross(w, matvec(J, w)) - matvec(J, cross(w, Wc_b) - tmatvec(Rt, Wc_dot))
        return ControlOutput(f, M, state_rate(z, {}, rate), A, Rc, Wc, Wc_dot, Rt, e_W, tau_d)


# ============================================================================= PX4 cascade
def _qmul(a: Float[Array, " 4"], b: Float[Array, " 4"]) -> Float[Array, " 4"]:
    """Hamilton product, scalar-first ``(w, x, y, z)``."""
    aw, av = a[0], a[1:]
    bw, bv = b[0], b[1:]
    return jnp.concatenate([jnp.reshape(aw * bw - dot(av, bv), (1,)), aw * bv + bw * av + cross(av, bv)])


def _qconj(q: Float[Array, " 4"]) -> Float[Array, " 4"]:
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], q.dtype)


def _canonical(q: Float[Array, " 4"]) -> Float[Array, " 4"]:
    """PX4 ``Quaternion::canonical``: the representative with ``w >= 0``."""
    return jnp.where(q[0] < 0.0, -q, q)


class PX4Cascade(AbstractController):
    r"""A PX4-style multicopter cascade (the structure of PX4's ``PositionControl``,
    ``AttitudeControl`` and ``RateControl`` classes, v1.13-v1.14), in physical units.

    Parameters are named after the PX4 parameters they mirror (lower case); the defaults are
    PX4's documented defaults as recalled when this was written (check them against a firmware's
    parameter reference before drawing conclusions about a particular vehicle).

    1. **Position P** (``MPC_XY_P``, ``MPC_Z_P``): ``v_sp = P (x* - x)``, the horizontal part
       limited to ``MPC_XY_VEL_MAX``, the vertical to ``[-MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN]``
       (e3 down, like PX4's NED).
    2. **Velocity PID** (``MPC_XY_VEL_P_ACC``, ``MPC_XY_VEL_I_ACC``, ``MPC_XY_VEL_D_ACC``,
       ``MPC_Z_VEL_P_ACC``, ``MPC_Z_VEL_I_ACC``, ``MPC_Z_VEL_D_ACC``):
       ``a_sp = P_acc e_v + i - D_acc v_dot``, the D term on the derivative of the *measured*
       velocity, not of the error (PX4's ``_vel_dot``, the velocity derivative low-passed at
       ``MPC_VELD_LP``): no kick when the velocity setpoint jumps.
    3. **Thrust** (``PositionControl::_accelerationControl``): body z axis
       ``normalize(-a_x, -a_y, g)`` tilt-limited to ``MPC_TILTMAX_AIR``, collective thrust
       ``m (a_z - g) / (e3 . b3)`` limited to ``[-T_max, -MPC_THR_MIN T_max]`` with
       ``T_max = m g / MPC_THR_HOVER``, then the horizontal part limited to
       ``sqrt(T_max^2 - T_z^2)`` (vertical priority). Integrator anti-windup as PX4: the vertical
       integrator freezes when the thrust is saturated in the direction of the error; the
       horizontal one uses tracking anti-windup with gain ``2 / MPC_XY_VEL_P_ACC``.
    4. **Attitude P with tilt priority** (``AttitudeControl::update``, ``MC_ROLL_P``,
       ``MC_PITCH_P``, ``MC_YAW_P``): the desired attitude is ``[b1, b2, b3]`` from the thrust
       direction and the yaw of ``R*`` (``bodyzToAttitude``); the reduced setpoint ``qd_red``
       turns the thrust axis along the shortest arc, the yaw part is mixed in with weight
       ``MC_YAW_P / MC_ROLL_P``, and ``rate_sp = P . 2 imag(canonical(q^-1 qd))``, limited to
       ``MC_ROLLRATE_MAX``, ``MC_PITCHRATE_MAX``, ``MC_YAWRATE_MAX`` (converted to rad/s).
    5. **Rate PID** (``MC_ROLLRATE_P/_I/_D``, ``MC_PITCHRATE_P/_I/_D``, ``MC_YAWRATE_P/_I/_D``):
       PX4's output is a *normalised* torque; here ``tau = J alpha_max (P e_w + i_w - D w_dot)``
       with ``alpha_max`` (rad/s^2, ``torque_authority``) the angular acceleration a unit
       normalised torque produces (the same scaling for all three terms). The D term acts on the
       derivative of the measured body rate, low-passed at ``IMU_DGYRO_CUTOFF`` (PX4's
       ``vehicle_angular_velocity`` angular acceleration), as ``RateControl::update`` does. The
       feed-forwards (``MC_*RATE_FF``) and the global gains ``MC_*RATE_K`` (1) are not modelled;
       the integrator stops growing beyond ``MC_RR_INT_LIM`` (same limit for all axes). No
       gyroscopic compensation (as PX4).

    **Filtered derivatives.** Each is a first-order filter state ``s`` carried in ``z``:
    ``s' = omega_c (y - s)`` and the derivative estimate ``y_dot = omega_c (y - s)``, i.e. the
    derivative through the low pass ``omega_c / (p + omega_c)``, ``omega_c = 2 pi f_c`` (the
    continuous counterpart of PX4's discrete filters; PX4's gyro-derivative low pass is second
    order, first order here). :meth:`initial_state` of a state starts ``s`` at the
    measured ``v``, ``w`` (what :func:`vtolpc.simulate` uses): no derivative kick at ``t = 0``.
    Started from ``initial_state()`` without a state (``s = 0``, for callers that do not know the
    state) a start with ``v0, w0 != 0`` kicks by ``-D omega_c y0``, decaying as ``exp(-omega_c t)``.
    Stability of the filters is a matter of the time step (not checked here): the rate
    filter's fast mode with the D loop closed is ``~ -(1 + alpha_max D) omega_c`` (-273 1/s at the
    defaults), so forward Euler in the digital mode needs ``T_s < 2 / ((1 + alpha_max D) omega_c)``
    (7.3 ms, a control rate above ~140 Hz; PX4 runs it at the gyro rate: on paper case 1, 200 Hz
    converges and 125 Hz diverges), and RK4 in the continuous mode roughly
    ``dt < 2.78 / ((1 + alpha_max D) omega_c)`` (10 ms; 8 ms converges, 10 ms already diverges).

    Parameters mirrored (lower case, ``_deg`` where PX4 uses degrees): ``MPC_XY_P``, ``MPC_Z_P``,
    ``MPC_XY_VEL_MAX``, ``MPC_Z_VEL_MAX_UP``, ``MPC_Z_VEL_MAX_DN``, ``MPC_XY_VEL_P_ACC``,
    ``MPC_XY_VEL_I_ACC``, ``MPC_XY_VEL_D_ACC`` (0.2), ``MPC_Z_VEL_P_ACC``, ``MPC_Z_VEL_I_ACC``,
    ``MPC_Z_VEL_D_ACC`` (0), ``MPC_VELD_LP`` (5 Hz), ``MPC_TILTMAX_AIR``, ``MPC_THR_HOVER``,
    ``MPC_THR_MIN``, ``MC_ROLL_P``, ``MC_PITCH_P``, ``MC_YAW_P``, ``MC_ROLLRATE_MAX``,
    ``MC_PITCHRATE_MAX``, ``MC_YAWRATE_MAX``, ``MC_ROLLRATE_P/_I/_D`` (D 0.003),
    ``MC_PITCHRATE_P/_I/_D`` (D 0.003), ``MC_YAWRATE_P/_I/_D`` (D 0), ``MC_RR_INT_LIM``,
    ``IMU_DGYRO_CUTOFF`` (30 Hz); plus ``torque_authority``. The D gains may be 0 (that term off;
    the cascade is then exactly the P/PI one), the other parameters must be > 0 (PX4's "0
    disables the filter" for the cutoffs is not offered: set the D gain to 0 instead).

    Internal state: ``z.feedback`` holds ``"velocity_integral"`` (3, m/s^2), ``"rate_integral"``
    (3, normalised), ``"velocity_filter"`` (3, m/s) and ``"rate_filter"`` (3, rad/s); ``z.goal``
    the goal's (a set point, a reference in time, a path: the feed-forwards are the goal's point's
    velocity and acceleration, the yaw that of its ``R*``).
    Quaternions are scalar-first ``(w, x, y, z)``. Not smooth (limits, canonicalisation): it is
    not meant to be an AC or a PMPC.

    ``ControlOutput``: ``Td`` the thrust setpoint (N), ``Rr`` the attitude setpoint, ``Rt = Rr^T R``;
    ``wr`` the *body-frame* rate setpoint, ``wr_dot = 0``, ``wt = w - wr`` (not ``w - Rt^T wr``),
    ``tau_d`` the rate-loop torque (= ``torque``).
    """

    vehicle: Vehicle
    goal: AbstractGoal
    mpc_xy_p: float = eqx.field(static=True, default=0.95)
    mpc_z_p: float = eqx.field(static=True, default=1.0)
    mpc_xy_vel_max: float = eqx.field(static=True, default=12.0)
    mpc_z_vel_max_up: float = eqx.field(static=True, default=3.0)
    mpc_z_vel_max_dn: float = eqx.field(static=True, default=1.5)
    mpc_xy_vel_p_acc: float = eqx.field(static=True, default=1.8)
    mpc_xy_vel_i_acc: float = eqx.field(static=True, default=0.4)
    mpc_z_vel_p_acc: float = eqx.field(static=True, default=4.0)
    mpc_z_vel_i_acc: float = eqx.field(static=True, default=2.0)
    mpc_xy_vel_d_acc: float = eqx.field(static=True, default=0.2)
    mpc_z_vel_d_acc: float = eqx.field(static=True, default=0.0)
    mpc_veld_lp: float = eqx.field(static=True, default=5.0)
    mpc_tiltmax_air_deg: float = eqx.field(static=True, default=45.0)
    mpc_thr_hover: float = eqx.field(static=True, default=0.5)
    mpc_thr_min: float = eqx.field(static=True, default=0.12)
    mc_roll_p: float = eqx.field(static=True, default=6.5)
    mc_pitch_p: float = eqx.field(static=True, default=6.5)
    mc_yaw_p: float = eqx.field(static=True, default=2.8)
    mc_rollrate_max_deg: float = eqx.field(static=True, default=220.0)
    mc_pitchrate_max_deg: float = eqx.field(static=True, default=220.0)
    mc_yawrate_max_deg: float = eqx.field(static=True, default=200.0)
    mc_rollrate_p: float = eqx.field(static=True, default=0.15)
    mc_rollrate_i: float = eqx.field(static=True, default=0.2)
    mc_pitchrate_p: float = eqx.field(static=True, default=0.15)
    mc_pitchrate_i: float = eqx.field(static=True, default=0.2)
    mc_yawrate_p: float = eqx.field(static=True, default=0.2)
    mc_yawrate_i: float = eqx.field(static=True, default=0.1)
    mc_rollrate_d: float = eqx.field(static=True, default=0.003)
    mc_pitchrate_d: float = eqx.field(static=True, default=0.003)
    mc_yawrate_d: float = eqx.field(static=True, default=0.0)
    imu_dgyro_cutoff: float = eqx.field(static=True, default=30.0)
    mc_rr_int_lim: float = eqx.field(static=True, default=0.3)
    torque_authority: float = eqx.field(static=True, default=150.0)

    D_GAINS = ("mpc_xy_vel_d_acc", "mpc_z_vel_d_acc", "mc_rollrate_d", "mc_pitchrate_d", "mc_yawrate_d")
    """The parameters that may be 0 (a D term switched off)."""

    def __init__(self, vehicle: Vehicle | None = None, goal: AbstractGoal | Target | None = None, **params: float):
        vehicle = check_vehicle("PX4Cascade", vehicle)
        goal = as_goal(goal, "PX4Cascade")
        names = {f.name for f in self.__dataclass_fields__.values()} - {"vehicle", "goal"}
        unknown = set(params) - names
        if unknown:
            raise TypeError(f"PX4Cascade got unknown parameters {sorted(unknown)}; known: {sorted(names)}.")
        for name in sorted(names):
            default = type(self).__dataclass_fields__[name].default
            check = nonnegative_scalar if name in self.D_GAINS else positive_scalar
            setattr(self, name, float(check(params.get(name, default), f"PX4Cascade {name}")))
        if not self.mpc_tiltmax_air_deg < 90.0:
            raise ValueError(f"PX4Cascade mpc_tiltmax_air_deg must be < 90, got {self.mpc_tiltmax_air_deg:g}.")
        if not self.mpc_thr_hover < 1.0 or not self.mpc_thr_min < self.mpc_thr_hover:
            raise ValueError(
                "PX4Cascade needs 0 < mpc_thr_min < mpc_thr_hover < 1 (normalised thrust), got "
                f"mpc_thr_min = {self.mpc_thr_min:g}, mpc_thr_hover = {self.mpc_thr_hover:g}."
            )
        spd_matrix(vehicle.inertia, "PX4Cascade vehicle inertia")
        self.vehicle = vehicle
        self.goal = goal

    @property
    def hybrid(self) -> bool:
        return False

    def initial_state(self, state: State | None = None) -> ControllerState:
        """Integrators at 0, derivative filters at the measured ``v`` and ``w`` (no kick at
        ``t = 0``; at 0 when the state is unknown), the goal's state at the initial position."""
        dtype = jnp.result_type(float) if state is None else jnp.result_type(state.v)
        zero = jnp.zeros(3, dtype)
        feedback = {
            "velocity_integral": zero,
            "rate_integral": zero,
            "velocity_filter": zero if state is None else state.v,
            "rate_filter": zero if state is None else state.w,
        }
        return ControllerState.make(feedback, self.goal.initial_state(None if state is None else state.x), dtype=dtype)

    def jump(self, state: State, z: ControllerState) -> ControllerState:
        return z

    @property
    def velocity_cutoff(self) -> float:
        """``omega_c`` of the velocity derivative filter (rad/s): ``2 pi MPC_VELD_LP``."""
        return 2.0 * np.pi * self.mpc_veld_lp

    @property
    def rate_cutoff(self) -> float:
        """``omega_c`` of the body-rate derivative filter (rad/s): ``2 pi IMU_DGYRO_CUTOFF``."""
        return 2.0 * np.pi * self.imu_dgyro_cutoff

    def derivative_estimates(self, state: State, z: ControllerState) -> tuple[Vector3, Vector3]:
        """``(v_dot, w_dot)``: the filtered derivatives of the measured ``v`` and ``w`` that the D terms
        use, ``omega_c (y - s)`` with the filter states ``s`` (``z.feedback["velocity_filter"]``,
        ``["rate_filter"]``); they are also the filter states' rates."""
        fb = z.feedback
        return self.velocity_cutoff * (state.v - fb["velocity_filter"]), self.rate_cutoff * (
            state.w - fb["rate_filter"]
        )

    @property
    def thrust_max(self) -> Scalar:
        """``T_max = m g / MPC_THR_HOVER`` (N)."""
        return self.vehicle.mass * self.vehicle.gravity / self.mpc_thr_hover

    # ------------------------------------------------------------------ position and velocity
    def _thrust_setpoint(
        self,
        x: Vector3,
        v: Vector3,
        i_vel: Vector3,
        v_dot: Vector3,
        sp: tuple[Vector3, Vector3 | None, Vector3 | None],
    ) -> tuple[Vector3, Vector3]:
        """``Td`` and the velocity integrator's rate for the setpoint ``sp = (x*, x*', x*'')``: PX4's
        velocity feed-forward ``x*'`` is added to the P output before the velocity limits, the
        acceleration feed-forward ``x*''`` to the velocity loop's output."""
        m, g = self.vehicle.mass, self.vehicle.gravity
        xd, vd, ad = sp
        err = xd - x
        v_xy = self.mpc_xy_p * err[:2]
        if vd is not None:
            v_xy = v_xy + vd[:2]
        n_xy = jnp.sqrt(_dot2(v_xy) + 1e-300)
        v_xy = v_xy * jnp.minimum(1.0, self.mpc_xy_vel_max / n_xy)
        v_z = self.mpc_z_p * err[2] if vd is None else self.mpc_z_p * err[2] + vd[2]
        v_z = jnp.clip(v_z, -self.mpc_z_vel_max_up, self.mpc_z_vel_max_dn)
        v_sp = jnp.concatenate([v_xy, v_z[None]])
        e_v = v_sp - v
        p_acc = jnp.array([self.mpc_xy_vel_p_acc, self.mpc_xy_vel_p_acc, self.mpc_z_vel_p_acc], v.dtype)
        i_acc = jnp.array([self.mpc_xy_vel_i_acc, self.mpc_xy_vel_i_acc, self.mpc_z_vel_i_acc], v.dtype)
        a_sp = p_acc * e_v + i_vel
        if self.mpc_xy_vel_d_acc or self.mpc_z_vel_d_acc:  # D on the measured velocity (PX4 _vel_dot)
            a_sp = (
                a_sp - jnp.array([self.mpc_xy_vel_d_acc, self.mpc_xy_vel_d_acc, self.mpc_z_vel_d_acc], v.dtype) * v_dot
            )
        if ad is not None:  # PX4's acceleration feed-forward (_acc_sp)
            a_sp = a_sp + ad
        # _accelerationControl: tilt-limited body z, collective thrust along it
        b3 = normalize(jnp.array([-a_sp[0], -a_sp[1], g]))
        b3 = _limit_tilt(b3, math.radians(self.mpc_tiltmax_air_deg))
        t_max, t_min = self.thrust_max, self.mpc_thr_min * self.thrust_max
        c = m * (a_sp[2] - g) / b3[2]
        c = jnp.minimum(c, -t_min)
        T = c * b3
        # _velocityControl saturation: vertical priority, then horizontal margin
        Tz = jnp.clip(T[2], -t_max, -t_min)
        vz_err = e_v[2]
        freeze = ((T[2] >= -t_min) & (vz_err >= 0.0)) | ((T[2] <= -t_max) & (vz_err <= 0.0))
        T_xy = T[:2]
        t_xy_max = jnp.sqrt(jnp.maximum(t_max * t_max - Tz * Tz, 0.0))
        n_txy = jnp.sqrt(_dot2(T_xy) + 1e-300)
        T_xy = T_xy * jnp.minimum(1.0, t_xy_max / n_txy)
        Td = jnp.concatenate([T_xy, Tz[None]])
        # integrators: vertical conditional freeze, horizontal tracking anti-windup (PX4)
        acc_xy_produced = T_xy / m  # acceleration the limited thrust produces (horizontal; Td is the force)
        arw = 2.0 / self.mpc_xy_vel_p_acc
        e_xy = e_v[:2] - arw * (a_sp[:2] - acc_xy_produced)
        e_z = jnp.where(freeze, 0.0, vz_err)
        i_dot = i_acc * jnp.concatenate([e_xy, e_z[None]])
        return Td, i_dot

    # ------------------------------------------------------------------ attitude
    def _attitude_setpoint(self, Td: Vector3, target: Target | InstantTarget) -> Matrix3:
        """``bodyzToAttitude``: ``b3 = -Td/|Td|``, the yaw of the goal's ``R*`` (``Rz(psi*)`` of a moving goal)."""
        b3 = -normalize(Td)
        yaw_y = target.attitude[:, 1] * np.array([1.0, 1.0, 0.0], np.float32)  # (-sin psi, cos psi, 0)
        b1 = normalize(cross(yaw_y, b3))
        b2 = cross(b3, b1)
        return columns(b1, b2, b3)

    def _rate_setpoint(self, R: Matrix3, Rd: Matrix3) -> Vector3:
        q = quaternion_from_rotation(R)
        qd = quaternion_from_rotation(Rd)
        e_z, e_zd = R[:, 2], Rd[:, 2]
        # shortest rotation (world frame) from e_z to e_zd
        arc = jnp.concatenate([jnp.reshape(1.0 + dot(e_z, e_zd), (1,)), cross(e_z, e_zd)])
        arc = arc * jax.lax.rsqrt(jnp.maximum(dot(arc[1:], arc[1:]) + arc[0] * arc[0], 1e-300))
        # PX4 falls back to the full setpoint when the arc is a half turn about a horizontal axis;
        # PX4's Quatf(v1, v2) picks such an axis for exactly opposite vectors, so include that case
        opposite = (jnp.abs(arc[1]) > 1.0 - 1e-5) | (jnp.abs(arc[2]) > 1.0 - 1e-5) | (1.0 + dot(e_z, e_zd) < 1e-12)
        qd_red = jnp.where(opposite, qd, _qmul(arc, q))
        q_mix = _canonical(_qmul(_qconj(qd_red), qd))
        rp = 0.5 * (self.mc_roll_p + self.mc_pitch_p)
        yaw_w = min(max(self.mc_yaw_p / rp, 0.0), 1.0)
        qw = jnp.clip(q_mix[0], -1.0, 1.0)
        qz = jnp.clip(q_mix[3], -1.0, 1.0)
        mix = jnp.array([jnp.cos(yaw_w * jnp.arccos(qw)), 0.0, 0.0, jnp.sin(yaw_w * jnp.arcsin(qz))])
        qd_full = _qmul(qd_red, mix)
        qe = _canonical(_qmul(_qconj(q), qd_full))
        eq = 2.0 * qe[1:]
        gain = jnp.array([self.mc_roll_p, self.mc_pitch_p, rp], R.dtype)  # PX4 sets the yaw gain to the roll/pitch gain
        lim = jnp.array(
            np.radians([self.mc_rollrate_max_deg, self.mc_pitchrate_max_deg, self.mc_yawrate_max_deg]), R.dtype
        )
        return jnp.clip(gain * eq, -lim, lim)

    # ------------------------------------------------------------------ rate loop
    def rate_control(self, rate_sp: Vector3, w: Vector3, i_rate: Vector3, w_dot: Vector3) -> tuple[Vector3, Vector3]:
        """``RateControl::update``: torque ``J alpha_max (P e_w + i - D w_dot)`` (N m) and ``i'``.

        ``w_dot`` is the (filtered) derivative of the measured rate, :meth:`derivative_estimates`.
        """
        e_w = rate_sp - w
        kp = jnp.array([self.mc_rollrate_p, self.mc_pitchrate_p, self.mc_yawrate_p], w.dtype)
        ki = jnp.array([self.mc_rollrate_i, self.mc_pitchrate_i, self.mc_yawrate_i], w.dtype)
        torque_n = kp * e_w + i_rate
        if self.mc_rollrate_d or self.mc_pitchrate_d or self.mc_yawrate_d:
            torque_n = (
                torque_n - jnp.array([self.mc_rollrate_d, self.mc_pitchrate_d, self.mc_yawrate_d], w.dtype) * w_dot
            )
        lim = self.mc_rr_int_lim
        grow = ki * e_w
        i_rate_dot = jnp.where((jnp.abs(i_rate) >= lim) & (i_rate * grow > 0.0), 0.0, grow)
        return matvec(self.vehicle.inertia, self.torque_authority * torque_n), i_rate_dot

    def __call__(self, state: State, z: ControllerState) -> ControlOutput:
        x, v, R, w = state
        i_vel, i_rate = z.feedback["velocity_integral"], z.feedback["rate_integral"]
        v_dot, w_dot = self.derivative_estimates(state, z)
        instant = self.goal.instant(x, z.goal)
        sp = (instant.position, instant.velocity, instant.acceleration)
        Td, i_vel_dot = self._thrust_setpoint(x, v, i_vel, v_dot, sp)
        Rd = self._attitude_setpoint(Td, instant.target)
        rate_sp = self._rate_setpoint(R, Rd)
        tau, i_rate_dot = self.rate_control(rate_sp, w, i_rate, w_dot)
        Rt = tmatmul(Rd, R)
        feedback = {  # s' = omega_c (y - s) = the estimates
            "velocity_integral": i_vel_dot,
            "rate_integral": i_rate_dot,
            "velocity_filter": v_dot,
            "rate_filter": w_dot,
        }
        z_dot = state_rate(z, feedback, instant.rate)
        return ControlOutput(norm(Td), tau, z_dot, Td, Rd, rate_sp, jnp.zeros(3, tau.dtype), Rt, w - rate_sp, tau)


def _dot2(a: Float[Array, " n"]) -> Scalar:
    return a[0] * a[0] + a[1] * a[1]


def _limit_tilt(b3: Vector3, tilt_max: ScalarLike) -> Vector3:
    """PX4 ``ControlMath::limitTilt``: rotate ``b3`` toward ``e3`` so its angle to ``e3`` is <= ``tilt_max``."""
    cos_t = jnp.clip(b3[2], -1.0, 1.0)
    angle = jnp.arccos(cos_t)
    xy = jnp.array([b3[0], b3[1], 0.0])
    n_xy = jnp.sqrt(_dot2(b3) + 1e-300)
    a = jnp.minimum(angle, tilt_max)
    limited = jnp.sin(a) * xy / n_xy + jnp.cos(a) * E3_EXACT
    return jnp.where(angle > tilt_max, limited, b3)
