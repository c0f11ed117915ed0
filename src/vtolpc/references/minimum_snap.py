r"""Minimum-snap trajectories through timed waypoints (Mellinger & Kumar 2011; Richter, Bry & Roy 2016).

Given waypoints ``p_0, ..., p_N`` at times ``t_0 < ... < t_N``, find the piecewise polynomial
``x*`` of degree 7 per segment that minimises

.. math:: J = \int_{t_0}^{t_N} \big|x^{*(4)}(t)\big|^2\,dt \tag{M1}

subject to: ``x*(t_i) = p_i`` for every ``i``; ``x*``, ``x*'``, ``x*''``, ``x*'''`` continuous at the
interior waypoints; ``x*' = x*'' = x*''' = 0`` at ``t_0`` and ``t_N``. The derivatives at the
interior waypoints are free.

**Closed form (Richter et al., Sec. 3).** Segment ``k`` (duration ``T_k``) is fixed by the
derivatives ``d_k = (x^{(j)}(t_k), x^{(j)}(t_{k+1}))_{j=0..3}`` at its two ends: in the local time
``s = (t - t_k)/T_k`` its coefficients are ``b_k = A^{-1} S_k d_k`` (eq. P1), ``A`` the endpoint
derivative matrix of a unit degree-7 segment and ``S_k = diag(T_k^j)``. Its snap cost is

.. math:: J_k = d_k^T H_k d_k, \qquad H_k = T_k^{-7}\, S_k A^{-T} Q A^{-1} S_k,\qquad
          Q_{il} = \int_0^1 \frac{d^4 s^i}{ds^4}\frac{d^4 s^l}{ds^4}\,ds. \tag{M2}

Sharing the derivative variables of each waypoint between the two segments that meet there
makes the continuity constraints implicit; ``J = D^T H D`` for the stacked knot derivatives
``D``, split into fixed ``D_P`` (positions, the zero end derivatives) and free ``D_F`` (interior
derivatives 1..3). ``H`` is positive definite on the free block, so the unconstrained minimum is

.. math:: D_F^\star = -H_{FF}^{-1} H_{FP} D_P. \tag{M3}

Time is first scaled by the mean segment duration, which keeps ``H`` well conditioned for
second-long and minute-long segments alike. At the optimum the derivatives 4..6 are continuous
too (the stationarity of (M3) is the jump condition of the Euler-Lagrange equation
``x^{(8)} = 0``): the result is the C^6 septic spline.

**Why the end derivatives are zero (not free).** The reference starts and ends at rest, as a
hover set point: a vehicle hovering at ``p_0`` starts with zero velocity, acceleration and jerk
error; before ``t_0`` and after ``t_N`` the reference holds ``p_0`` and ``p_N``, and with zero end
derivatives that hold is C^3 (only the snap steps there). Free ends (natural boundary conditions)
would step the velocity and acceleration at ``t_0`` and ``t_N``.
"""

from __future__ import annotations

import math
import os

import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike

from vtolpc.geometry.types import ScalarLike, Vector3
from vtolpc.references.heading import (
    AbstractHeading,
    AbstractPathReference,
    SplineHeading,
    as_heading,
)
from vtolpc.references.polynomial import PiecewisePolynomial, hermite_map
from vtolpc.references.waypoints import check_waypoints, read_waypoints_csv

__all__ = ["MinimumSnap", "hermite_segments", "minimum_snap_knots", "snap_cost"]

_ORDERS = 4  # derivatives 0..3 at each end: degree 2 * 4 - 1 = 7
_DEGREE = 2 * _ORDERS - 1
_A_INV = hermite_map(_ORDERS)
_POWERS = np.tile(np.arange(_ORDERS), 2)  # the derivative order of each entry of d_k


def _snap_gram() -> np.ndarray:
    """``Q`` of eq. (M2) for degree 7: ``int_0^1 (s^i)'''' (s^l)'''' ds``."""
    Q = np.zeros((_DEGREE + 1, _DEGREE + 1))
    for i in range(4, _DEGREE + 1):
        for m in range(4, _DEGREE + 1):
            ci = math.factorial(i) / math.factorial(i - 4)
            cm = math.factorial(m) / math.factorial(m - 4)
            Q[i, m] = ci * cm / (i + m - 7)
    return Q


_UNIT_COST = _A_INV.T @ _snap_gram() @ _A_INV  # A^{-T} Q A^{-1}: the cost of a unit segment's d


def _segment_costs(durations: np.ndarray) -> np.ndarray:
    """``H_k`` of eq. (M2) for each duration, shape (N, 8, 8)."""
    S = durations[:, None] ** _POWERS[None, :]
    return durations[:, None, None] ** -7.0 * S[:, :, None] * _UNIT_COST[None] * S[:, None, :]


def _assemble(durations: np.ndarray) -> np.ndarray:
    """``H`` over the stacked knot derivatives ``D`` (4 per waypoint), shape (4 (N + 1),) * 2."""
    n = durations.size
    H = np.zeros((_ORDERS * (n + 1), _ORDERS * (n + 1)))
    for k, Hk in enumerate(_segment_costs(durations)):
        block = slice(_ORDERS * k, _ORDERS * (k + 2))
        H[block, block] += Hk
    return H


def minimum_snap_knots(times: ArrayLike, values: ArrayLike) -> np.ndarray:
    """The knot derivatives of the minimum-snap curve, eq. (M3).

    Parameters
    ----------
    times : (N + 1,)
        Strictly increasing waypoint times (s).
    values : (N + 1, dim)
        The waypoints.

    Returns
    -------
    (N + 1, 4, dim)
        ``x^{(j)}(t_i)`` for ``j = 0..3``: the waypoints, zero end derivatives, optimal interior ones.
    """
    times = np.asarray(times, dtype=float)
    values = np.asarray(values, dtype=float)
    unit = float(np.mean(np.diff(times)))  # time scale of the solve
    durations = np.diff(times) / unit
    n_knots = times.size
    D = np.zeros((n_knots, _ORDERS, values.shape[1]))
    D[:, 0] = values
    D = D.reshape(n_knots * _ORDERS, -1)
    interior = np.zeros((n_knots, _ORDERS), dtype=bool)
    interior[1:-1, 1:] = True
    free = np.flatnonzero(interior.ravel())
    fixed = np.flatnonzero(~interior.ravel())
    if free.size:
        H = _assemble(durations)
        D[free] = -np.linalg.solve(H[np.ix_(free, free)], H[np.ix_(free, fixed)] @ D[fixed])
    D = D.reshape(n_knots, _ORDERS, -1)
    return D / unit ** np.arange(_ORDERS)[None, :, None]  # d/dt~ = unit d/dt


def _segment_derivatives(times: ArrayLike, knots: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The durations ``T_k`` and the stacked ``d_k`` (N, 8, dim) of each segment."""
    times, knots = np.asarray(times, dtype=float), np.asarray(knots, dtype=float)
    return np.diff(times), np.concatenate([knots[:-1], knots[1:]], axis=1)


def hermite_segments(times: ArrayLike, knots: ArrayLike) -> np.ndarray:
    """Coefficients in local time ``s`` (eq. P1) of the degree-7 curve with the given knot
    derivatives ``knots`` (N + 1, 4, dim): ``b_k = A^{-1} S_k d_k``, shape (N, 8, dim)."""
    durations, d = _segment_derivatives(times, knots)
    return np.einsum("ij,njd->nid", _A_INV, durations[:, None, None] ** _POWERS[None, :, None] * d)


def snap_cost(times: ArrayLike, knots: ArrayLike) -> float:
    """``J`` of eq. (M1) in closed form, eq. (M2), summed over components (m^2/s^7)."""
    durations, d = _segment_derivatives(times, knots)
    return float(np.einsum("nid,nij,njd->", d, _segment_costs(durations), d))


def _curve(times: ArrayLike, values: ArrayLike) -> tuple[PiecewisePolynomial, np.ndarray]:
    knots = minimum_snap_knots(times, values)
    return PiecewisePolynomial(times, hermite_segments(times, knots)), knots


class MinimumSnap(AbstractPathReference):
    """The minimum-snap trajectory through timed waypoints, eqs. (M1)-(M3).

    Solved once, in NumPy, at construction; evaluated in JAX (``jnp.searchsorted`` and Horner's
    scheme, eq. P1), so it is differentiable in ``t`` and can be traced into a loop. Before ``t_0``
    and after ``t_N`` it holds the first and the last waypoint.

    Parameters
    ----------
    times : (n,)
        Waypoint times (s), strictly increasing, ``n >= 2``.
    waypoints : (n, 3)
        Waypoint positions (m), e3 down.
    heading : float, (n,), ``"velocity"`` or AbstractHeading
        A constant yaw (rad); one yaw per waypoint (unwrapped, then interpolated by the same
        minimum-snap problem, so the yaw rate is zero at both ends); or along the velocity, which
        the zero end velocity leaves undefined at ``t_0``, so it is rejected.

    Attributes
    ----------
    curve : PiecewisePolynomial
        The position curve.
    knots : (n, 4, 3)
        Position, velocity, acceleration and jerk at each waypoint.
    """

    curve: PiecewisePolynomial
    knots: jnp.ndarray
    heading_rule: AbstractHeading

    def __init__(self, times: ArrayLike, waypoints: ArrayLike, heading: ArrayLike | str | AbstractHeading = 0.0):
        yaw = heading if np.ndim(heading) == 1 else None
        checked = check_waypoints(times, waypoints, yaw)
        self.curve, knots = _curve(checked.times, checked.positions)
        self.knots = jnp.asarray(knots)
        if checked.yaw is not None:
            heading = SplineHeading(_curve(checked.times, np.unwrap(checked.yaw)[:, None])[0])
        self.heading_rule = as_heading(heading, "MinimumSnap")

    @classmethod
    def from_csv(cls, path: str | os.PathLike, heading: float | str | AbstractHeading | None = None) -> MinimumSnap:
        """The trajectory through the waypoints of a file ``t,x,y,z[,yaw]``
        (:mod:`vtolpc.references.waypoints`).

        Parameters
        ----------
        path : str or Path
            The file.
        heading : float, ``"velocity"`` or AbstractHeading, optional
            For a file without a yaw column (default: yaw 0). A file with one gives the heading.
        """
        checked = read_waypoints_csv(path)
        if checked.yaw is not None and heading is not None:
            raise ValueError(
                f"MinimumSnap.from_csv: {str(path)!r} has a yaw column, so heading must not also be given."
            )
        if checked.yaw is not None:
            return cls(checked.times, checked.positions, checked.yaw)
        return cls(checked.times, checked.positions, 0.0 if heading is None else heading)

    @property
    def times(self) -> np.ndarray:
        """The waypoint times (s)."""
        return np.asarray(self.curve.breaks)

    def position(self, t: ScalarLike) -> Vector3:
        return self.curve(t)

    def span(self) -> tuple[float, float]:
        return float(self.curve.breaks[0]), float(self.curve.breaks[-1])

    def snap_cost(self) -> float:
        """``J`` of eq. (M1) at the optimum (m^2/s^7, summed over x, y, z)."""
        return snap_cost(self.times, np.asarray(self.knots))
