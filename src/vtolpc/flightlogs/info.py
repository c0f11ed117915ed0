"""The info file of a Crazyflie flight: the Lee controller's gains and the vehicle's mass.

A flat YAML mapping, one ``key: value`` per line (``#`` starts a comment), as the data set's
``infoN.yaml`` files are; only this subset of YAML is read, so no YAML library is needed. The keys
are the firmware's parameter names (group ``ctrlLee``): ``Kpos_P{x,y,z}`` (1/s^2),
``Kpos_D{x,y,z}`` (1/s), ``Kpos_I{x,y,z}`` (1/s^3), ``KR_{x,y,z}`` (N m), ``Kw_{x,y,z}``
(N m s), ``KI_{x,y,z}`` (N m / s) and ``mass`` (kg). The firmware multiplies its position gains by
the mass (they are accelerations per metre), its attitude gains are torques.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from vtolpc.flightlogs.errors import FlightLogError

__all__ = ["LeeGains", "GAIN_KEYS", "read_info", "lee_gains"]

GAIN_KEYS = {
    "Kpos_P": ("Kpos_Px", "Kpos_Py", "Kpos_Pz"),
    "Kpos_D": ("Kpos_Dx", "Kpos_Dy", "Kpos_Dz"),
    "Kpos_I": ("Kpos_Ix", "Kpos_Iy", "Kpos_Iz"),
    "KR": ("KR_x", "KR_y", "KR_z"),
    "Kw": ("Kw_x", "Kw_y", "Kw_z"),
    "KI": ("KI_x", "KI_y", "KI_z"),
}
"""Field of :class:`LeeGains` -> its three keys in the info file (body or world x, y, z)."""


class LeeGains(NamedTuple):
    """The firmware Lee controller's parameters of one flight, in the firmware's (z-up) axes.

    Attributes
    ----------
    Kpos_P, Kpos_D, Kpos_I : (3,)
        Position, velocity and position-integral gains (1/s^2, 1/s, 1/s^3).
    KR, Kw, KI : (3,)
        Attitude, rate and attitude-integral gains (N m, N m s, N m/s).
    mass : float
        The mass in the info file (kg).
    """

    Kpos_P: np.ndarray
    Kpos_D: np.ndarray
    Kpos_I: np.ndarray
    KR: np.ndarray
    Kw: np.ndarray
    KI: np.ndarray
    mass: float


def read_info(path) -> dict:
    """The ``key: value`` pairs of an info file (values as strings)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise FlightLogError(f"{path}: cannot be read: {exc.strerror or exc}.") from None
    out = {}
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        key, sep, value = line.partition(":")
        if not sep or not key.strip():
            raise FlightLogError(f"{path} line {lineno}: expected 'key: value', got {line!r}.")
        out[key.strip()] = value.strip()
    return out


def _number(info: dict, key: str, where: str) -> float:
    try:
        value = float(info[key])
    except ValueError:
        raise FlightLogError(f"{where}: {key} must be a number, got {info[key]!r}.") from None
    if not np.isfinite(value) or value < 0:
        raise FlightLogError(f"{where}: {key} must be a finite number >= 0, got {info[key]!r}.")
    return value


def lee_gains(path) -> LeeGains:
    """The :class:`LeeGains` of the info file ``path``; a :class:`FlightLogError` names every
    missing key (all gains and ``mass`` are needed) or a bad value."""
    info = read_info(path)
    where = str(path)
    needed = [k for keys in GAIN_KEYS.values() for k in keys] + ["mass"]
    absent = [k for k in needed if k not in info]
    if absent:
        raise FlightLogError(
            f"{where}: the info file lacks {', '.join(absent)}; the firmware Lee controller needs all its gains and the mass."
        )
    gains = {f: np.array([_number(info, k, where) for k in keys]) for f, keys in GAIN_KEYS.items()}
    mass = _number(info, "mass", where)
    if mass <= 0:
        raise FlightLogError(f"{where}: mass must be > 0 kg, got {info['mass']!r}.")
    return LeeGains(mass=mass, **gains)
