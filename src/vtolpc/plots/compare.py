"""Figures of a controller comparison (:func:`vtolpc.compare`): one overlay per scenario."""

from __future__ import annotations

import pathlib
from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from vtolpc.analysis import ComparisonResult
from vtolpc.sim.simulate import SimulationDiverged

__all__ = ["plot_comparison", "write_comparison_figures"]


def write_comparison_figures(result: ComparisonResult, out_dir) -> list[pathlib.Path]:
    """``<scenario>.png`` in ``out_dir`` for every scenario of ``result`` (:func:`plot_comparison`)."""
    out = pathlib.Path(out_dir)
    files = []
    for sc_name in dict.fromkeys(r["scenario"] for r in result.rows):
        runs = {c: r for (c, s), r in result.trajectories.items() if s == sc_name}
        files.append(plot_comparison(runs, out / f"{sc_name}.png", title=sc_name))
    return files


def plot_comparison(runs: Mapping, path, *, title: str | None = None) -> pathlib.Path:
    """Overlay ``|x - x*|`` (log), attitude error and thrust over time, one curve per controller."""
    path = pathlib.Path(path)
    fig = Figure(figsize=(8.0, 8.5), layout="constrained")
    ax_e, ax_a, ax_u = fig.subplots(3, 1, sharex=True)
    colours = [f"C{i}" for i in range(10)]
    for i, (label, run) in enumerate(runs.items()):
        traj = run.trajectory if isinstance(run, SimulationDiverged) else run
        if traj is None:
            continue
        style = dict(color=colours[i % 10], linestyle=("-", "--", "-.")[(i // 10) % 3], linewidth=1.2, label=label)
        step = max(1, len(traj) // 3000)
        t = traj.t[::step]
        err = traj.position_error()[::step]
        ax_e.semilogy(t, np.where(err > 0, err, np.nan), **style)
        ax_a.plot(t, traj.attitude_error_deg()[::step], **style)
        ax_u.plot(t, traj.u[::step], **style)
    for tol in (0.05, 0.01):
        ax_e.axhline(tol, color="k", linestyle="--", linewidth=0.7)
    ax_e.set_ylabel("|x − x*| (m)")
    ax_a.set_ylabel("attitude error to R* (deg)")
    ax_u.set_ylabel("thrust u (N)")
    ax_u.set_xlabel("time t (s)")
    for ax in (ax_e, ax_a, ax_u):
        ax.grid(True, which="both", alpha=0.3)
    ax_e.legend(fontsize="small", ncol=2)
    ax_e.set_title(title or "controller comparison", fontsize="medium")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path
