r"""The logged set point as a reference: a least-squares C2 quintic spline through its samples.

A Crazyflie log holds the set point's position and velocity as int16 millimetres (and mm/s) and
not its acceleration (the firmware's feed-forward). Differencing the quantised velocity at 250 Hz
would give accelerations wrong by ``0.001 / 0.004 = 0.25 m/s^2`` (2.5 % of ``g``), and
interpolating the samples themselves makes a curve that wiggles between them. Instead the
reference is the C2 piecewise quintic of :class:`~vtolpc.references.sampled.SampledReference`
(S1) on knots ``tau_0 < ... < tau_K`` every ``KNOT_SPACING`` (0.25 s), whose knot values
``(p_k, v_k, a_k)`` minimise, over all samples ``j``,

.. math::
    \sum_j \frac{|x^*(t_j) - p_j|^2}{\sigma_p^2} + \frac{|\dot x^*(t_j) - v_j|^2}{\sigma_v^2}
    + \epsilon \sum_k |a_k|^2 \tau_s^4 / \sigma_p^2, \tag{S2}

a linear least-squares problem (the curve is linear in its knot values), with ``sigma_p = 1 mm``
and ``sigma_v = 1 mm/s`` (one quantisation step) and a vanishing ridge ``epsilon = 1e-9`` on the
accelerations (``tau_s`` the knot spacing) that only settles a knot no sample constrains. Being
one curve, its position, velocity and acceleration are consistent by construction; a quintic set
point is reproduced exactly (a test checks it). The firmware's trajectories are polynomials of
degree 7 whose pieces last seconds, so a quintic every 50 ms follows them far below the
quantisation. The yaw is fitted the same way from its samples alone.
"""

from __future__ import annotations

import numpy as np

from vtolpc.flightlogs.log import FlightLog
from vtolpc.references.polynomial import hermite_map
from vtolpc.references.sampled import SampledReference

__all__ = ["fit_quintic_spline", "setpoint_reference", "knots", "KNOT_SPACING"]

KNOT_SPACING = 0.25  # s
_SIGMA = (1e-3, 1e-3)
_RIDGE = 1e-9
_H = hermite_map(3)
_POW = np.arange(6)


def knots(t, spacing: float = KNOT_SPACING) -> np.ndarray:
    """Knot times from ``t[0]`` to ``t[-1]``, equally spaced by about ``spacing`` (s)."""
    t = np.asarray(t, dtype=float)
    n = max(int(round((t[-1] - t[0]) / spacing)), 1)
    return np.linspace(t[0], t[-1], n + 1)


def _basis(t, tau):
    """For each sample, the 6 knot-unknown columns it touches and its weights in ``x*(t)``, ``x*'(t)``.

    The unknowns are ``(p_k, v_k, a_k)`` for each knot ``k`` (column ``3 k + order``).
    """
    k = np.clip(np.searchsorted(tau, t, side="right") - 1, 0, tau.size - 2)
    T = (tau[1:] - tau[:-1])[k]
    s = (t - tau[k]) / T
    scale = np.stack([np.ones_like(T), T, T**2, np.ones_like(T), T, T**2], axis=1)
    value = ((s[:, None] ** _POW) @ _H) * scale  # weights of (p0, v0, a0, p1, v1, a1)
    slope = ((_POW * s[:, None] ** np.maximum(_POW - 1, 0)) @ _H) * scale / T[:, None]
    cols = 3 * k[:, None] + np.arange(6)[None, :]
    return cols, value, slope


def _accumulate(normal, rhs, cols, weights, y):
    """Add the rows ``weights`` (n, 6) at ``cols`` with data ``y`` (n, d) to the normal equations."""
    np.add.at(normal, (cols[:, :, None], cols[:, None, :]), weights[:, :, None] * weights[:, None, :])
    np.add.at(rhs, cols, weights[:, :, None] * y[:, None, :])


def fit_quintic_spline(t, values, rates=None, *, tau=None, sigma=_SIGMA):
    """Eq. (S2): the knot values ``(p, v, a)``, each ``(K + 1, d)``, of the C2 quintic on ``tau``.

    Solved by its normal equations (the design has six non-zeros a row, so they are banded and
    small: ``3 (K + 1)`` unknowns).

    Parameters
    ----------
    t : (N,)
        Increasing sample times (s).
    values : (N,) or (N, d)
        Samples of the curve.
    rates : like ``values``, optional
        Samples of its derivative, fitted too when given.
    tau : (K + 1,), optional
        The knots (default :func:`knots` of ``t``).
    sigma : (float, float)
        The weights ``(sigma_p, sigma_v)`` of (S2).
    """
    t = np.asarray(t, dtype=float)
    tau = knots(t) if tau is None else np.asarray(tau, dtype=float)
    y = np.asarray(values, dtype=float)
    squeeze = y.ndim == 1
    y = y[:, None] if squeeze else y
    n_unknown = 3 * tau.size
    normal = np.zeros((n_unknown, n_unknown))
    rhs = np.zeros((n_unknown, y.shape[1]))
    cols, value, slope = _basis(t, tau)
    _accumulate(normal, rhs, cols, value / sigma[0], y / sigma[0])
    if rates is not None:
        r = np.asarray(rates, dtype=float)
        _accumulate(normal, rhs, cols, slope / sigma[1], (r[:, None] if r.ndim == 1 else r) / sigma[1])
    spacing = float(np.mean(np.diff(tau)))
    acc = 3 * np.arange(tau.size) + 2
    normal[acc, acc] += _RIDGE * spacing**4 / sigma[0] ** 2
    sol = np.linalg.solve(normal, rhs).reshape(tau.size, 3, y.shape[1])
    out = sol[:, 0], sol[:, 1], sol[:, 2]
    return tuple(o[:, 0] for o in out) if squeeze else out


def setpoint_reference(log: FlightLog, *, spacing: float = KNOT_SPACING) -> SampledReference:
    """The log's set point as a :class:`SampledReference`: the spline (S2) on knots ``spacing``
    apart. The yaw is the log's ``yaw_sp`` (unwrapped) fitted the same way, or 0 without it."""
    log.require("setpoint", command="a set-point reference")
    tau = knots(log.t, spacing)
    p, v, a = fit_quintic_spline(log.t, log.x_sp, log.v_sp, tau=tau)
    heading: float | np.ndarray = 0.0
    if log.yaw_sp is not None:
        heading = np.stack(fit_quintic_spline(log.t, np.unwrap(log.yaw_sp), tau=tau, sigma=(1e-3, 1.0)), axis=-1)
    return SampledReference(tau, p, v, a, heading)
