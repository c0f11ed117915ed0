"""Position error of several runs on one plot: the figure of ``vtolpc compare-laws``.

One curve ``|x - x*|`` per point-mass position law (Def. 4.1) on a log scale, with the settling
band of :func:`vtolpc.compare_position_laws` as a dashed line. Like the other figures it draws on a
:class:`matplotlib.figure.Figure` and never touches ``matplotlib.pyplot``.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from vtolpc.plots.trajectory import _DPI, ALLOWED_FORMATS
from vtolpc.sim.simulate import SimulationDiverged
from vtolpc.sim.trajectory import Trajectory

__all__ = ["plot_position_error_overlay"]


def plot_position_error_overlay(
    trajs: Mapping[str, Trajectory | SimulationDiverged],
    path,
    *,
    tolerance: float | None = 0.01,
    title: str | None = None,
) -> pathlib.Path:
    """Overlay ``|x - x*|`` over time (log scale) for several runs, one curve per label.

    Parameters
    ----------
    trajs : mapping of str to Trajectory
        Label -> run (entries that are :class:`SimulationDiverged` are drawn up to the failure).
    path : str or path-like
        Output file; ``.png``, ``.pdf`` or ``.svg``.
    tolerance : float or None
        Draw this settling band (m) as a dashed line.
    title : str, optional

    Returns
    -------
    pathlib.Path
    """
    path = pathlib.Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ALLOWED_FORMATS:
        raise ValueError(
            f"unsupported figure format {path.suffix!r} for {path.name!r}: use {', '.join(ALLOWED_FORMATS)}."
        )
    if not trajs:
        raise ValueError("plot_position_error_overlay needs at least one trajectory.")
    fig = Figure(figsize=(7.5, 4.5), layout="constrained")
    ax = fig.subplots()
    for label, run in trajs.items():
        traj = run.trajectory if isinstance(run, SimulationDiverged) else run
        if traj is None:
            continue
        err = traj.position_error()
        ax.semilogy(traj.t, np.where(err > 0, err, np.nan), linewidth=1.4, label=label)
    if tolerance is not None:
        ax.axhline(tolerance, color="k", linestyle="--", linewidth=0.8, label=f"{tolerance:g} m")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("position error |x − x*| (m)")
    ax.set_title(title or "Position error by position law", fontsize="medium")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI, format=fmt)
    return path
