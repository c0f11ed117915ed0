"""Figures: the paper's Figure 3, run summaries, the position-law overlay and the verify plots.

Figure 3 of Sec. VII (trajectories in three planes, speed, and the body axes ``b1, b2, b3`` on
the unit sphere), a one-page summary of a run, ``|x - x*|`` of several position laws on one
log-scale plot, the Monte Carlo verify figures, and an animation of one run (:func:`animate`).
Everything draws on Matplotlib ``Figure`` objects and never touches ``matplotlib.pyplot``.
"""

from __future__ import annotations

from vtolpc.plots.animate import animate
from vtolpc.plots.compare import plot_comparison, write_comparison_figures
from vtolpc.plots.estimation import estimation_errors, plot_estimation_errors
from vtolpc.plots.position_laws import (
    plot_position_error_overlay,
)
from vtolpc.plots.trajectory import (
    ALLOWED_FORMATS,
    plot_trajectory,
    write_figure3,
)
from vtolpc.plots.verify import (
    FIGURE_NAMES,
    attitude_error_deg,
    read_samples_csv,
    samples_table,
    tilt_deg,
    verify_figures,
    write_verify_plots,
    write_verify_report,
)

__all__ = [
    "write_figure3",
    "plot_trajectory",
    "ALLOWED_FORMATS",
    "plot_position_error_overlay",
    "plot_comparison",
    "estimation_errors",
    "plot_estimation_errors",
    "animate",
    "write_comparison_figures",
    "write_verify_plots",
    "write_verify_report",
    "verify_figures",
    "read_samples_csv",
    "samples_table",
    "attitude_error_deg",
    "tilt_deg",
    "FIGURE_NAMES",
]
