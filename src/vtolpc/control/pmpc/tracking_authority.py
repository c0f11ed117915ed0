r"""Tracking authority: can a saturated position law supply the acceleration a reference needs?

To follow ``x*(t)`` exactly the point mass ``m v' = m g e3 + T`` needs the thrust per unit mass

.. math:: \frac{T^*(t)}{m} = \ddot x^*(t) - g e_3, \tag{A1}

whose largest norm over a time grid is :func:`required_acceleration`. Every saturated law of the
paper's Sec. VI has the form ``Td = -m_hat g e3 - m_hat sigma(.)`` with an outer saturation
``|sigma_i| < M_i`` (eqs. 9-11). With the true mass ``m = rho m_hat``, ``Td = T*`` asks the outer
saturation for

.. math:: y(t) = g(\rho - 1)\,e_3 - \rho\,\ddot x^*(t), \qquad |y_i(t)| < M_i - r, \tag{A2}

componentwise, ``r >= 0`` a reserve left to the feedback. This is the tracking analogue of the
hover analysis (:func:`vtolpc.check_hover_authority`): for a set point ``x*'' = 0`` and ``y`` is the
hover deficit ``g(rho - 1) e3`` at the outer level. Like that analysis it is a necessary
condition on the outer level only: a reference that fails (A2) cannot be tracked by any
state of the law, one that passes may still need authority from the inner levels to correct
errors. ``y`` is affine in ``rho``, so over a mass-ratio range the ends are the worst cases.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from vtolpc.control.pmpc.authority import AuthorityLevel
from vtolpc.control.saturation import AbstractSaturation
from vtolpc.model.vehicle import Vehicle
from vtolpc.references.base import AbstractReference
from vtolpc.validation import as_float_array, nonnegative_scalar, positive_scalar

if TYPE_CHECKING:
    from vtolpc.control.pmpc.base import AbstractPMPC

__all__ = [
    "RequiredAcceleration",
    "TrackingAuthority",
    "TrackingAuthorityError",
    "check_tracking_authority",
    "required_acceleration",
]

_E3 = np.array([0.0, 0.0, 1.0])


@dataclasses.dataclass(frozen=True)
class RequiredAcceleration:
    """The acceleration a reference needs on a time grid, eq. (A1).

    Attributes
    ----------
    times : (n,)
        The grid (s).
    acceleration : (n, 3)
        ``x*''`` (m/s^2).
    gravity : float
        ``g`` (m/s^2).
    """

    times: np.ndarray
    acceleration: np.ndarray
    gravity: float

    @property
    def specific_thrust(self) -> np.ndarray:
        """``x*'' - g e3`` (m/s^2), shape (n, 3): the thrust per unit mass, eq. (A1)."""
        return self.acceleration - self.gravity * _E3

    @property
    def index(self) -> int:
        """The grid index of the largest ``|x*'' - g e3|``."""
        return int(np.argmax(np.linalg.norm(self.specific_thrust, axis=1)))

    @property
    def peak(self) -> float:
        """The largest ``|x*'' - g e3|`` over the grid (m/s^2)."""
        return float(np.linalg.norm(self.specific_thrust[self.index]))

    @property
    def time(self) -> float:
        """When the peak occurs (s)."""
        return float(self.times[self.index])


def _time_grid(t_grid: Float[ArrayLike, " n"]) -> np.ndarray:
    ts = as_float_array(t_grid, "t_grid")
    if ts.ndim != 1 or ts.size == 0 or not np.all(np.isfinite(ts)):
        raise ValueError(f"t_grid must be a non-empty 1-D array of finite times (s), got shape {ts.shape}.")
    return ts


def required_acceleration(
    reference: AbstractReference, t_grid: Float[ArrayLike, " n"], gravity: float = 9.81
) -> RequiredAcceleration:
    """``x*''(t)`` on ``t_grid`` (by AD) and the largest ``|x*'' - g e3|``, eq. (A1).

    Parameters
    ----------
    reference : AbstractReference
    t_grid : (n,)
        Times (s), e.g. ``np.linspace(*reference.span(), 2001)``.
    gravity : float
        ``g`` (m/s^2), ``+g e3`` (e3 down).

    Returns
    -------
    RequiredAcceleration
        ``.peak`` the largest ``|x*'' - g e3|`` (m/s^2) and ``.time`` when it occurs.
    """
    if not isinstance(reference, AbstractReference):
        raise TypeError(f"reference must be an AbstractReference, got {type(reference).__name__}.")
    ts = _time_grid(t_grid)
    g = float(positive_scalar(gravity, "gravity"))
    return RequiredAcceleration(ts, np.asarray(_accelerations(reference, jnp.asarray(ts))), g)


@eqx.filter_jit
def _accelerations(reference: AbstractReference, ts: Float[Array, " n"]) -> Float[Array, "n 3"]:
    """``x*''`` at the times ``ts``, compiled once per reference structure and grid size (a
    controller's construction checks its reference twice, eqs. A2 and T2)."""
    return jax.vmap(lambda t: reference.jet(t, order=2).position[2])(ts)


class TrackingAuthorityError(ValueError):
    """A position law's outer saturation cannot supply what a reference needs, eq. (A2).

    Attributes
    ----------
    result : TrackingAuthority
    """

    def __init__(self, message: str, result: TrackingAuthority):
        super().__init__(message)
        self.result = result


@dataclasses.dataclass(frozen=True)
class TrackingAuthority:
    """The outer-saturation demand of a reference, eq. (A2), at its worst point.

    Attributes
    ----------
    law, reference : str
        Class names.
    required : RequiredAcceleration
        ``x*''`` on the grid.
    mass_ratio : float
        The ``rho`` of the worst case.
    time : float
        When the worst component occurs (s).
    level : AuthorityLevel
        The worst component: ``needed = |y_i|``, ``available = M_i - r`` (m/s^2).
    nominal_mass : float
        ``m_hat`` (kg), for newtons.
    """

    law: str
    reference: str
    required: RequiredAcceleration
    mass_ratio: float
    time: float
    level: AuthorityLevel
    nominal_mass: float

    @property
    def ok(self) -> bool:
        """Whether (A2) holds on the whole grid."""
        return self.level.ok

    def describe(self) -> str:
        """One line: the worst time, the acceleration needed and the authority available."""
        k = int(np.flatnonzero(self.required.times == self.time)[0])
        a = self.required.specific_thrust[k]
        need, have, m = self.level.needed, self.level.available, self.nominal_mass
        head = (
            f"{self.law} tracking {self.reference} at m_true/m_nominal = {self.mass_ratio:.4g}: at t = {self.time:.6g} s "
            f"the reference needs x*'' - g e3 = {np.round(a, 4).tolist()} m/s^2 (|.| = {np.linalg.norm(a):.4g} m/s^2, "
            f"{np.linalg.norm(a) * m * self.mass_ratio:.4g} N), so {self.level.name} must supply {need:.4g} m/s^2"
        )
        if self.ok:
            return f"{head}, within its authority {have:.4g} m/s^2 (margin {self.level.margin:.4g} m/s^2)"
        return (
            f"{head} ({need * m:.4g} N) but its authority is {have:.4g} m/s^2 ({have * m:.4g} N), "
            f"a shortfall of {self.level.shortfall:.4g} m/s^2"
        )


def _outer_bound(pmpc: AbstractPMPC) -> np.ndarray:
    sat = getattr(pmpc, "saturation", None)
    if not isinstance(sat, AbstractSaturation):
        raise TypeError(
            f"{type(pmpc).__name__} has no outer saturation (a law Td = -m g e3 - m sigma(.) with a 'saturation'), "
            "so its thrust authority is not bounded by a saturation level and cannot be checked here."
        )
    return np.asarray(sat.bound, dtype=float)


def _mass_ratio_ends(mass_ratio: float | tuple[float, float]) -> np.ndarray:
    r = np.atleast_1d(as_float_array(mass_ratio, "mass_ratio"))
    if r.ndim != 1 or r.size not in (1, 2) or not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise ValueError(
            f"mass_ratio must be m_true/m_nominal > 0, as one number or a (low, high) pair, got {mass_ratio!r}."
        )
    return np.unique(r)


def check_tracking_authority(
    pmpc: AbstractPMPC,
    reference: AbstractReference,
    nominal: Vehicle,
    t_grid: Float[ArrayLike, " n"],
    *,
    mass_ratio: float | tuple[float, float] = 1.0,
    reserve: float = 0.0,
    raise_on_failure: bool = True,
) -> TrackingAuthority:
    """Check eq. (A2): the law's outer saturation can supply the reference's acceleration.

    Parameters
    ----------
    pmpc : AbstractPMPC
        A law ``Td = -m_hat g e3 - m_hat sigma(.)`` with its outer saturation in ``.saturation``
        (:class:`vtolpc.NestedSaturation`, eq. 9, and the other saturated laws).
    reference : AbstractReference
    nominal : Vehicle
        The controller's nominal vehicle (``m_hat``, ``g``).
    t_grid : (n,)
        Times (s) to check, e.g. ``np.linspace(*reference.span(), 2001)``.
    mass_ratio : float or (low, high)
        ``rho = m_true / m_nominal``; default 1.
    reserve : float
        ``r >= 0`` (m/s^2): authority each component keeps for the feedback.
    raise_on_failure : bool
        Raise :class:`TrackingAuthorityError` when (A2) fails; otherwise return the result.

    Returns
    -------
    TrackingAuthority
        The worst component over the grid and the mass ratios.

    Raises
    ------
    TrackingAuthorityError
        (A2) fails: the message names the time, the acceleration needed and the authority available.
    """
    bound = _outer_bound(pmpc)
    if not isinstance(nominal, Vehicle):
        raise TypeError(
            f"nominal must be a Vehicle (the controller's nominal mass and gravity), got {type(nominal).__name__}."
        )
    ratios = _mass_ratio_ends(mass_ratio)
    r = float(nonnegative_scalar(reserve, "reserve"))
    g = float(nominal.gravity)
    required = required_acceleration(reference, t_grid, g)
    # y(rho, t) of eq. (A2), shape (rho, t, 3); margin per component against M_i - r
    y = g * (ratios[:, None, None] - 1.0) * _E3 - ratios[:, None, None] * required.acceleration[None]
    slack = (bound - r)[None, None, :] - np.abs(y)
    i, k, c = np.unravel_index(int(np.argmin(slack)), slack.shape)
    name = f"the outer saturation's component {c + 1} (M{c + 1}{' - reserve' if r else ''})"
    level = AuthorityLevel(name, float(abs(y[i, k, c])), float(bound[c] - r))
    result = TrackingAuthority(
        type(pmpc).__name__,
        type(reference).__name__,
        required,
        float(ratios[i]),
        float(required.times[k]),
        level,
        float(nominal.mass),
    )
    if raise_on_failure and not result.ok:
        raise TrackingAuthorityError(
            f"{result.describe()}; slow the reference down or raise the saturation bound M.", result
        )
    return result
