"""The estimation errors of runs that fly on an estimator's estimate, over time, on one figure.

Three panels: the attitude estimate's error (the geodesic angle of ``Rh^T R``, degrees), the
position estimate's error ``|xh - x|`` (m, log scale) and the gyro bias estimate's error
``|bh - b|`` (rad/s, log scale), one curve per run (e.g. bias estimation on and off). The
estimates are the ``estimate_*`` and ``gyro_bias*`` diagnostics of :func:`vtolpc.simulate`
(:mod:`vtolpc.estimation`). Like the other figures it draws on a
:class:`matplotlib.figure.Figure` and never touches ``matplotlib.pyplot``.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from vtolpc.geometry.rotations import geodesic_angle
from vtolpc.plots.trajectory import _DPI, ALLOWED_FORMATS
from vtolpc.sim.trajectory import Trajectory

__all__ = ["estimation_errors", "plot_estimation_errors"]


def estimation_errors(traj: Trajectory) -> dict:
    """``{"t", "attitude_deg", "position_m", "bias_rad_s"}`` of a run with an estimator (the bias
    entry is ``None`` when the estimator estimates no bias)."""
    d = traj.diagnostics
    if "estimate_R" not in d:
        raise ValueError("the trajectory has no estimates: simulate it with sensors= and estimator=.")
    bias = None
    if "gyro_bias_estimate" in d:
        bias = np.linalg.norm(d["gyro_bias_estimate"] - d["gyro_bias"], axis=1)
    return {
        "t": np.asarray(traj.t),
        "attitude_deg": np.degrees(np.asarray(geodesic_angle(d["estimate_R"], traj.R))),
        "position_m": np.linalg.norm(d["estimate_x"] - traj.x, axis=1),
        "bias_rad_s": bias,
    }


def plot_estimation_errors(runs: Mapping[str, Trajectory], path, *, title: str | None = None) -> pathlib.Path:
    """Write the figure of the module docstring for the labelled ``runs`` to ``path``
    (``.png``, ``.pdf`` or ``.svg``); returns the path."""
    path = pathlib.Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ALLOWED_FORMATS:
        raise ValueError(
            f"unsupported figure format {path.suffix!r} for {path.name!r}: use {', '.join(ALLOWED_FORMATS)}."
        )
    if not runs:
        raise ValueError("plot_estimation_errors needs at least one trajectory.")
    fig = Figure(figsize=(7.5, 7.0), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for label, traj in runs.items():
        e = estimation_errors(traj)
        axes[0].plot(e["t"], e["attitude_deg"], linewidth=1.0, label=label)
        axes[1].semilogy(e["t"], np.where(e["position_m"] > 0, e["position_m"], np.nan), linewidth=1.0, label=label)
        if e["bias_rad_s"] is not None:
            b = e["bias_rad_s"]
            axes[2].semilogy(e["t"], np.where(b > 0, b, np.nan), linewidth=1.0, label=label)
    for ax, ylabel in zip(axes, ("attitude estimate error (deg)", "|xh − x| (m)", "|bh − b| (rad/s)")):
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize="small")
    axes[-1].set_xlabel("time t (s)")
    fig.suptitle(title or "Estimation errors", fontsize="medium")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI, format=fmt)
    return path
