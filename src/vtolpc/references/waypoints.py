"""Waypoints ``(t_i, p_i[, psi_i])``: their checks and their CSV file ``t,x,y,z[,yaw]``.

A waypoint file has one waypoint per row: the time (s), the position (m, e3 down) and optionally
the yaw (rad). An optional first row names the columns (``t,x,y,z`` or ``t,x,y,z,yaw``); blank
rows and rows starting with ``#`` are skipped. Every error names the file and the line.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from jaxtyping import ArrayLike

from vtolpc.validation import as_float_array

__all__ = ["Waypoints", "check_waypoints", "read_waypoints_csv"]

_COLUMNS = ("t", "x", "y", "z", "yaw")


class Waypoints(NamedTuple):
    """Checked waypoints.

    Attributes
    ----------
    times : (n,)
        Strictly increasing, finite (s).
    positions : (n, 3)
        Finite (m).
    yaw : (n,) or None
        Finite (rad), when given.
    labels : tuple of str
        Where each waypoint came from (``"waypoint 3"``, ``"path.csv line 5"``), for messages.
    """

    times: np.ndarray
    positions: np.ndarray
    yaw: np.ndarray | None
    labels: tuple


def check_waypoints(
    times: ArrayLike,
    positions: ArrayLike,
    yaw: ArrayLike | None = None,
    *,
    owner: str = "MinimumSnap",
    labels: Sequence[str] | None = None,
) -> Waypoints:
    """Check waypoints; each error is one line naming the waypoint (or file line) and the field.

    Parameters
    ----------
    times : (n,)
        Waypoint times (s): finite and strictly increasing, ``n >= 2``.
    positions : (n, 3)
        Waypoint positions (m): finite.
    yaw : (n,), optional
        Waypoint yaws (rad): finite.
    owner : str
        The name that starts each message.
    labels : sequence of str, optional
        How to name waypoint ``i`` (default ``"waypoint i"``, counting from 0).
    """
    t = as_float_array(times, f"{owner} times")
    if t.ndim != 1:
        raise ValueError(f"{owner} times must be a 1-D sequence of times (s), got shape {t.shape}.")
    n = t.size
    if n < 2:
        raise ValueError(f"{owner} needs at least two waypoints (a start and an end), got {n}.")
    labels = tuple(labels) if labels is not None else tuple(f"waypoint {i}" for i in range(n))
    p = as_float_array(positions, f"{owner} waypoints")
    if p.shape != (n, 3):
        raise ValueError(f"{owner} waypoints must have shape ({n}, 3), one position per time, got {p.shape}.")
    for i in range(n):
        if not np.isfinite(t[i]):
            raise ValueError(f"{owner} {labels[i]}: time t = {t[i]} is not finite.")
        if not np.all(np.isfinite(p[i])):
            raise ValueError(f"{owner} {labels[i]} (t = {t[i]:g} s): position {p[i].tolist()} is not finite.")
        if i and not t[i] > t[i - 1]:
            raise ValueError(
                f"{owner} times must be strictly increasing: {labels[i]} has t = {t[i]:g} s, "
                f"not after {labels[i - 1]} (t = {t[i - 1]:g} s)."
            )
    if yaw is not None:
        psi = as_float_array(yaw, f"{owner} yaw")
        if psi.shape != (n,):
            raise ValueError(f"{owner} yaw must have shape ({n},), one yaw per waypoint, got {psi.shape}.")
        bad = np.flatnonzero(~np.isfinite(psi))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{owner} {labels[i]} (t = {t[i]:g} s): yaw {psi[i]} is not finite.")
        yaw = psi
    return Waypoints(t, p, yaw, labels)


def _number(text: str, where: str, column: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{where}: column '{column}' is not a number: {text.strip()!r}.") from None


def read_waypoints_csv(path: str | os.PathLike, owner: str = "MinimumSnap") -> Waypoints:
    """Read and check a waypoint file ``t,x,y,z[,yaw]`` (see the module docstring)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"{owner} cannot read the waypoint file {str(path)!r}: {exc.strerror or exc}.") from None
    rows: list[list[float]] = []
    labels: list[str] = []
    width: int | None = None
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
            continue
        where = f"{path.name} line {lineno}"
        cells = [c.strip() for c in row]
        if width is None and not rows and cells[0].lower() == "t":
            names = tuple(c.lower() for c in cells)
            if names not in (_COLUMNS[:4], _COLUMNS):
                raise ValueError(
                    f"{owner} {where}: the header must be 't,x,y,z' or 't,x,y,z,yaw', got {','.join(cells)!r}."
                )
            width = len(names)
            continue
        if len(cells) not in (4, 5) or (width is not None and len(cells) != width):
            expected = f"{width}" if width is not None else "4 or 5"
            raise ValueError(f"{owner} {where}: expected {expected} columns (t,x,y,z[,yaw]), got {len(cells)}.")
        width = len(cells)
        rows.append([_number(c, f"{owner} {where}", name) for c, name in zip(cells, _COLUMNS)])
        labels.append(where)
    if not rows:
        raise ValueError(f"{owner} waypoint file {str(path)!r} has no waypoints (rows t,x,y,z[,yaw]).")
    data = np.array(rows)
    yaw = data[:, 4] if width == 5 else None
    return check_waypoints(data[:, 0], data[:, 1:4], yaw, owner=owner, labels=labels)
