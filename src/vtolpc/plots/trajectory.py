"""Figures: the paper's Figure 3 and a one-page summary of a single run.

Figure 3 of Roza & Maggiore (IEEE TAC 2014, Sec. VII) shows, per case, the
vehicle trajectory projected on the ``x-y``, ``y-z`` and ``x-z`` planes, the speed ``|v|`` over
time, and the three body axes ``b1, b2, b3`` (the columns of ``R``, eq. 1) traced on the unit
sphere. :func:`write_figure3` reproduces it; :func:`plot_trajectory` draws the summary page used
by ``vtolpc simulate --plot``.

Vertical axis convention
------------------------
The inertial frame has ``e3`` pointing **down** (paper Sec. III). Every panel here plots the
altitude ``-z`` (and, on the unit sphere, the component along ``-e3``) so that "up" on the page
is up in the world; axis labels say so. (The plotted frame ``(e1, e2, -e3)`` is the mirror
image of the inertial one, as in any "z down, plot up" display.)

The figures are built on :class:`matplotlib.figure.Figure` objects and never touch
``matplotlib.pyplot``: no window opens and a user's interactive backend is left alone.
"""

from __future__ import annotations

import pathlib
import re
from collections.abc import Iterable, Mapping
from typing import NamedTuple

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure
from matplotlib.gridspec import SubplotSpec
from matplotlib.lines import Line2D
from mpl_toolkits.mplot3d import Axes3D

from vtolpc.sim.trajectory import Trajectory

__all__ = ["write_figure3", "plot_trajectory", "ALLOWED_FORMATS"]

ALLOWED_FORMATS = ("png", "pdf", "svg")
"""File formats the writers accept."""

_MAX_POINTS = 2500  # samples kept per curve after decimation
_DPI = 150
_AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")  # b1, b2, b3 (and x, y, z components)
_PATH_COLOUR = "tab:blue"
# Marker styles, distinct from the curve colours; drawn in this order so that ``end`` stays
# visible on top of the set point it converges to.
_MARKERS = {
    "target": dict(marker="*", color="gold", markersize=15, linestyle="none", markeredgecolor="k"),
    "start": dict(marker="o", color="white", markersize=7, linestyle="none", markeredgecolor="k", markeredgewidth=1.3),
    "end": dict(marker="s", color="k", markersize=4, linestyle="none"),
}
_LABELS = {"x": "x (m)", "y": "y (m)", "h": "altitude −z (m)"}
_PLANE_AXES = {"x": "x", "y": "y", "h": "z"}  # coordinate names in the panel titles
_UP = np.diag([1.0, 1.0, -1.0])  # inertial components (e1, e2, e3) -> plotted (e1, e2, -e3)
_TIME_LABEL = "time t (s)"


# ----------------------------------------------------------------------------- data preparation
class _Case(NamedTuple):
    """A decimated trajectory ready to plot (altitude ``h = -z``, see the module docstring)."""

    idx: np.ndarray  # (n,) indices of the kept samples in the trajectory
    t: np.ndarray  # (n,) s
    pos: dict  # "x", "y", "h" -> (n,) m
    speed: np.ndarray  # (n,) m/s
    axes: np.ndarray  # (n, 3, 3): axes[:, :, i] is body axis b_{i+1}, components (e1, e2, -e3)
    target_pos: dict  # "x", "y", "h" -> float
    target_axes: np.ndarray  # (3, 3) columns of R*, components (e1, e2, -e3)


def _target(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """Set point ``(x*, R*)`` from ``traj.meta["target"]`` (default ``(0, I)``, as :class:`Trajectory`)."""
    target = traj.meta.get("target", {})
    x_star = np.asarray(target.get("position", np.zeros(3)), dtype=float)
    R_star = np.asarray(target.get("attitude", np.eye(3)), dtype=float)
    return x_star, R_star


def _decimation_indices(traj: Trajectory, max_points: int = _MAX_POINTS) -> np.ndarray:
    """Sample indices spaced evenly in time *and* in arc length of the position and attitude paths.

    A stride in time alone would leave fast manoeuvres (the upside-down flip of case 2 takes a
    fraction of a second out of 45 s) with a handful of points; spacing the samples along
    ``s = t/T + arc(x)/L_x + arc(R)/L_R`` keeps them smooth at any speed. The first and last
    samples are always kept.

    Parameters
    ----------
    traj : Trajectory
        The run, ``N`` samples.
    max_points : int
        Upper bound on the number of indices returned.

    Returns
    -------
    (n,) int array, increasing, ``n <= min(N, max_points)``.
    """
    n = len(traj)
    if n <= max_points:
        return np.arange(n)
    increments = [np.ones(n - 1)]  # time: uniform plant step
    for signal in (traj.x, traj.R.reshape(n, 9)):
        step = np.linalg.norm(np.diff(signal, axis=0), axis=1)
        if step.sum() > 0:
            increments.append(step * (n - 1) / step.sum())
    s = np.concatenate([[0.0], np.cumsum(np.sum(increments, axis=0))])
    idx = np.searchsorted(s, np.linspace(0.0, s[-1], max_points))
    return np.unique(np.clip(idx, 0, n - 1))


def _to_plot(vector: np.ndarray) -> dict:
    """Inertial position(s) -> the plotted coordinates ``x, y`` and altitude ``h = -z``."""
    vector = np.asarray(vector)
    return {"x": vector[..., 0], "y": vector[..., 1], "h": -vector[..., 2]}


def _prepare(traj: Trajectory) -> _Case:
    """Decimate ``traj`` and convert it to the plotted coordinates."""
    idx = _decimation_indices(traj)
    x_star, R_star = _target(traj)
    return _Case(
        idx=idx,
        t=np.asarray(traj.t)[idx],
        pos=_to_plot(np.asarray(traj.x)[idx]),
        speed=traj.speed[idx],
        axes=np.einsum("ij,njk->nik", _UP, np.asarray(traj.R)[idx]),
        target_pos=_to_plot(x_star),
        target_axes=_UP @ R_star,
    )


# ----------------------------------------------------------------------------- Figure 3 panels
def _mark(ax: Axes, point, kind: str, label: str | None = None, **kwargs) -> None:
    """Plot a start/end/target marker at ``point`` (2 or 3 coordinates)."""
    zorder = 5 + list(_MARKERS).index(kind)
    ax.plot(*[[c] for c in point], label=label, zorder=zorder, **{**_MARKERS[kind], **kwargs})


def _panel_projection(ax: Axes, case: _Case, horizontal: str, vertical: str, *, legend: bool) -> None:
    """Trajectory projected on the plane (``horizontal``, ``vertical``), paper Fig. 3 rows 1-3."""
    p, q = case.pos[horizontal], case.pos[vertical]
    ax.plot(p, q, color=_PATH_COLOUR, linewidth=1.4, label="trajectory")
    _mark(ax, (p[0], q[0]), "start", "start $x_0$")
    _mark(ax, (p[-1], q[-1]), "end", "end")
    _mark(ax, (case.target_pos[horizontal], case.target_pos[vertical]), "target", "set point $x^*$")
    ax.set_xlabel(_LABELS[horizontal])
    ax.set_ylabel(_LABELS[vertical])
    ax.set_title(f"{_PLANE_AXES[horizontal]}-{_PLANE_AXES[vertical]} plane", fontsize="medium")
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.08)
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(loc="best", fontsize="small", framealpha=0.85)


def _panel_speed(ax: Axes, case: _Case) -> None:
    """Linear speed ``|v|`` over time, paper Fig. 3 row 4."""
    ax.plot(case.t, case.speed, color=_PATH_COLOUR, linewidth=1.4)
    ax.set_xlabel(_TIME_LABEL)
    ax.set_ylabel("speed |v| (m/s)")
    ax.set_xlim(case.t[0], case.t[-1])
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.set_title("linear speed", fontsize="medium")


def _unit_sphere(ax: Axes3D, n: int = 25) -> None:
    """Faint wireframe unit sphere on a 3-D axes."""
    lon, lat = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    ax.plot_wireframe(
        np.cos(lon) * np.sin(lat),
        np.sin(lon) * np.sin(lat),
        np.cos(lat),
        color="0.6",
        linewidth=0.3,
        alpha=0.35,
    )


def _panel_sphere(ax: Axes3D, case: _Case) -> None:
    """Body axes ``b1, b2, b3`` (columns of ``R``) traced on the unit sphere, paper Fig. 3 row 5."""
    ax.computed_zorder = False  # draw in call order: sphere, traces, then markers on top
    _unit_sphere(ax)
    for i, colour in enumerate(_AXIS_COLOURS):
        trace = case.axes[:, :, i]
        ax.plot(*trace.T, color=colour, linewidth=1.6)
        _mark(ax, case.target_axes[:, i], "target")
        _mark(ax, trace[0], "start")
        _mark(ax, trace[-1], "end")
    for setter in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
        setter(-1.05, 1.05)
    ax.set_box_aspect((1, 1, 1), zoom=0.88)
    ax.set_xlabel("$e_1$")
    ax.set_ylabel("$e_2$")
    ax.set_zlabel("$-e_3$ (up)")
    ax.set_xticks([-1, 0, 1])
    ax.set_yticks([-1, 0, 1])
    ax.set_zticks([-1, 0, 1])
    ax.view_init(elev=22, azim=-55)
    ax.set_title("body axes on the unit sphere", fontsize="medium")
    legend_handles = [Line2D([], [], color=c, linewidth=1.6, label=f"$b_{i + 1}$") for i, c in enumerate(_AXIS_COLOURS)]
    legend_handles += [
        Line2D([], [], label="start $R_0$", **_MARKERS["start"]),
        Line2D([], [], label="end", **_MARKERS["end"]),
        Line2D([], [], label="target $R^*$", **_MARKERS["target"]),
    ]
    ax.legend(handles=legend_handles, loc="upper center", bbox_to_anchor=(0.5, 0.0), fontsize="small", ncol=3)


_PROJECTIONS = (("x", "y"), ("y", "h"), ("x", "h"))
_PANELS = ("xy", "yh", "xh", "speed", "sphere")


def _draw_case(fig: Figure | SubFigure, cells: Mapping[str, SubplotSpec], case: _Case) -> None:
    """Draw one case's five Figure-3 panels into the grid cells named by :data:`_PANELS`."""
    for k, (horizontal, vertical) in enumerate(_PROJECTIONS):
        _panel_projection(fig.add_subplot(cells[horizontal + vertical]), case, horizontal, vertical, legend=(k == 0))
    _panel_speed(fig.add_subplot(cells["speed"]), case)
    _panel_sphere(fig.add_subplot(cells["sphere"], projection="3d"), case)


def _figure3_combined(cases: Mapping[str, _Case]) -> Figure:
    """The paper's layout: one column per case, rows x-y, y-z, x-z, speed, unit sphere."""
    fig = Figure(figsize=(4.6 * len(cases), 19.5), layout="constrained")
    for sub, (label, case) in zip(np.atleast_1d(fig.subfigures(1, len(cases))), cases.items()):
        grid = sub.add_gridspec(len(_PANELS), 1, height_ratios=(1, 1, 1, 0.65, 1.35))
        _draw_case(sub, {name: grid[row, 0] for row, name in enumerate(_PANELS)}, case)
        sub.suptitle(label, fontsize="large", fontweight="bold")
    fig.suptitle("Position control simulations (Roza & Maggiore 2014, Fig. 3)", fontsize="x-large")
    return fig


def _figure3_single(label: str, case: _Case) -> Figure:
    """One case on a landscape page: the three projections above, speed and unit sphere below."""
    fig = Figure(figsize=(14, 10.5), layout="constrained")
    grid = fig.add_gridspec(2, 6, height_ratios=(1, 1.6))
    cells = {"xy": grid[0, 0:2], "yh": grid[0, 2:4], "xh": grid[0, 4:6], "speed": grid[1, 0:3], "sphere": grid[1, 3:6]}
    _draw_case(fig, cells, case)
    fig.suptitle(f"{label}: position control simulation (Roza & Maggiore 2014, Fig. 3)", fontsize="x-large")
    return fig


# ----------------------------------------------------------------------------- file output
def _check_formats(formats) -> tuple[str, ...]:
    """Normalise ``formats`` (a name or an iterable of names) and reject unsupported ones."""
    formats = (formats,) if isinstance(formats, str) else tuple(formats)
    normalised = tuple(str(f).lower().lstrip(".") for f in formats)
    bad = [f for f, n in zip(formats, normalised) if n not in ALLOWED_FORMATS]
    if bad or not normalised:
        raise ValueError(
            f"unsupported figure format(s) {bad or list(formats)!r}: allowed formats are {', '.join(ALLOWED_FORMATS)}."
        )
    return tuple(dict.fromkeys(normalised))


def _slug(label: str) -> str:
    """File-name slug of a case label: ``"Case 1 (upright)"`` -> ``"case-1-upright"``."""
    slug = re.sub(r"[^a-z0-9]+", "-", label.lower()).strip("-")
    if not slug:
        raise ValueError(f"case label {label!r} has no letters or digits to name its file.")
    return slug


def _save(fig: Figure, path: pathlib.Path) -> pathlib.Path:
    """Write ``fig`` to ``path`` (format from the suffix) and return the path."""
    fig.savefig(path, dpi=_DPI, format=path.suffix[1:])
    return path


def write_figure3(
    trajectories: Mapping[str, Trajectory], out_dir, formats: Iterable[str] = ("png",)
) -> list[pathlib.Path]:
    """Reproduce the paper's Figure 3 (Sec. VII).

    For each case: the trajectory projected on the ``x-y``, ``y-z`` and ``x-z`` planes (start,
    end and set point ``x*`` marked; the vertical axis is the altitude ``-z`` since ``e3``
    points down), the speed ``|v|`` over time, and the body axes ``b1, b2, b3`` (columns of
    ``R``) traced on the unit sphere, with ``R0`` and ``R*`` marked.

    Parameters
    ----------
    trajectories : mapping of str to Trajectory
        Case label (e.g. ``"Case 1 (upright)"``) to its run, in column order. The set point is
        read from ``traj.meta["target"]`` (as written by :func:`vtolpc.simulate`).
    out_dir : str or path-like
        Output folder; created if missing.
    formats : iterable of str
        Any of ``"png"``, ``"pdf"``, ``"svg"``.

    Returns
    -------
    list of pathlib.Path
        Per format: ``figure3_<slug>.<fmt>`` for each case, then the combined ``figure3.<fmt>``
        with one column per case (the paper's layout).

    Raises
    ------
    ValueError
        An unsupported format, no trajectories, or two labels with the same file slug.
    """
    formats = _check_formats(formats)
    if not trajectories:
        raise ValueError("write_figure3 needs at least one trajectory.")
    slugs = [_slug(label) for label in trajectories]
    if len(set(slugs)) != len(slugs):
        raise ValueError(f"case labels {list(trajectories)!r} give clashing file names {slugs!r}.")
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cases = {label: _prepare(traj) for label, traj in trajectories.items()}
    figures = {f"figure3_{slug}": _figure3_single(label, case) for slug, (label, case) in zip(slugs, cases.items())}
    figures["figure3"] = _figure3_combined(cases)
    return [_save(fig, out_dir / f"{stem}.{fmt}") for fmt in formats for stem, fig in figures.items()]


# ----------------------------------------------------------------------------- run summary
def _positive(values: np.ndarray) -> np.ndarray:
    """``values`` with non-positive entries masked (NaN), for a log-scale axis."""
    return np.where(values > 0, values, np.nan)


def _time_axes(ax: Axes, t: np.ndarray, ylabel: str, title: str) -> None:
    """Common dressing of a time-series panel."""
    ax.set_xlabel(_TIME_LABEL)
    ax.set_ylabel(ylabel)
    ax.set_xlim(t[0], t[-1])
    ax.set_title(title, fontsize="medium")
    ax.grid(True, alpha=0.3)


def _plot_components(ax: Axes, t: np.ndarray, values: np.ndarray, labels: Iterable[str]) -> None:
    """Plot the columns of ``values`` over ``t`` with one legend entry each."""
    for column, colour, label in zip(np.atleast_2d(values.T), _AXIS_COLOURS, labels):
        ax.plot(t, column, color=colour, linewidth=1.3, label=label)
    ax.legend(fontsize="small")


def plot_trajectory(traj: Trajectory, path) -> pathlib.Path:
    """One-page summary of a single closed-loop run (``vtolpc simulate --plot FILE``).

    Panels: position components and the distance ``|x - x*|`` to the set point (log scale),
    attitude error ``angle(R*^T R)`` in degrees (log scale), thrust ``u`` and torques ``tau``
    (the inputs of the paper's eq. 1-2), and the 3-D path (altitude ``-z`` up). A run that
    recorded a reference (``diagnostics['x_ref']``: tracking, path following) shows the distance
    to ``x*(t)``, the attitude error of eq. (8) and the reference dashed on the 3-D path.

    Parameters
    ----------
    traj : Trajectory
        The run; the set point is read from ``traj.meta["target"]``.
    path : str or path-like
        Output file; its suffix (``.png``, ``.pdf`` or ``.svg``) picks the format. Parent
        folders are created.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        The suffix is not an allowed format.
    """
    path = pathlib.Path(path)
    _check_formats(path.suffix)
    case = _prepare(traj)
    idx, t = case.idx, case.t
    fig = Figure(figsize=(15, 9), layout="constrained")
    grid = fig.add_gridspec(2, 3)

    ax = fig.add_subplot(grid[0, 0])
    _plot_components(ax, t, np.column_stack([case.pos[k] for k in "xyh"]), ("x", "y", "altitude −z"))
    _time_axes(ax, t, "position (m)", "position")

    moving = "x_ref" in traj.diagnostics  # a tracking or path-following run: errors against x*(t) and Rr
    ax = fig.add_subplot(grid[0, 1])
    ax.semilogy(t, _positive(traj.position_error()[idx]), color=_PATH_COLOUR, linewidth=1.3)
    _time_axes(
        ax,
        t,
        "|x − x*(t)| (m)" if moving else "|x − x*| (m)",
        f"distance to the {'reference' if moving else 'set point'}",
    )

    ax = fig.add_subplot(grid[0, 2])
    ax.semilogy(t, _positive(traj.attitude_error_deg()[idx]), color=_PATH_COLOUR, linewidth=1.3)
    _time_axes(
        ax, t, "attitude error ∠(Rrᵀ R), eq. (8) (deg)" if moving else "attitude error ∠(R*ᵀR) (deg)", "attitude error"
    )

    ax = fig.add_subplot(grid[1, 0])
    ax.plot(t, np.asarray(traj.u)[idx], color="k", linewidth=1.3)
    _time_axes(ax, t, "thrust u (N)", "thrust")

    ax = fig.add_subplot(grid[1, 1])
    _plot_components(ax, t, np.asarray(traj.tau)[idx], ("$\\tau_1$", "$\\tau_2$", "$\\tau_3$"))
    _time_axes(ax, t, "torque τ (N m)", "body torques")

    ax = fig.add_subplot(grid[1, 2], projection="3d")
    ax.plot(case.pos["x"], case.pos["y"], case.pos["h"], color=_PATH_COLOUR, linewidth=1.4, label="trajectory")
    if moving:
        ref = _to_plot(np.asarray(traj.diagnostics["x_ref"])[idx])
        ax.plot(ref["x"], ref["y"], ref["h"], color="k", linestyle="--", linewidth=1.0, label="reference $x^*(t)$")
    _mark(ax, [case.pos[k][0] for k in "xyh"], "start", "start $x_0$")
    _mark(ax, [case.pos[k][-1] for k in "xyh"], "end", "end")
    _mark(ax, [case.target_pos[k] for k in "xyh"], "target", "reference at t = 0" if moving else "set point $x^*$")
    lo, hi = ax.get_zlim()
    if hi - lo < 1e-3:  # a level flight: do not blow rounding noise up to the full axis
        mid = 0.5 * (lo + hi)
        ax.set_zlim(mid - 1.0, mid + 1.0)
    ax.set_xlabel(_LABELS["x"])
    ax.set_ylabel(_LABELS["y"])
    ax.set_zlabel(_LABELS["h"])
    ax.set_title("3-D path", fontsize="medium")
    ax.legend(fontsize="small", loc="upper left")

    scenario = traj.meta.get("scenario")
    if isinstance(scenario, dict):  # the CLI records the whole scenario; the title names it
        scenario = scenario.get("name")
    fig.suptitle(
        f"Closed-loop run{f': {scenario}' if scenario else ''}  (t = {t[0]:g} … {t[-1]:g} s)", fontsize="x-large"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    return _save(fig, path)
