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

Both track a time-varying reference ``(x*(t), psi*(t))`` when given one (``reference=``), with
the clock ``t`` as the last entry of ``z`` (``t' = 1``), as the tracking composition
(:class:`~vtolpc.control.tracking.TrackingController`) does: Lee's controller with
``x_d = x*(t)``, its feedforward ``m x_d''`` and ``b1d(t) = (cos psi*, sin psi*, 0)``, the desired
attitude's ``Omega_c, Omega_c'`` (the explicit time derivatives of the reference included) by
nested forward-mode AD along the closed loop; the PX4 cascade with PX4's velocity and
acceleration feed-forwards ``x*'(t)``, ``x*''(t)`` and the yaw setpoint ``psi*(t)``. Every
derivative of the reference comes from AD (:func:`~vtolpc.references.base.time_derivatives`).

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

from vtolpc.control.composition import AbstractController, ControlOutput, nominal_vehicle_and_target
from vtolpc.control.tracking import clock_reference_description, reference_samples, start_target
from vtolpc.geometry.linalg import E3_EXACT, columns, cross, dot, matvec, norm, normalize, tmatmul, tmatvec
from vtolpc.geometry.rotations import skew_part_vee
from vtolpc.model.target import Target
from vtolpc.model.vehicle import State, Vehicle
from vtolpc.references.base import AbstractReference, require_continuity, time_derivatives
from vtolpc.validation import nonnegative_scalar, positive_scalar, spd_matrix

__all__ = ["LeeGeometricController", "PX4Cascade"]


class _ClockedBaseline(AbstractController):
    """A baseline that flies to the set point ``target``, or tracks ``reference`` with its clock
    ``t`` as the last entry of ``z``: the reference's bookkeeping, shared by both baselines."""

    reference: eqx.AbstractVar[AbstractReference | None]

    @property
    def follows_reference(self) -> bool:
        """Whether it tracks a time-varying ``reference``."""
        return self.reference is not None

    def reference_point(self, t, z):
        """``x*(t)`` when tracking, else the set point."""
        return self.target.position if self.reference is None else self.reference.position(t)

    def describe_reference(self) -> dict | None:
        return None if self.reference is None else clock_reference_description(self.reference, self.target)

    def reference_samples(self, t, z=None) -> dict:
        return {} if self.reference is None else reference_samples(self.reference, t)


# ============================================================================= Lee et al. 2010
class LeeGeometricController(_ClockedBaseline):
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
    target : Target
        Set point ``(x*, R*)``; ``b1d = R* e1``.
    k_x, k_v : float
        Position and velocity gains (N/m, N s/m). Default: the values of the paper's numerical example
        (``k_x = 16 m``, ``k_v = 5.6 m`` for ``m = 4.34`` kg) scaled to the vehicle's mass:
        ``k_x = 3.687 m``, ``k_v = 1.290 m``.
    k_R, k_Omega : float
        Attitude gains. Default: the paper's ``k_R = 8.81``, ``k_Omega = 2.54`` for
        ``J ~ 0.0845`` kg m^2, scaled by ``J_max / 0.0845`` (same angular-acceleration response).
    reference : AbstractReference, optional
        Track ``x_d = x*(t)`` with ``b1d = (cos psi*(t), sin psi*(t), 0)``: Lee et al.'s tracking
        form, ``A = -k_x e_x - k_v e_v - m g e3 + m x_d''`` with ``e_v = v - x_d'``. ``z = (t,)``;
        ``target`` is then the reference's start.
    """

    vehicle: Vehicle
    target: Target
    k_x: jnp.ndarray
    k_v: jnp.ndarray
    k_R: jnp.ndarray
    k_Omega: jnp.ndarray
    reference: AbstractReference | None = None

    PAPER_MASS = 4.34
    PAPER_INERTIA = (0.0820, 0.0845, 0.1377)
    PAPER_GAINS = dict(k_x=16.0, k_v=5.6, k_R=8.81, k_Omega=2.54)

    def __init__(self, vehicle=None, target=None, k_x=None, k_v=None, k_R=None, k_Omega=None, *, reference=None):
        reference = _check_reference("LeeGeometricController", reference)
        if reference is not None:
            target = start_target(reference)
        vehicle, target = nominal_vehicle_and_target("LeeGeometricController", vehicle, target)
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
        if reference is not None:  # Omega_c' is the snap of the reference, through b3c
            require_continuity("LeeGeometricController", reference, can_allow=False)
        self.vehicle = vehicle
        self.target = target
        self.reference = reference

    @classmethod
    def paper(cls, target=None):
        """The paper's vehicle (``m = 4.34``, ``J = diag(0.0820, 0.0845, 0.1377)``) and gains."""
        veh = Vehicle(cls.PAPER_MASS, np.diag(cls.PAPER_INERTIA), 9.81)
        return cls(veh, target, **cls.PAPER_GAINS)

    @property
    def integral_dim(self) -> int:
        """1 (the clock ``t``) when tracking a reference, else 0."""
        return 0 if self.reference is None else 1

    def _desired(self, x, v, t):
        """``(A, Rc)`` at ``(x, v)`` and time ``t`` (``t`` unused for a set point)."""
        veh, tgt = self.vehicle, self.target
        if self.reference is None:
            A = -self.k_x * (x - tgt.position) - self.k_v * v - (veh.mass * veh.gravity) * E3_EXACT
            b1d = tgt.attitude[:, 0]
        else:
            xd, vd, ad = time_derivatives(self.reference.position, t, 2)
            A = -self.k_x * (x - xd) - self.k_v * (v - vd) + veh.mass * (ad - veh.gravity * E3_EXACT)
            psi = self.reference.heading(t)
            b1d = jnp.stack([jnp.cos(psi), jnp.sin(psi), jnp.zeros_like(psi)])
        b3 = -normalize(A)
        b2 = normalize(cross(b3, b1d))
        return A, columns(cross(b2, b3), b2, b3)

    def _jet(self, x, v, R, w, t):
        """``(A, Rc)`` and its first two time derivatives along the closed loop with ``f = -A.Re3``
        (and ``t' = 1``)."""
        m, g = self.vehicle.mass, self.vehicle.gravity
        b3 = R[:, 2]
        b3_dot = matvec(R, cross(w, E3_EXACT))
        A, _ = self._desired(x, v, t)
        f = -dot(A, b3)
        v_dot = g * E3_EXACT - (f / m) * b3
        _, A_dot = jax.jvp(lambda s: self._desired(x + s * v, v + s * v_dot, t + s)[0], (0.0,), (1.0,))
        f_dot = -dot(A_dot, b3) - dot(A, b3_dot)
        v_ddot = -(f_dot / m) * b3 - (f / m) * b3_dot

        def curve(s):
            s2 = 0.5 * s * s
            return self._desired(x + s * v + s2 * v_dot, v + s * v_dot + s2 * v_ddot, t + s)

        (val, d1), (_, d2) = jax.jvp(lambda s: jax.jvp(curve, (s,), (1.0,)), (0.0,), (1.0,))
        return val, d1, d2, f

    def __call__(self, state: State, z) -> ControlOutput:
        x, v, R, w = state
        J = self.vehicle.inertia
        t = z[-1] if self.reference is not None else jnp.zeros((), x.dtype)
        (A, Rc), (_, Rc_dot), (_, Rc_ddot), f = self._jet(x, v, R, w, t)
        Wc = skew_part_vee(tmatmul(Rc, Rc_dot))
        Wc_dot = skew_part_vee(tmatmul(Rc_dot, Rc_dot) + tmatmul(Rc, Rc_ddot))
        Rt = tmatmul(Rc, R)  # Rc^T R
        e_R = skew_part_vee(Rt)  # vee(Rc^T R - R^T Rc)/2
        Wc_b = tmatvec(Rt, Wc)  # R^T Rc Wc
        e_W = w - Wc_b
        tau_d = -self.k_R * e_R - self.k_Omega * e_W
        M = tau_d + cross(w, matvec(J, w)) - matvec(J, cross(w, Wc_b) - tmatvec(Rt, Wc_dot))
        return ControlOutput(f, M, jnp.ones((self.integral_dim,), M.dtype), A, Rc, Wc, Wc_dot, Rt, e_W, tau_d)


def _check_reference(owner: str, reference):
    """``reference`` itself if it is ``None`` or an :class:`AbstractReference`, else ``TypeError``."""
    if reference is not None and not isinstance(reference, AbstractReference):
        raise TypeError(f"{owner} reference must be an AbstractReference (or None), got {type(reference).__name__}.")
    return reference


# ============================================================================= PX4 cascade
def _qmul(a, b):
    """Hamilton product, scalar-first ``(w, x, y, z)``."""
    aw, av = a[0], a[1:]
    bw, bv = b[0], b[1:]
    return jnp.concatenate([jnp.reshape(aw * bw - dot(av, bv), (1,)), aw * bv + bw * av + cross(av, bv)])


def _qconj(q):
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], q.dtype)


def _quat(R):
    """Unit quaternion (scalar-first) of ``R`` (Shepperd's method, branch on the largest pivot)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cands = jnp.array([tr, R[0, 0], R[1, 1], R[2, 2]])
    k = jnp.argmax(cands)
    eps = 1e-300

    def q0():
        s = 2.0 * jnp.sqrt(jnp.maximum(1.0 + tr, eps))
        return jnp.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])

    def q1():
        s = 2.0 * jnp.sqrt(jnp.maximum(1.0 + R[0, 0] - R[1, 1] - R[2, 2], eps))
        return jnp.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])

    def q2():
        s = 2.0 * jnp.sqrt(jnp.maximum(1.0 - R[0, 0] + R[1, 1] - R[2, 2], eps))
        return jnp.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])

    def q3():
        s = 2.0 * jnp.sqrt(jnp.maximum(1.0 - R[0, 0] - R[1, 1] + R[2, 2], eps))
        return jnp.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])

    qs = jnp.stack([q0(), q1(), q2(), q3()])
    return qs[k]


def _canonical(q):
    """PX4 ``Quaternion::canonical``: the representative with ``w >= 0``."""
    return jnp.where(q[0] < 0.0, -q, q)


class PX4Cascade(_ClockedBaseline):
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
    order, first order here). :meth:`initial_integral_state_at` starts ``s`` at the
    measured ``v``, ``w`` (what :func:`vtolpc.simulate` uses): no derivative kick at ``t = 0``.
    Started from :meth:`initial_integral_state` (``s = 0``, for callers that do not know the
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

    Internal state ``z = (velocity integral (3, m/s^2), rate integral (3, normalised), velocity
    filter (3, m/s), rate filter (3, rad/s))``, dimension 12.
    Quaternions are scalar-first ``(w, x, y, z)``. Not smooth (limits, canonicalisation): it is
    not meant to be an AC or a PMPC.

    ``ControlOutput``: ``Td`` the thrust setpoint (N), ``Rr`` the attitude setpoint, ``Rt = Rr^T R``;
    ``wr`` the *body-frame* rate setpoint, ``wr_dot = 0``, ``wt = w - wr`` (not ``w - Rt^T wr``),
    ``tau_d`` the rate-loop torque (= ``torque``).
    """

    vehicle: Vehicle
    target: Target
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
    reference: AbstractReference | None = None

    D_GAINS = ("mpc_xy_vel_d_acc", "mpc_z_vel_d_acc", "mc_rollrate_d", "mc_pitchrate_d", "mc_yawrate_d")
    """The parameters that may be 0 (a D term switched off)."""

    def __init__(self, vehicle=None, target=None, *, reference=None, **params):
        reference = _check_reference("PX4Cascade", reference)
        if reference is not None:
            target = start_target(reference)
        vehicle, target = nominal_vehicle_and_target("PX4Cascade", vehicle, target)
        names = {f.name for f in self.__dataclass_fields__.values()} - {"vehicle", "target", "reference"}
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
        self.target = target
        self.reference = reference

    @property
    def integral_dim(self) -> int:
        """12, and the clock ``t`` as a 13th state when tracking a reference."""
        return 12 if self.reference is None else 13

    def initial_integral_state_at(self, state: State):
        """Integrators at 0, derivative filters at the measured ``v`` and ``w`` (no kick at ``t = 0``), clock at 0."""
        z = jnp.zeros(6, jnp.result_type(state.v))
        clock = jnp.zeros(self.integral_dim - 12, z.dtype)
        return jnp.concatenate([z, jnp.asarray(state.v), jnp.asarray(state.w), clock])

    def setpoint(self, t):
        """``(x*, x*', x*'', psi*)`` at time ``t``: the reference's by AD, or the set point at rest
        (``x*' = x*'' = None``: no feed-forward; ``psi* = None``: ``R*``'s yaw)."""
        if self.reference is None:
            return self.target.position, None, None, None
        xd, vd, ad = time_derivatives(self.reference.position, t, 2)
        return xd, vd, ad, self.reference.heading(t)

    @property
    def velocity_cutoff(self) -> float:
        """``omega_c`` of the velocity derivative filter (rad/s): ``2 pi MPC_VELD_LP``."""
        return 2.0 * np.pi * self.mpc_veld_lp

    @property
    def rate_cutoff(self) -> float:
        """``omega_c`` of the body-rate derivative filter (rad/s): ``2 pi IMU_DGYRO_CUTOFF``."""
        return 2.0 * np.pi * self.imu_dgyro_cutoff

    def derivative_estimates(self, state: State, z):
        """``(v_dot, w_dot)``: the filtered derivatives of the measured ``v`` and ``w`` that the D terms
        use, ``omega_c (y - s)`` with the filter states ``s = z[6:9], z[9:12]``; they are also the
        filter states' rates."""
        return self.velocity_cutoff * (state.v - z[6:9]), self.rate_cutoff * (state.w - z[9:12])

    @property
    def thrust_max(self):
        """``T_max = m g / MPC_THR_HOVER`` (N)."""
        return self.vehicle.mass * self.vehicle.gravity / self.mpc_thr_hover

    # ------------------------------------------------------------------ position and velocity
    def _thrust_setpoint(self, x, v, i_vel, v_dot, sp):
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
    def _attitude_setpoint(self, Td, psi):
        """``bodyzToAttitude``: ``b3 = -Td/|Td|``, yaw ``psi`` (``R*``'s for a set point)."""
        b3 = -normalize(Td)
        if self.reference is None:
            yaw_y = self.target.attitude[:, 1] * np.array([1.0, 1.0, 0.0], np.float32)  # (-sin psi, cos psi, 0)
        else:
            yaw_y = jnp.stack([-jnp.sin(psi), jnp.cos(psi), jnp.zeros_like(psi)])
        b1 = normalize(cross(yaw_y, b3))
        b2 = cross(b3, b1)
        return columns(b1, b2, b3)

    def _rate_setpoint(self, R, Rd):
        q = _quat(R)
        qd = _quat(Rd)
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
    def rate_control(self, rate_sp, w, i_rate, w_dot):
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

    def __call__(self, state: State, z) -> ControlOutput:
        x, v, R, w = state
        i_vel, i_rate = z[:3], z[3:6]
        v_dot, w_dot = self.derivative_estimates(state, z)
        xd, vd, ad, psi = self.setpoint(z[-1] if self.reference is not None else None)
        Td, i_vel_dot = self._thrust_setpoint(x, v, i_vel, v_dot, (xd, vd, ad))
        Rd = self._attitude_setpoint(Td, psi)
        rate_sp = self._rate_setpoint(R, Rd)
        tau, i_rate_dot = self.rate_control(rate_sp, w, i_rate, w_dot)
        Rt = tmatmul(Rd, R)
        clock = jnp.ones((self.integral_dim - 12,), tau.dtype)
        z_dot = jnp.concatenate([i_vel_dot, i_rate_dot, v_dot, w_dot, clock])  # s' = omega_c (y - s) = the estimates
        return ControlOutput(norm(Td), tau, z_dot, Td, Rd, rate_sp, jnp.zeros(3, tau.dtype), Rt, w - rate_sp, tau)


def _dot2(a):
    return a[0] * a[0] + a[1] * a[1]


def _limit_tilt(b3, tilt_max):
    """PX4 ``ControlMath::limitTilt``: rotate ``b3`` toward ``e3`` so its angle to ``e3`` is <= ``tilt_max``."""
    cos_t = jnp.clip(b3[2], -1.0, 1.0)
    angle = jnp.arccos(cos_t)
    xy = jnp.array([b3[0], b3[1], 0.0])
    n_xy = jnp.sqrt(_dot2(b3) + 1e-300)
    a = jnp.minimum(angle, tilt_max)
    limited = jnp.sin(a) * xy / n_xy + jnp.cos(a) * E3_EXACT
    return jnp.where(angle > tilt_max, limited, b3)
