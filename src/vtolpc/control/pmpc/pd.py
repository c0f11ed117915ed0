r"""Two more point-mass position laws: one inside class PMPC, one deliberately outside it.

* :class:`SaturatedPD`, ``Td = -m g e3 - m sigma(Kp xt + Kd v)``: a single saturation level.
  For the double integrator ``x'' = -sigma(Kp x + Kd v)`` (per axis) a single saturated linear
  feedback is globally asymptotically stabilising (Sussmann, Sontag & Yang, IEEE TAC 39(12),
  1994; Teel's nesting is only needed from three integrators on), and the bounds of Def. 4.1
  hold: ``|Td| <= m (g + |M|)``, ``e3 . Td <= -m (g - M3) < 0``. It is class PMPC.
* :class:`LinearPD`, ``Td = -m g e3 - m (Kp xt + Kd v)``: **not** class PMPC. ``Td`` is
  unbounded (a 50 m error demands ``50 Kp`` m/s^2), and ``e3 . Td >= 0`` (no upward thrust, so
  the extraction map is undefined or flips the vehicle) as soon as ``Kp xt3 + Kd v3 <= -g``,
  e.g. more than ``g / Kp`` above the target. Theorem 4.6 does not apply; the composition still
  runs (the extraction formula is evaluated as is) so that comparisons show what boundedness buys.
  Its :meth:`LinearPD.check_vehicle` emits :class:`OutsideClassWarning`.
"""

from __future__ import annotations

import warnings

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from vtolpc.control.pmpc.authority import HoverEquilibrium
from vtolpc.control.pmpc.base import AbstractPMPC
from vtolpc.control.pmpc.paper import _check_saturation, _check_vertical_bound, _hover, _Level, _vertical_level
from vtolpc.control.saturation import AbstractSaturation
from vtolpc.geometry.linalg import E3_EXACT
from vtolpc.geometry.types import Matrix3Like, Vector3, Vector3Like
from vtolpc.model.vehicle import E3, Vehicle
from vtolpc.validation import positive_diagonal

__all__ = ["SaturatedPD", "LinearPD", "OutsideClassWarning"]


class OutsideClassWarning(UserWarning):
    """A module is used outside the class the paper's theorem needs (e.g. an unbounded PD)."""


class SaturatedPD(AbstractPMPC):
    r"""Single-level saturated PD, class PMPC:

    .. math:: T_d(x, v) = -m g e_3 - m\,\sigma(K_p \tilde x + K_d v).

    Linearisation per axis: ``s^2 + Kd s + Kp``; the defaults ``Kp = 1, Kd = 2`` put a double
    pole at -1. Far from the set point the saturation caps the acceleration at ``M`` and the
    vehicle approaches along ``Kp xt + Kd v ~ 0``, i.e. at about ``|xt| Kp / Kd`` m/s.

    Hover under a mass error: the law must supply ``d = g (rho - 1)``, possible iff ``|d| < M3``,
    with the steady offset ``xt3 = sigma3^{-1}(d) / Kp3`` (:meth:`hover_equilibrium`).

    Parameters
    ----------
    Kp, Kd : float, (3,) or diagonal (3, 3)
        Positive definite diagonal gains.
    saturation : AbstractSaturation
        Default ``TanhSaturation(5.0)``; ``M3 < g`` is checked with the vehicle.
    """

    Kp: jnp.ndarray
    Kd: jnp.ndarray
    saturation: AbstractSaturation

    def __init__(
        self,
        Kp: float | Vector3Like | Matrix3Like = 1.0,
        Kd: float | Vector3Like | Matrix3Like = 2.0,
        saturation: AbstractSaturation | None = None,
    ):
        self.Kp = jnp.asarray(positive_diagonal(Kp, "SaturatedPD Kp"))
        self.Kd = jnp.asarray(positive_diagonal(Kd, "SaturatedPD Kd"))
        self.saturation = _check_saturation("SaturatedPD", saturation)

    def thrust(self, xt: Vector3, v: Vector3, z: Float[Array, " 0"], vehicle: Vehicle) -> Vector3:
        return -vehicle.mass * (vehicle.gravity * E3_EXACT + self.saturation(self.Kp * xt + self.Kd * v))

    def check_vehicle(self, vehicle: Vehicle) -> None:
        _check_vertical_bound("SaturatedPD", self.saturation, 1.0, vehicle)

    def hover_equilibrium(self, mass_ratio: float, vehicle: Vehicle) -> HoverEquilibrium:
        sig = self.saturation

        def levels(d: float) -> list[_Level]:
            return [_vertical_level(sig, 1.0, "sigma (M3)")]

        def finish(kp_xt: float) -> tuple[np.ndarray, np.ndarray]:
            return E3 * (kp_xt / float(self.Kp[2])), np.zeros(0)

        return _hover(self, mass_ratio, vehicle, levels, finish)


class LinearPD(AbstractPMPC):
    r"""Unbounded linear PD, **outside class PMPC** (see the module docstring):

    .. math:: T_d(x, v) = -m g e_3 - m (K_p \tilde x + K_d v).

    Same linearisation as :class:`SaturatedPD` with the same gains, so the two differ only where
    the saturation is active: far from the set point, or under large initial velocities.
    ``check_vehicle`` warns (:class:`OutsideClassWarning`) instead of raising, so the law can be
    composed and flown for comparison; nothing guarantees the result.
    """

    Kp: jnp.ndarray
    Kd: jnp.ndarray

    def __init__(self, Kp: float | Vector3Like | Matrix3Like = 1.0, Kd: float | Vector3Like | Matrix3Like = 2.0):
        self.Kp = jnp.asarray(positive_diagonal(Kp, "LinearPD Kp"))
        self.Kd = jnp.asarray(positive_diagonal(Kd, "LinearPD Kd"))

    def thrust(self, xt: Vector3, v: Vector3, z: Float[Array, " 0"], vehicle: Vehicle) -> Vector3:
        return -vehicle.mass * (vehicle.gravity * E3_EXACT + self.Kp * xt + self.Kd * v)

    def check_vehicle(self, vehicle: Vehicle) -> None:
        g = float(vehicle.gravity)
        warnings.warn(
            "LinearPD is not class PMPC (Def. 4.1): its thrust is unbounded and loses its upward "
            f"component (e3.Td >= 0) once Kp*xt3 + Kd*v3 <= -g, e.g. {g / float(self.Kp[2]):.3g} m above "
            "the target at rest; Theorem 4.6 does not apply.",
            OutsideClassWarning,
            stacklevel=3,
        )
