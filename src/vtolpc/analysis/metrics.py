"""Metrics of one closed-loop run: settling time and peak tilt.

The tables of :mod:`vtolpc.analysis.laws` and :mod:`vtolpc.analysis.comparison` summarise a
:class:`~vtolpc.Trajectory` with these functions, so that a "settling time" or a "peak tilt" means
the same number in every table.
"""

from __future__ import annotations

import numpy as np

__all__ = ["settling_time", "tilt_deg", "peak_tilt_deg"]


def settling_time(t: np.ndarray, error: np.ndarray, tolerance: float) -> float | None:
    """The first sample time after which the error stays within ``tolerance`` to the end.

    With samples ``error[k]`` at times ``t[k]``, ``k = 0 .. n-1``, this is ``t[k0]`` for the
    smallest ``k0`` such that ``error[k] <= tolerance`` for every ``k >= k0`` (a NaN counts as
    outside). It is ``t[0]`` if the error is within the band at every sample, and ``None`` if it
    is outside at the last sample (it never settles within the run).

    Parameters
    ----------
    t : (n,) array
        Sample times (s), increasing.
    error : (n,) array
        The error at each sample (e.g. ``|x - x*|`` in m).
    tolerance : float
        Half-width of the settling band, in the unit of ``error``.

    Returns
    -------
    float or None
    """
    outside = np.flatnonzero(~(np.asarray(error) <= tolerance))
    if outside.size == 0:
        return float(t[0])
    k = int(outside[-1]) + 1
    return float(t[k]) if k < len(t) else None


def tilt_deg(R: np.ndarray) -> np.ndarray:
    """The tilt of each attitude ``R[k]`` (deg): the angle between the thrust axis ``b3 = R e3`` and ``e3``."""
    return np.degrees(np.arccos(np.clip(np.asarray(R)[..., 2, 2], -1.0, 1.0)))


def peak_tilt_deg(R: np.ndarray) -> float:
    """The largest :func:`tilt_deg` over the samples (deg)."""
    return float(np.max(tilt_deg(R)))
