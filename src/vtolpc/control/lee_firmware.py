r"""The Crazyflie firmware's Lee controller (``controller_lee.c``), tracking a reference, in vtolpc's frame.

The firmware implements the geometric controller of Lee, Leok & McClamroch (IEEE CDC 2010) with
integral terms and its own handling of the set point. Written in the firmware's z-up frames and
carried to vtolpc's e3-down ones by ``P = diag(1, -1, -1)`` (eq. F1 of
:mod:`vtolpc.flightlogs.frames`; every gain is diagonal, so ``P K P = K``), one evaluation is:

.. math::
    e_p &= \operatorname{clip}(x^* - x, \pm\ell_p), \qquad e_v = \operatorname{clip}(v^* - v, \pm\ell_v), \\
    A &= \ddot x^* - g e_3 + K_D e_v + K_P e_p + K_I i_p, \qquad f = -m\, A \cdot R e_3, \tag{L1} \\
    b_{3d} &= -A/|A| \ (f > 0;\ e_3 \text{ otherwise}),\quad
    b_{2d} = \frac{b_{3d}\times c_\psi}{|b_{3d}\times c_\psi|},\quad b_{1d} = b_{2d}\times b_{3d},
    \quad c_\psi = (\cos\psi^*, \sin\psi^*, 0), \tag{L2} \\
    h &= \frac{m}{f}\big(\dddot x^* - (b_{3d}\cdot\dddot x^*)\, b_{3d}\big), \qquad
    \omega_d = (h\cdot b_{2d},\ -h\cdot b_{1d},\ \dot\psi^*\, b_{3d}\cdot e_3), \qquad
    \omega_r = R^T R_d\, \omega_d, \tag{L3} \\
    e_R &= \tfrac12 \operatorname{vee}(R_d^T R - R^T R_d), \qquad
    \tau = -K_R e_R - K_\omega(\omega - \omega_r) - K_{IR}\, i_R + \omega\times J\omega, \tag{L4}

with the integrals ``i_p' = e_p`` and ``i_R' = e_R`` (the firmware adds ``e dt`` at each of its
500 Hz steps). Differences from :class:`~vtolpc.LeeGeometricController`: the thrust is ``m`` times
the projection of the *acceleration* ``A`` (the position gains are accelerations per metre, not
forces), the errors are clipped (``Kpos_P_limit``, ``Kpos_D_limit``, 100 in the firmware: inert in
flight), there are position and attitude integrals, ``omega_r`` uses the reference's jerk but the
torque has no ``omega_r'`` term (the firmware's ``J (w x w_r)`` comment is not in its sum), and
``b_{3d}`` falls back to ``e_3`` when ``f <= 0``. The firmware's reset of the integrals while
``f < 0.01 N`` (on the ground) is not modelled. The desired yaw is ``psi*`` of the reference.

Its goal is the reference in time (:class:`~vtolpc.control.goals.TrackReference`, smoothness not
required: a recorded set-point stream is flown as the firmware flew it), so ``z.goal`` is the
clock; ``z.feedback`` holds ``"position_integral"`` (``i_p``, 3, m s) and
``"attitude_integral"`` (``i_R``, 3, rad s).

``ControlOutput``: ``Td = m A``, ``Rr = R_d``, ``wr = omega_d``, ``wr_dot = 0``, ``Rt = R_d^T R``,
``wt = omega - omega_r``, ``tau_d`` the feedback part of (L4) (without ``omega x J omega``).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from vtolpc.control.base import AbstractController, ControlOutput
from vtolpc.control.goals import AbstractGoal, TrackReference
from vtolpc.control.state import ControllerState, state_rate
from vtolpc.geometry.linalg import E3_EXACT, columns, cross, dot, normalize, tmatmul, tmatvec
from vtolpc.geometry.rotations import skew_part_vee
from vtolpc.geometry.types import Matrix3, Vector3, Vector3Like
from vtolpc.model.vehicle import State, Vehicle
from vtolpc.references.base import AbstractReference, time_derivatives
from vtolpc.validation import as_float_array, positive_scalar

__all__ = ["CrazyflieLee", "FIRMWARE_DEFAULTS", "FIRMWARE_INERTIA", "lee_torque"]

FIRMWARE_DEFAULTS = dict(
    Kpos_P=(7.0, 7.0, 7.0),
    Kpos_D=(4.0, 4.0, 4.0),
    Kpos_I=(0.0, 0.0, 0.0),
    KR=(0.007, 0.007, 0.008),
    Kw=(0.00115, 0.00115, 0.002),
    KI=(0.03, 0.03, 0.03),
)
"""The firmware's default gains (``controller_lee.c``), for its default inertia
``J = diag(16.571710, 16.655602, 29.261652) 1e-6 kg m^2`` (Förster 2015)."""

FIRMWARE_INERTIA = (16.571710e-6, 16.655602e-6, 29.261652e-6)
ERROR_LIMIT = 100.0  # Kpos_P_limit and Kpos_D_limit of the firmware (m, m/s)


def _gain(value: float | Vector3Like, name: str) -> jnp.ndarray:
    a = as_float_array(value, name)
    a = np.full(3, float(a)) if a.shape == () else a
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name} must be a number or 3 numbers, finite and >= 0, got {value!r}.")
    return jnp.asarray(a)


def lee_torque(
    R: Matrix3,
    w: Vector3,
    Rd: Matrix3,
    w_r: Vector3,
    i_R: Vector3,
    KR: Vector3,
    Kw: Vector3,
    KI: Vector3,
    J: Vector3,
) -> tuple[Vector3, Vector3, Vector3]:
    """Eq. (L4): ``(tau, tau_d, e_R)`` for the attitude ``R``, rates ``w`` (body), desired attitude
    ``Rd``, reference rates ``w_r`` (body), integral ``i_R`` and the diagonal inertia ``J`` (3,)."""
    e_R = skew_part_vee(tmatmul(Rd, R))
    tau_d = -KR * e_R - Kw * (w - w_r) - KI * i_R
    return tau_d + cross(w, J * w), tau_d, e_R


class CrazyflieLee(AbstractController):
    """The firmware Lee controller, eqs. (L1)-(L4), tracking ``reference``.

    Parameters
    ----------
    vehicle : Vehicle
        The firmware's mass (``ctrlLee.mass``) and inertia ``J`` (diagonal used).
    reference : AbstractReference
        ``x*(t)`` (its velocity, acceleration and jerk by AD) and ``psi*(t)``.
    Kpos_P, Kpos_D, Kpos_I : float or (3,)
        Position, velocity and integral gains (1/s^2, 1/s, 1/s^3), >= 0.
    KR, Kw, KI : float or (3,)
        Attitude, rate and attitude-integral gains (N m, N m s, N m/s), >= 0.
    error_limit : float
        ``Kpos_P_limit = Kpos_D_limit`` (100 in the firmware).
    """

    vehicle: Vehicle
    goal: AbstractGoal
    Kpos_P: jnp.ndarray
    Kpos_D: jnp.ndarray
    Kpos_I: jnp.ndarray
    KR: jnp.ndarray
    Kw: jnp.ndarray
    KI: jnp.ndarray
    error_limit: jnp.ndarray

    def __init__(
        self,
        vehicle: Vehicle,
        reference: AbstractReference,
        Kpos_P: float | Vector3Like,
        Kpos_D: float | Vector3Like,
        Kpos_I: float | Vector3Like,
        KR: float | Vector3Like,
        Kw: float | Vector3Like,
        KI: float | Vector3Like,
        error_limit: float = ERROR_LIMIT,
    ):
        if not isinstance(vehicle, Vehicle):
            raise TypeError(f"CrazyflieLee vehicle must be a Vehicle, got {type(vehicle).__name__}.")
        if not isinstance(reference, AbstractReference):
            raise TypeError(f"CrazyflieLee reference must be an AbstractReference, got {type(reference).__name__}.")
        gains = dict(Kpos_P=Kpos_P, Kpos_D=Kpos_D, Kpos_I=Kpos_I, KR=KR, Kw=Kw, KI=KI)
        for key, val in gains.items():
            setattr(self, key, _gain(val, f"CrazyflieLee {key}"))
        self.error_limit = jnp.asarray(positive_scalar(error_limit, "CrazyflieLee error_limit"))
        self.vehicle = vehicle
        self.goal = TrackReference(reference, check_authority=False, check_smoothness=False)

    @property
    def reference(self) -> AbstractReference:
        """The reference tracked (the goal's)."""
        return self.goal.reference

    @property
    def hybrid(self) -> bool:
        return False

    def initial_state(self, state: State | None = None) -> ControllerState:
        """The integrals at 0 and the clock at 0."""
        zero = jnp.zeros(3)
        feedback = {"position_integral": zero, "attitude_integral": zero}
        return ControllerState.make(feedback, self.goal.initial_state())

    def jump(self, state: State, z: ControllerState) -> ControllerState:
        return z

    def __call__(self, state: State, z: ControllerState) -> ControlOutput:
        x, v, R, w = state
        m, g = self.vehicle.mass, self.vehicle.gravity
        J = jnp.diagonal(self.vehicle.inertia)
        t = z.goal["clock"]
        xr, vr, ar, jr = time_derivatives(self.reference.position, t, 3)
        psi, psi_dot = time_derivatives(self.reference.heading, t, 1)
        lim = self.error_limit
        e_p = jnp.clip(xr - x, -lim, lim)
        e_v = jnp.clip(vr - v, -lim, lim)
        A = ar - g * E3_EXACT + self.Kpos_D * e_v + self.Kpos_P * e_p + self.Kpos_I * z.feedback["position_integral"]
        f = -m * dot(A, R[:, 2])
        b3 = jnp.where(f > 0.0, -normalize(A), E3_EXACT)
        c_psi = jnp.stack([jnp.cos(psi), jnp.sin(psi), jnp.zeros_like(psi)])
        b2 = normalize(cross(b3, c_psi))
        b1 = cross(b2, b3)
        Rd = columns(b1, b2, b3)
        h = (m / jnp.where(f != 0.0, f, 1.0)) * (jr - dot(b3, jr) * b3) * (f != 0.0)
        w_d = jnp.stack([dot(h, b2), -dot(h, b1), psi_dot * b3[2]])
        Rt = tmatmul(Rd, R)
        w_r = tmatvec(Rt, w_d)
        tau, tau_d, e_R = lee_torque(R, w, Rd, w_r, z.feedback["attitude_integral"], self.KR, self.Kw, self.KI, J)
        z_dot = state_rate(
            z, {"position_integral": e_p, "attitude_integral": e_R}, {"clock": jnp.ones((), jnp.result_type(t))}
        )
        return ControlOutput(f, tau, z_dot, m * A, Rd, w_d, jnp.zeros(3, tau.dtype), Rt, w - w_r, tau_d)
