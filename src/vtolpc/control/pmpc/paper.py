"""Point-mass position controllers, class PMPC (paper Def. 4.1).

A PMPC is a pair ``(phi, Td)``: an integral state ``z in R^p`` with ``z' = phi(x, v, z)`` and a
desired thrust ``T = Td(x, v, z)`` that globally stabilises the point mass
``x' = v, m v' = m g e3 + T`` with bounded thrust whose vertical component always points up
(``sup e3 . Td < 0``). Laws see the position error ``xt = x - x*``.

The three sample laws of the paper's Sec. VI-A are here:

* :class:`NestedSaturation`, eq. (9), static;
* :class:`NestedSaturationIntegral`, eq. (10), nested saturation with integral action, ``p = 3``;
* :class:`SaturatedPID`, eq. (11), saturated PID with anti-windup, ``p = 9`` (sign erratum).

Each also derives its hover equilibrium under a mass error (``hover_equilibrium``), which
:func:`~vtolpc.check_hover_authority` uses to reject gains that cannot hold hover.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from vtolpc.control.pmpc.authority import HoverEquilibrium, hover_deficit, propagate_levels
from vtolpc.control.pmpc.base import AbstractPMPC
from vtolpc.control.saturation import AbstractSaturation, TanhSaturation
from vtolpc.geometry.linalg import E3_EXACT
from vtolpc.geometry.types import Matrix3Like, ScalarLike, Vector3, Vector3Like
from vtolpc.model.vehicle import E3, Vehicle
from vtolpc.validation import positive_diagonal, positive_scalar

__all__ = ["NestedSaturation", "NestedSaturationIntegral", "SaturatedPID"]

_Level = tuple[str, float, Callable[[float], float]]
"""One saturation level of the hover-authority walk: ``(name, available, inverse)`` (:func:`propagate_levels`)."""


# --------------------------------------------------------------------------- shared pieces
def _check_saturation(name: str, sat: AbstractSaturation | None) -> AbstractSaturation:
    sat = TanhSaturation(5.0) if sat is None else sat
    if not isinstance(sat, AbstractSaturation):
        raise TypeError(f"{name} saturation must be an AbstractSaturation, got {type(sat).__name__}.")
    return sat


def _check_vertical_bound(name: str, sat: AbstractSaturation, scale: float, vehicle: Vehicle) -> None:
    m3 = float(np.asarray(sat.bound)[2]) * scale
    g = float(vehicle.gravity)
    if not m3 < g:
        raise ValueError(
            f"{name}: the vertical saturation bound M3 = {m3:g} must be < g = {g:g} so that the "
            f"thrust always points up (Def. 4.1, sup e3.Td < 0); lower M3 by at least {m3 - g:g}."
        )


def _check_cubic_hurwitz(name: str, poly: str, a2: ArrayLike, a1: ArrayLike, a0: ArrayLike) -> None:
    """``s^3 + a2 s^2 + a1 s + a0`` (positive coefficients) is Hurwitz iff ``a2 a1 > a0`` (Routh)."""
    lhs, rhs = np.asarray(a2) * np.asarray(a1), np.asarray(a0)
    bad = np.flatnonzero(~(lhs > rhs))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{name}: the linearisation at the set point, {poly}, is not Hurwitz in component {i + 1} "
            f"(Routh: a2*a1 > a0 needed): a2*a1 = {lhs[i]:.6g} <= a0 = {rhs[i]:.6g}, short by {rhs[i] - lhs[i]:.6g}."
        )


def _level(sat: AbstractSaturation, lam: ScalarLike | Vector3, s: Vector3) -> Vector3:
    """A saturation level ``lam sigma(s / lam)``: slope 1 at 0, bound ``lam M``.

    Written with the reciprocal ``1/lam``, which XLA hoists out of the simulator's loop; a division
    by a traced gain would stay in the loop (and in every derivative of it) as a separate kernel."""
    return lam * sat(s * (1.0 / lam))


def _vertical_level(sat: AbstractSaturation, lam: ScalarLike, name: str) -> _Level:
    """``(name, lam M3, y -> lam sigma3^{-1}(y / lam))`` for :func:`propagate_levels`."""
    lam = float(lam)
    M3 = float(np.asarray(sat.bound)[2])
    return name, lam * M3, lambda y: lam * float(sat.inverse(E3 * (y / lam))[2])


def _hover(
    law: AbstractPMPC,
    mass_ratio: float,
    vehicle: Vehicle,
    levels: Callable[[float], list[_Level]],
    finish: Callable[[float], tuple[np.ndarray, np.ndarray]],
) -> HoverEquilibrium:
    """Walk ``levels`` from the deficit; ``finish(preimage) -> (offset, z)`` builds the equilibrium."""
    d = hover_deficit(mass_ratio, vehicle.gravity)
    records, pre = propagate_levels(levels(d), d)
    offset, z = finish(pre) if pre is not None else (None, None)
    return HoverEquilibrium(type(law).__name__, float(mass_ratio), d, float(vehicle.mass), records, offset, z)


# --------------------------------------------------------------------------- eq. (9)
class NestedSaturation(AbstractPMPC):
    r"""Static nested-saturation position controller, paper eq. (9).

    .. math::
        T_d(x, v) = -m g e_3 - m\,\sigma\big(K_1 v + \lambda\,\sigma((K_2 \tilde x + K_3 v)/\lambda)\big)

    with ``xt = x - x*``, ``m`` the controller's nominal mass.

    Hover under a mass error (:meth:`hover_equilibrium`). With ``rho = m_true / m`` the outer
    saturation must output ``d = g (rho - 1)`` at ``v = 0``. An equilibrium exists iff

    * ``|d| < M3`` (outer level), and
    * ``|sigma3^{-1}(d)| < lam M3`` (inner level ``lam sigma(./lam)``);

    it then keeps the steady vertical offset (e3 down: a heavier vehicle sags)

    .. math:: \tilde x_3 = \frac{\lambda}{K_{2,3}}\,\sigma_3^{-1}\big(\sigma_3^{-1}(d)/\lambda\big).

    Paper gains, tanh: about 3.1 m at ``rho = 10/9`` (nominal 10 % light); at ``rho = 1.25``
    (nominal 20 % light) ``sigma3^{-1}(2.45) = 2.68 > lam M3 = 2``: no hover, the vehicle sinks.

    Parameters
    ----------
    K1, K2, K3 : float, (3,) or diagonal (3, 3)
        Positive definite diagonal gains. Paper: ``K1 = 2 I``, ``K2 = 0.4 I``, ``K3 = 0.2 I``.
    lam : float
        Inner saturation level ``lambda > 0`` (a scalar; the paper's "2/5 I" is 0.4).
    saturation : AbstractSaturation
        ``sigma``; default ``TanhSaturation(5.0)`` (the paper's ``M_i = 5``). ``M_3 < g`` is
        checked when the law is composed with a vehicle.
    """

    K1: jnp.ndarray
    K2: jnp.ndarray
    K3: jnp.ndarray
    lam: jnp.ndarray
    saturation: AbstractSaturation

    def __init__(
        self,
        K1: float | Vector3Like | Matrix3Like = 2.0,
        K2: float | Vector3Like | Matrix3Like = 0.4,
        K3: float | Vector3Like | Matrix3Like = 0.2,
        lam: float = 0.4,
        saturation: AbstractSaturation | None = None,
    ):
        self.K1 = jnp.asarray(positive_diagonal(K1, "NestedSaturation K1"))
        self.K2 = jnp.asarray(positive_diagonal(K2, "NestedSaturation K2"))
        self.K3 = jnp.asarray(positive_diagonal(K3, "NestedSaturation K3"))
        self.lam = jnp.asarray(positive_scalar(lam, "NestedSaturation lam"))
        self.saturation = _check_saturation("NestedSaturation", saturation)

    def thrust(self, xt: Vector3, v: Vector3, z: Float[Array, " 0"], vehicle: Vehicle) -> Vector3:
        sig = self.saturation
        inner = _level(sig, self.lam, self.K2 * xt + self.K3 * v)
        return -vehicle.mass * (vehicle.gravity * E3_EXACT + sig(self.K1 * v + inner))

    def check_vehicle(self, vehicle: Vehicle) -> None:
        _check_vertical_bound("NestedSaturation", self.saturation, 1.0, vehicle)

    def hover_equilibrium(self, mass_ratio: float, vehicle: Vehicle) -> HoverEquilibrium:
        sig = self.saturation

        def levels(d: float) -> list[_Level]:
            return [_vertical_level(sig, 1.0, "outer sigma (M3)"), _vertical_level(sig, self.lam, "lam sigma (lam*M3)")]

        def finish(k2_xt: float) -> tuple[np.ndarray, np.ndarray]:  # K2 xt3 = lam sigma^{-1}(sigma^{-1}(d) / lam)
            return E3 * (k2_xt / float(self.K2[2])), np.zeros(0)

        return _hover(self, mass_ratio, vehicle, levels, finish)


# --------------------------------------------------------------------------- eq. (10)
class NestedSaturationIntegral(AbstractPMPC):
    r"""Nested saturation with integral action, paper eq. (10).

    Teel's nested saturation for the triple integrator ``z -> xt -> v``, one level per integrator:

    .. math::
        z' &= \tilde x, \\
        T_d &= -m g e_3 - m\,\sigma\Big(K_{11} v + \lambda_1 \sigma\Big(\frac{K_{12}\tilde x + K_{22} v}{\lambda_1}
              + \frac{\lambda_2}{\lambda_1}\,\sigma\Big(\frac{K_{13} z + K_{23}\tilde x + K_{33} v}{\lambda_2}\Big)\Big)\Big)

    i.e. ``sigma(K11 v + S1(K12 xt + K22 v + S2(K13 z + K23 xt + K33 v)))`` with the levels
    ``S_k(s) = lam_k sigma(s / lam_k)`` (slope 1 at 0, bound ``lam_k M``). The paper gives no gains.

    Hover under a mass error (:meth:`hover_equilibrium`). At an equilibrium ``z' = xt = 0`` and
    ``v = 0``, so with ``d = g (rho - 1)``, ``rho = m_true / m``, the integrator must supply the
    whole deficit through all three levels. An equilibrium exists iff

    * outer: ``|d| < M3``; let ``s0 = sigma3^{-1}(d)``;
    * level 1: ``|s0| < lam1 M3``; let ``s1 = lam1 sigma3^{-1}(s0 / lam1)``;
    * level 2: ``|s1| < lam2 M3``; then ``K13 z3 = lam2 sigma3^{-1}(s1 / lam2)``,

    and the position offset is zero. With the defaults (tanh, ``M = 5``) at ``rho = 1.25``:
    ``|d| = 2.45 < 5``, ``s0 = 2.68 < 10``, ``s1 = 2.75 < 7.5``, ``z3 = 14.4`` m s.

    Linearisation at the set point (``sigma' = 1``): ``z''' = -(K11+K22+K33) z'' - (K12+K23) z'
    - K13 z`` per axis, Hurwitz iff ``(K11+K22+K33)(K12+K23) > K13`` (checked).

    Parameters
    ----------
    K11, K12, K22, K13, K23, K33 : float, (3,) or diagonal (3, 3)
        Positive definite diagonal gains: the outer level sees ``K11 v``, level ``lam1``
        ``K12 xt + K22 v``, level ``lam2`` ``K13 z + K23 xt + K33 v``.
        Defaults ``K11 = 2, K12 = 1, K22 = 1, K13 = 0.2, K23 = 0.6, K33 = 0.4``:
        linearisation poles ``-0.23, -0.31, -2.87`` per axis.
    lam1, lam2 : float
        Level bounds ``lam_k > 0``; defaults ``lam1 = 2``, ``lam2 = 1.5``.
    saturation : AbstractSaturation
        ``sigma``; default ``TanhSaturation(5.0)``. ``M_3 < g`` is checked with the vehicle.

    Notes
    -----
    These defaults were kept after checking them on the full vehicle (scenario
    ``mass-mismatch``: paper case 1, 2 kg plant, dt = 10 ms): with a 1.8 kg / 1.6 kg / 2.5 kg
    nominal mass the error stays within 1 cm after 27.0 / 32.6 / 32.5 s and is 7e-6 / 6e-5 /
    3e-5 m at 60 s, with peak tilt 11-12 deg and peak thrust 20.8 / 19.9 / 28.9 N (hover: 19.6 N).
    On the point mass they converge from 50 m away at 10 m/s. They pass
    :func:`~vtolpc.check_hover_authority` over ``m_true/m_nominal in [0.8, 1.25]``; the smallest
    margin is the outer level's, ``5 - 2.45`` m/s^2 at ``rho = 1.25``. The slow linear pole
    (``-0.23``) sets the settling time; :class:`SaturatedPID` with its defaults settles in ~9 s.
    """

    K11: jnp.ndarray
    K12: jnp.ndarray
    K22: jnp.ndarray
    K13: jnp.ndarray
    K23: jnp.ndarray
    K33: jnp.ndarray
    lam1: jnp.ndarray
    lam2: jnp.ndarray
    saturation: AbstractSaturation

    def __init__(
        self,
        K11: float | Vector3Like | Matrix3Like = 2.0,
        K12: float | Vector3Like | Matrix3Like = 1.0,
        K22: float | Vector3Like | Matrix3Like = 1.0,
        K13: float | Vector3Like | Matrix3Like = 0.2,
        K23: float | Vector3Like | Matrix3Like = 0.6,
        K33: float | Vector3Like | Matrix3Like = 0.4,
        lam1: float = 2.0,
        lam2: float = 1.5,
        saturation: AbstractSaturation | None = None,
    ):
        name = "NestedSaturationIntegral"
        gains = dict(K11=K11, K12=K12, K22=K22, K13=K13, K23=K23, K33=K33)
        for key, value in gains.items():
            setattr(self, key, jnp.asarray(positive_diagonal(value, f"{name} {key}")))
        self.lam1 = jnp.asarray(positive_scalar(lam1, f"{name} lam1"))
        self.lam2 = jnp.asarray(positive_scalar(lam2, f"{name} lam2"))
        self.saturation = _check_saturation(name, saturation)
        _check_cubic_hurwitz(
            f"{name} gains",
            "s^3 + (K11+K22+K33) s^2 + (K12+K23) s + K13",
            self.K11 + self.K22 + self.K33,
            self.K12 + self.K23,
            self.K13,
        )

    @property
    def integral_dim(self) -> int:
        return 3

    def thrust(self, xt: Vector3, v: Vector3, z: Vector3, vehicle: Vehicle) -> Vector3:
        sig = self.saturation
        level2 = _level(sig, self.lam2, self.K13 * z + self.K23 * xt + self.K33 * v)
        level1 = _level(sig, self.lam1, self.K12 * xt + self.K22 * v + level2)
        return -vehicle.mass * (vehicle.gravity * E3_EXACT + sig(self.K11 * v + level1))

    def integral_rate(self, xt: Vector3, v: Vector3, z: Vector3, vehicle: Vehicle) -> Vector3:
        return xt

    def check_vehicle(self, vehicle: Vehicle) -> None:
        _check_vertical_bound("NestedSaturationIntegral", self.saturation, 1.0, vehicle)

    def hover_equilibrium(self, mass_ratio: float, vehicle: Vehicle) -> HoverEquilibrium:
        sig = self.saturation

        def levels(d: float) -> list[_Level]:
            return [
                _vertical_level(sig, 1.0, "outer sigma (M3)"),
                _vertical_level(sig, self.lam1, "lam1 sigma (lam1*M3)"),
                _vertical_level(sig, self.lam2, "lam2 sigma (lam2*M3)"),
            ]

        def finish(k13_z: float) -> tuple[np.ndarray, np.ndarray]:
            return np.zeros(3), E3 * (k13_z / float(self.K13[2]))

        return _hover(self, mass_ratio, vehicle, levels, finish)


# --------------------------------------------------------------------------- eq. (11)
class SaturatedPID(AbstractPMPC):
    r"""Saturated PID with anti-windup (Morabito, Teel & Zaccarian 2004), paper eq. (11).

    Integral state ``z = (xi, qe, qe')`` (``p = 9``):

    .. math::
        y_c &= K_P(\tilde x - q_e) + K_D(v - \dot q_e) + K_I \xi, \\
        v_1 &= K_g\,\sigma(K_g^{-1} K_q q_e) + K_{qd}(q_e, \dot q_e)\,\dot q_e, \\
        T_d &= -m g e_3 - m\,\sigma\big(\sigma(y_c) + v_1\big), \\
        \xi' &= \tilde x - q_e, \qquad
        \ddot q_e = y_c - \sigma\big(\sigma(y_c) + v_1\big).

    **Erratum (docs/derivations.md).** The paper prints ``qe'' = sigma(sigma(yc) + v1) - yc``. With
    the paper's own sign of ``Td`` (``v' = -sigma(sigma(yc) + v1)`` for the nominal point mass)
    that makes ``qe`` unstable: where the saturations are linear it reads ``qe'' = +v1 =
    Kq qe + Kqd qe'``, whose characteristic polynomial ``s^2 - Kqd s - Kq`` has the root
    ``(Kqd + sqrt(Kqd^2 + 4 Kq)) / 2 > 0`` (``1 + sqrt 2`` per second with the defaults), and the
    closed loop diverges. The sign above gives ``qe'' = -Kq qe - Kqd qe'`` there, and makes
    ``e = xt - qe`` obey the unconstrained linear PID loop ``e'' = v' - qe'' = -yc`` *exactly*,
    as the anti-windup construction intends: ``qe`` only absorbs what the saturation cannot
    deliver. ``printed_sign=True`` reproduces the printed (unstable) law, for the erratum test.

    Hover under a mass error (:meth:`hover_equilibrium`). With ``d = g (rho - 1)``,
    ``rho = m_true / m``: at an equilibrium ``xi' = 0`` gives ``xt = qe``, ``qe'' = 0`` gives
    ``yc = sigma(sigma(yc) + v1) = d`` (so ``KI xi3 = d``), and ``qe' = 0`` gives
    ``v1 = Kg sigma(Kg^-1 Kq qe)``. It exists iff

    * outer: ``|d| < M3`` (then ``sigma(yc) + v1 = sigma3^{-1}(d)``);
    * anti-windup level: ``|sigma3^{-1}(d) - sigma3(d)| < Kg3 M3``; then
      ``qe3 = (Kg3 / Kq3) sigma3^{-1}((sigma3^{-1}(d) - sigma3(d)) / Kg3)``,

    and the position keeps the offset ``xt = qe``. With a saturation that is exactly linear on
    ``|s| <= L`` (:class:`~vtolpc.LinearZoneSaturation`) and ``|d| <= L``,
    ``sigma^{-1}(d) = sigma(d) = d``, so ``qe = 0``: no offset. With ``tanh``,
    ``sigma(d) < d < sigma^{-1}(d)`` for ``d > 0``, so the offset is never zero: with the
    default gains and ``M = 5`` it is 3.47 cm at ``rho = 10/9``, 41.4 cm at ``rho = 1.25`` and
    20.6 cm (upwards) at ``rho = 0.8``.

    Linearisation at the set point: ``e''' = -KD e'' - KP e' - KI e`` (checked Hurwitz:
    ``KD KP > KI``; the paper's Prop. 6.2 omits this, but Morabito et al. assume the
    unconstrained loop stable) and ``qe'' = -Kq qe - Kqd qe'``.

    Parameters
    ----------
    KP, KD, KI : float, (3,) or diagonal (3, 3)
        Positive definite diagonal PID gains with ``KD KP > KI``.
    Kq : float, (3,) or diagonal (3, 3)
        Positive definite diagonal anti-windup stiffness.
    Kg : float, (3,) or diagonal (3, 3)
        Diagonal with entries in ``(0, 1)``: the anti-windup level ``Kg sigma(Kg^-1 .)`` has
        bound ``Kg M``.
    Kqd : float, (3,), diagonal (3, 3) or callable
        Anti-windup damping: a constant positive diagonal, or a smooth ``Kqd(qe, qe_dot) -> (3,)``
        that is positive, bounded away from zero and constant near the origin (only its value
        at the origin is checked).
    saturation : AbstractSaturation
        ``sigma``; default ``TanhSaturation(5.0)``. Use :class:`~vtolpc.LinearZoneSaturation`
        for zero steady offset under a mass error.
    printed_sign : bool
        Use the paper's printed, unstable ``qe'' = sigma(sigma(yc) + v1) - yc``.

    Notes
    -----
    Default gains, chosen by simulation (point mass and the full vehicle of paper case 1 with a
    2 kg plant and a 1.8 kg or 1.6 kg nominal mass): ``KP = 3, KD = 3, KI = 1`` put the PID
    poles at ``-1, -1, -1``; ``Kq = 1, Kqd = 2`` put the anti-windup poles at ``-1, -1``
    (critically damped); ``Kg = 0.5`` gives the anti-windup level an authority ``Kg M = 2.5``
    m/s^2, six times what the tanh saturation's mismatch needs at ``rho = 1.25`` (0.41).
    Sweeping the pole location ``p`` (``KP = 3p^2, KD = 3p, KI = p^3``): ``p = 0.5`` settles in
    ~20 s, ``p = 1`` in ~9 s (within 1 cm, from ``x0 = (1, 1, 1)`` m, linear-zone saturation,
    10-20 % mass error) with a peak tilt of ~20 deg, ``p = 1.5`` in ~6 s but saturates the
    horizontal thrust (tilt 25 deg, and 45 deg from 20 m away); ``p = 1`` is the compromise.
    """

    KP: jnp.ndarray
    KD: jnp.ndarray
    KI: jnp.ndarray
    Kq: jnp.ndarray
    Kg: jnp.ndarray
    Kqd: jnp.ndarray
    saturation: AbstractSaturation
    Kqd_fn: Callable | None = eqx.field(static=True)
    printed_sign: bool = eqx.field(static=True)

    def __init__(
        self,
        KP: float | Vector3Like | Matrix3Like = 3.0,
        KD: float | Vector3Like | Matrix3Like = 3.0,
        KI: float | Vector3Like | Matrix3Like = 1.0,
        Kq: float | Vector3Like | Matrix3Like = 1.0,
        Kg: float | Vector3Like | Matrix3Like = 0.5,
        Kqd: float | Vector3Like | Matrix3Like | Callable[[Vector3, Vector3], Vector3Like] = 2.0,
        saturation: AbstractSaturation | None = None,
        printed_sign: bool = False,
    ):
        name = "SaturatedPID"
        for key, value in dict(KP=KP, KD=KD, KI=KI, Kq=Kq).items():
            setattr(self, key, jnp.asarray(positive_diagonal(value, f"{name} {key}")))
        kg = positive_diagonal(Kg, f"{name} Kg")
        if np.any(kg >= 1.0):
            i = int(np.flatnonzero(kg >= 1.0)[0])
            raise ValueError(
                f"{name} Kg must have every diagonal entry in (0, 1) (Prop. 6.2); component {i + 1} is "
                f"{kg[i]:g}, above the limit by {kg[i] - 1.0:g}."
            )
        self.Kg = jnp.asarray(kg)
        if callable(Kqd):
            k0 = np.asarray(Kqd(jnp.zeros(3), jnp.zeros(3)), dtype=float)
            if k0.shape != (3,):
                raise ValueError(f"{name} Kqd(qe, qe_dot) must return shape (3,) (a diagonal), got {k0.shape}.")
            self.Kqd = jnp.asarray(positive_diagonal(k0, f"{name} Kqd(0, 0)"))
            self.Kqd_fn = Kqd
        else:
            self.Kqd = jnp.asarray(positive_diagonal(Kqd, f"{name} Kqd"))
            self.Kqd_fn = None
        self.saturation = _check_saturation(name, saturation)
        self.printed_sign = bool(printed_sign)
        _check_cubic_hurwitz(f"{name} gains", "s^3 + KD s^2 + KP s + KI", self.KD, self.KP, self.KI)

    @property
    def integral_dim(self) -> int:
        return 9

    def _loop(self, xt: Vector3, v: Vector3, z: Float[Array, " 9"]) -> tuple[Vector3, Vector3]:
        """``(yc, sigma(sigma(yc) + v1))`` of eq. (11)."""
        xi, qe, qe_dot = z[0:3], z[3:6], z[6:9]
        sig = self.saturation
        yc = self.KP * (xt - qe) + self.KD * (v - qe_dot) + self.KI * xi
        kqd = self.Kqd if self.Kqd_fn is None else self.Kqd_fn(qe, qe_dot)
        v1 = _level(sig, self.Kg, self.Kq * qe) + kqd * qe_dot
        return yc, sig(sig(yc) + v1)

    def thrust(self, xt: Vector3, v: Vector3, z: Float[Array, " 9"], vehicle: Vehicle) -> Vector3:
        _, applied = self._loop(xt, v, z)
        return -vehicle.mass * (vehicle.gravity * E3_EXACT + applied)

    def integral_rate(self, xt: Vector3, v: Vector3, z: Float[Array, " 9"], vehicle: Vehicle) -> Float[Array, " 9"]:
        yc, applied = self._loop(xt, v, z)
        qe_ddot = applied - yc if self.printed_sign else yc - applied
        return jnp.concatenate([xt - z[3:6], z[6:9], qe_ddot])

    def check_vehicle(self, vehicle: Vehicle) -> None:
        _check_vertical_bound("SaturatedPID", self.saturation, 1.0, vehicle)

    def hover_equilibrium(self, mass_ratio: float, vehicle: Vehicle) -> HoverEquilibrium:
        sig = self.saturation

        def levels(d: float) -> list[_Level]:
            sig_d = float(np.asarray(sig(E3 * d))[2])
            name, available, inverse = _vertical_level(sig, 1.0, "outer sigma(sigma(yc) + v1) (M3)")
            # sigma(yc) + v1 = sigma^{-1}(d) with yc = d: the anti-windup term must supply the rest
            return [
                (name, available, lambda y: inverse(y) - sig_d),
                _vertical_level(sig, self.Kg[2], "anti-windup Kg sigma(Kg^-1 Kq qe) (Kg3*M3)"),
            ]

        def finish(kq_qe: float) -> tuple[np.ndarray, np.ndarray]:
            d = hover_deficit(mass_ratio, vehicle.gravity)
            qe = E3 * (kq_qe / float(self.Kq[2]))
            xi = E3 * (d / float(self.KI[2]))
            return qe, np.concatenate([xi, qe, np.zeros(3)])

        return _hover(self, mass_ratio, vehicle, levels, finish)
