"""Figures of a Monte Carlo stability report (``vtolpc verify``, :mod:`vtolpc.verify.run`).

:func:`write_verify_plots` draws three figures from the per-sample tables of one or several
controllers flown from the **same** initial conditions (a paired comparison: each controller
gets its own colour and marker, and a legend entry):

``settle_vs_attitude``
    Settling time against the initial attitude error ``angle(R*^T R0)`` (0-180 deg). Converged
    samples are points; the others are drawn in a strip above the data (a cross per sample at its
    initial angle, one row per controller), counted in the legend as ``not converged (n)``.
``fall_vs_tilt``
    Fall height ``max(max_z - z0, 0)`` against the initial tilt ``angle(R0 e3, e3)`` (0-180 deg).
    The inertial ``e3`` points **down** in this library, so a larger ``z`` is lower: ``max_z - z0``
    is how far the vehicle dropped below its starting point.
``settle_histogram``
    Histogram of the converged samples' settling times, on bins common to all controllers; the
    legend gives each controller's converged and not-converged counts.

:func:`write_verify_report` draws them from a finished run directory (the runner,
:func:`vtolpc.verify.run.run_verify`, draws nothing). The tables are dicts of NumPy arrays with
the columns of ``samples.csv``:
:func:`read_samples_csv` reads a finished run directory's file back, :func:`samples_table`
builds the same table from a run in memory, and :func:`verify_figures` returns the figures
without saving them. Samples whose
plotted quantity is not finite (an empty CSV cell) are left out of that figure and counted in a
note under it. Like :mod:`vtolpc.plots.trajectory`, the figures are :class:`matplotlib.figure.Figure`
objects that never touch ``matplotlib.pyplot``; the files carry no timestamps (the same inputs
give the same bytes).
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Iterable, Mapping

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.transforms import blended_transform_factory

from vtolpc.geometry.rotations import rotation_from_quaternion
from vtolpc.plots.trajectory import _DPI, _check_formats
from vtolpc.verify.sampling import INITIAL_COLUMNS, read_csv_rows
from vtolpc.verify.store import samples_files

__all__ = [
    "write_verify_plots",
    "write_verify_report",
    "verify_figures",
    "read_samples_csv",
    "samples_table",
    "attitude_error_deg",
    "tilt_deg",
    "FIGURE_NAMES",
]

FIGURE_NAMES = ("settle_vs_attitude", "fall_vs_tilt", "settle_histogram")
"""File stems of the figures, in the order :func:`write_verify_plots` writes them."""

# Columns a table needs for the figures.
_REQUIRED = ("converged", "settle_time", "max_z", "z", "qw", "qx", "qy", "qz")
_QUAT = ("qw", "qx", "qy", "qz")
_BOOL_COLUMNS = ("converged", "diverged")
_TEXT_COLUMNS = ("label", "reason")  # read as strings
# One style per controller (cycled beyond nine): colours avoid red, which marks "not converged"
# when a single controller is plotted; filled markers for samples, line markers for failures.
_COLOURS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
)
_MARKERS = ("o", "s", "^", "D", "v", "P", "<", ">", "h")
_FAIL_MARKERS = ("x", "+", "1", "2", "3", "4", "x", "+", "1")
_SINGLE_FAIL_COLOUR = "tab:red"
_FIGSIZE = (9.0, 5.5)
_MAX_BINS = 60
_ANGLE_TICKS = np.arange(0, 181, 30)
# The rows of "not converged" crosses sit above the largest settling time M: a dashed separator at
# (1 + _STRIP_GAP) M, controller i's row at (1 + _STRIP_FIRST + i _STRIP_STEP) M.
_STRIP_GAP, _STRIP_FIRST, _STRIP_STEP = 0.04, 0.09, 0.06


# ----------------------------------------------------------------------------- angles
def _rotations(q) -> tuple[np.ndarray, tuple]:
    """``(m, 3, 3)`` rotation matrices of the ``(..., 4)`` scalar-first quaternions ``q`` and the
    batch shape ``...``; a zero or non-finite quaternion gives a NaN matrix."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 0 or q.shape[-1] != 4:
        raise ValueError(f"quaternions must have shape (..., 4) (scalar first), got shape {q.shape}.")
    batch = q.shape[:-1]
    flat = q.reshape(-1, 4)
    with np.errstate(invalid="ignore", divide="ignore"):
        norm = np.linalg.norm(flat, axis=1, keepdims=True)
        flat = np.where((norm > 0) & np.isfinite(norm), flat, np.nan)
        return rotation_from_quaternion(flat), batch


def _target_matrix(target_attitude) -> np.ndarray:
    """``R*`` as a (3, 3) rotation matrix from a matrix or a scalar-first quaternion (``None``: I)."""
    if target_attitude is None:
        return np.eye(3)
    t = np.asarray(target_attitude, dtype=float)
    if t.shape == (4,):
        R, _ = _rotations(t)
        t = R[0]
    if t.shape != (3, 3):
        raise ValueError(f"target_attitude must be a 3x3 rotation matrix or a quaternion (4,), got shape {t.shape}.")
    if not (np.all(np.isfinite(t)) and np.allclose(t.T @ t, np.eye(3), atol=1e-6) and np.linalg.det(t) > 0):
        raise ValueError("target_attitude is not a rotation matrix (R^T R = I, det R = +1).")
    return t


def attitude_error_deg(q, target_attitude=None) -> np.ndarray:
    """Geodesic attitude error ``angle(R*^T R0)`` in degrees, in ``[0, 180]``.

    Computed as ``atan2(|vee(skew(E))|, (tr E - 1) / 2)`` with ``E = R*^T R0``, accurate near 0 and
    near 180 deg alike (``arccos`` of the trace loses half the digits near either end).

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Initial attitudes ``R0`` as scalar-first quaternions ``(qw, qx, qy, qz)``; normalised
        here, so only the direction matters (``q`` and ``-q`` give the same angle).
    target_attitude : array_like, shape (3, 3) or (4,), optional
        ``R*``, a rotation matrix or a scalar-first quaternion; default the identity.

    Returns
    -------
    numpy.ndarray, shape (...)
        The angles in degrees; NaN where the quaternion is zero or not finite.

    Raises
    ------
    ValueError
        ``q`` does not end in a dimension of 4, or ``target_attitude`` is not a rotation.
    """
    R, batch = _rotations(q)
    E = np.einsum("ji,njk->nik", _target_matrix(target_attitude), R)  # R*^T R0
    s = 0.5 * np.linalg.norm(
        np.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0], E[:, 1, 0] - E[:, 0, 1]], -1), axis=-1
    )
    c = 0.5 * (np.trace(E, axis1=1, axis2=2) - 1.0)
    return np.degrees(np.arctan2(s, c)).reshape(batch)


def tilt_deg(q) -> np.ndarray:
    """Tilt of the thrust axis: the angle between ``b3 = R0 e3`` and ``e3``, in degrees ``[0, 180]``.

    0 deg is level (upright), 180 deg upside-down; a rotation about ``e3`` (heading) does not tilt.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Scalar-first quaternions ``(qw, qx, qy, qz)`` of ``R0`` (normalised here).

    Returns
    -------
    numpy.ndarray, shape (...)
        The angles in degrees; NaN where the quaternion is zero or not finite.

    Raises
    ------
    ValueError
        ``q`` does not end in a dimension of 4.
    """
    R, batch = _rotations(q)
    b3 = R[:, :, 2]
    return np.degrees(np.arctan2(np.hypot(b3[:, 0], b3[:, 1]), b3[:, 2])).reshape(batch)


# ----------------------------------------------------------------------------- reading samples.csv
def _bool_cell(text: str, path, line: int, column: str) -> bool:
    t = text.strip().lower()
    if t in ("1", "true"):
        return True
    if t in ("0", "false"):
        return False
    raise ValueError(f"{path} line {line}: column {column} must be 0 or 1, got {text!r}.")


def _float_cell(text: str, path, line: int, column: str) -> float:
    t = text.strip()
    if not t:
        return math.nan
    try:
        return float(t)
    except ValueError:
        raise ValueError(f"{path} line {line}: column {column} must be a number or empty, got {text!r}.") from None


def read_samples_csv(path) -> dict:
    """Read the per-sample table ``samples.csv`` written by ``vtolpc verify``.

    Parameters
    ----------
    path : str or path-like
        The CSV file: a header row, then one row per sample (blank lines are skipped).

    Returns
    -------
    dict of str to numpy.ndarray
        One array per column, in the file's order: ``index`` (int), ``label`` (str; ``""`` for a
        sample that is not a special attitude) and ``reason`` (str), ``converged`` and ``diverged`` (bool), every
        other column float, an empty cell read as NaN (``None`` in ``summary.json``).

    Raises
    ------
    ValueError
        The file cannot be read, is empty, repeats a column, or has a row of the wrong length or
        a cell that does not parse (the message names the line and column).
    """
    path = pathlib.Path(path)
    header, rows = read_csv_rows(path, "samples", "the header of a samples.csv")
    if len(set(header)) != len(header):
        raise ValueError(f"{path}: the header repeats a column ({','.join(header)}).")
    cells = {c: [] for c in header}
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise ValueError(f"{path} line {line}: {len(row)} cells, the header has {len(header)}.")
        for c, cell in zip(header, row):
            if c in _TEXT_COLUMNS:
                cells[c].append(cell)
            elif c in _BOOL_COLUMNS:
                cells[c].append(_bool_cell(cell, path, line, c))
            elif c == "index":
                try:
                    cells[c].append(int(cell))
                except ValueError:
                    raise ValueError(f"{path} line {line}: column index must be an integer, got {cell!r}.") from None
            else:
                cells[c].append(_float_cell(cell, path, line, c))
    dtypes = {"index": int, **{c: str for c in _TEXT_COLUMNS}, **{c: bool for c in _BOOL_COLUMNS}}
    return {c: np.array(v, dtype=dtypes.get(c, float)) for c, v in cells.items()}


def samples_table(ic, metrics: Mapping) -> dict:
    """The per-sample table of a run held in memory, as :func:`read_samples_csv` would read it.

    For calling :func:`write_verify_plots` right after :func:`vtolpc.verify.run.run_verify`, without
    reading ``samples.csv`` back.

    Parameters
    ----------
    ic : vtolpc.InitialConditions
        The run's initial conditions (``n`` samples).
    metrics : mapping of str to array_like
        The per-sample metrics (``converged``, ``settle_time``, ... as ``_verify._per_sample``
        returns them), each of length ``n``.

    Returns
    -------
    dict of str to numpy.ndarray
        ``index``, ``label``, the metrics (``converged`` and ``diverged`` bool, the others float
        with every non-finite value as NaN, like an empty CSV cell), then the 13 columns of
        :data:`vtolpc.verify.sampling.INITIAL_COLUMNS`.
    """
    n = len(ic)
    out = {"index": np.arange(n), "label": np.array(list(ic.labels), dtype=str)}
    for c, v in metrics.items():
        v = np.asarray(v).reshape(-1)
        if len(v) != n:
            raise ValueError(f"metric {c!r} has {len(v)} values, the initial conditions {n}.")
        if c in _BOOL_COLUMNS:
            out[c] = _as_bool(v)
        elif c in _TEXT_COLUMNS:
            out[c] = v.astype(str)
        else:
            v = v.astype(float)
            out[c] = np.where(np.isfinite(v), v, np.nan)
    table = ic.table()
    out.update({c: table[:, j].astype(float) for j, c in enumerate(INITIAL_COLUMNS)})
    return out


# ----------------------------------------------------------------------------- data preparation
def _as_bool(a) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype == bool:
        return a
    return np.nan_to_num(a.astype(float), nan=0.0) != 0


def _prepare(results: Mapping, target_attitude) -> dict:
    """Validate the tables and compute the plotted quantities, per controller (in input order)."""
    if not isinstance(results, Mapping) or not results:
        raise ValueError("write_verify_plots needs at least one controller's table (a non-empty dict).")
    R_star = _target_matrix(target_attitude)
    data, n_ref, ic_ref = {}, None, None
    for name, table in results.items():
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"controller names must be non-empty strings, got {name!r}.")
        missing = [c for c in _REQUIRED if c not in table]
        if missing:
            raise ValueError(f"the table of {name!r} lacks the column(s) {', '.join(missing)}.")
        cols = {c: np.asarray(table[c]).reshape(-1) for c in _REQUIRED}
        lengths = {len(v) for v in cols.values()}
        if len(lengths) != 1:
            raise ValueError(f"the columns of {name!r} differ in length ({sorted(lengths)}).")
        n = lengths.pop()
        if n_ref is None:
            n_ref = n
        elif n != n_ref:
            raise ValueError(
                f"{name!r} has {n} samples, the first controller {n_ref}: the tables must hold the same samples."
            )
        q = np.column_stack([cols[c].astype(float) for c in _QUAT]) if n else np.zeros((0, 4))
        ic = {c: np.asarray(table[c], float).reshape(-1) for c in INITIAL_COLUMNS if c in table}
        if any(len(v) != n for v in ic.values()):
            raise ValueError(f"the initial-condition columns of {name!r} differ in length from its metrics.")
        if ic_ref is None:
            ic_ref = ic
        elif set(ic) != set(ic_ref) or not all(
            np.allclose(ic[c], ic_ref[c], rtol=1e-9, atol=1e-12, equal_nan=True) for c in ic
        ):
            raise ValueError(
                f"the initial conditions of {name!r} differ from the first controller's: "
                "the tables must hold the same samples in the same order."
            )
        converged = _as_bool(cols["converged"])
        settle = cols["settle_time"].astype(float)
        max_z, z0 = cols["max_z"].astype(float), cols["z"].astype(float)
        with np.errstate(invalid="ignore"):
            fall = np.where(np.isfinite(max_z) & np.isfinite(z0), np.maximum(max_z - z0, 0.0), np.nan)
        data[name] = {
            "n": n,
            "converged": converged,
            "settle": settle,
            "angle": attitude_error_deg(q, R_star) if n else np.zeros(0),
            "tilt": tilt_deg(q) if n else np.zeros(0),
            "fall": fall,
        }
    return data


def _styles(names) -> dict:
    """Colour and markers per controller; a lone controller's failures are red crosses."""
    single = len(names) == 1
    return {
        name: {
            "colour": _COLOURS[i % len(_COLOURS)],
            "marker": _MARKERS[i % len(_MARKERS)],
            "fail_colour": _SINGLE_FAIL_COLOUR if single else _COLOURS[i % len(_COLOURS)],
            "fail_marker": _FAIL_MARKERS[i % len(_FAIL_MARKERS)],
            "prefix": "" if single else f"{name}: ",
        }
        for i, name in enumerate(names)
    }


def _note_omitted(fig: Figure, omitted: Mapping[str, int], what: str) -> None:
    """Footnote counting, per controller, the samples left out for lack of a finite value."""
    parts = [f"{name}: {k}" if len(omitted) > 1 else f"{k}" for name, k in omitted.items() if k]
    if parts:
        text = f"left out (no finite {what}): {', '.join(parts)} sample(s)"
        fig.supxlabel(text, x=0.01, ha="left", fontsize="small", color="0.35")  # constrained layout keeps room


def _angle_axis(ax: Axes, label: str) -> None:
    """0-180 deg x axis with the upside-down end (180 deg) shaded."""
    ax.set_xlim(0.0, 180.0)
    ax.set_xticks(_ANGLE_TICKS)
    ax.set_xlabel(label)
    ax.axvspan(165.0, 180.0, color="0.92", zorder=0, linewidth=0)
    ax.text(
        172.5,
        0.015,
        "≈180°",
        transform=blended_transform_factory(ax.transData, ax.transAxes),
        ha="center",
        va="bottom",
        fontsize="x-small",
        color="0.4",
    )
    ax.grid(True, alpha=0.3)


def _legend(ax: Axes) -> None:
    """Legend outside the axes on the right (room for ~6 controllers, no 'best' search)."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", framealpha=0.85, borderaxespad=0.0)


def _no_data_note(ax: Axes, text: str) -> None:
    ax.text(
        0.5,
        0.5,
        text,
        transform=ax.transAxes,
        ha="center",
        va="center",
        fontsize="medium",
        color="0.35",
        bbox=dict(boxstyle="round", facecolor="white", edgecolor="0.7"),
    )


def _title_suffix(data: Mapping) -> str:
    """``" (name)"`` for a lone controller (its legend entries carry no name), else ``""``."""
    return f" ({next(iter(data))})" if len(data) == 1 else ""


def _settle_max(data: Mapping) -> float:
    """Largest finite settling time of a converged sample over all controllers (1 s if none)."""
    parts = [d["settle"][d["converged"] & np.isfinite(d["settle"])] for d in data.values()]
    vals = np.concatenate(parts) if parts else np.zeros(0)
    m = float(vals.max()) if vals.size else 0.0
    return m if m > 0 else 1.0


# ----------------------------------------------------------------------------- figures
def _figure_settle_vs_attitude(data: Mapping, styles: Mapping) -> Figure:
    fig = Figure(figsize=_FIGSIZE, layout="constrained")
    ax = fig.add_subplot()
    M = _settle_max(data)
    omitted, any_points = {}, False
    for i, (name, d) in enumerate(data.items()):
        st = styles[name]
        finite_angle = np.isfinite(d["angle"])
        ok = d["converged"] & np.isfinite(d["settle"]) & finite_angle
        fail = ~d["converged"] & finite_angle
        omitted[name] = int(d["n"] - ok.sum() - fail.sum())
        any_points |= bool(ok.any())
        ax.scatter(
            d["angle"][ok],
            d["settle"][ok],
            s=14,
            marker=st["marker"],
            color=st["colour"],
            alpha=0.7,
            linewidths=0,
            label=f"{st['prefix']}converged ({int(ok.sum())})",
            gid=f"{name}/converged",
            zorder=3,
        )
        y_fail = (1.0 + _STRIP_FIRST + i * _STRIP_STEP) * M
        ax.scatter(
            d["angle"][fail],
            np.full(int(fail.sum()), y_fail),
            s=30,
            marker=st["fail_marker"],
            color=st["fail_colour"],
            linewidths=1.2,
            label=f"{st['prefix']}not converged ({int(fail.sum())})",
            gid=f"{name}/not_converged",
            zorder=4,
            clip_on=False,
        )
    top = (1.0 + _STRIP_FIRST + (len(data) - 1) * _STRIP_STEP + 0.05) * M
    ax.axhline((1.0 + _STRIP_GAP) * M, color="0.5", linestyle="--", linewidth=0.8)
    ax.text(
        0.995,
        (1.0 + _STRIP_GAP) * M,
        "not converged ↑ ",
        transform=blended_transform_factory(ax.transAxes, ax.transData),
        ha="right",
        va="bottom",
        fontsize="x-small",
        color="0.35",
    )
    ax.set_ylim(0.0, top)
    ax.set_yticks([t for t in ax.get_yticks() if 0 <= t <= M * (1 + 1e-9)] or [0.0, M])
    _angle_axis(ax, "initial attitude error ∠(R*ᵀR₀) (deg)")
    ax.set_ylabel("settling time (s)")
    ax.set_title("Settling time vs initial attitude error" + _title_suffix(data), fontsize="medium")
    if not any_points:
        _no_data_note(ax, "no sample converged: no settling time to show")
    _legend(ax)
    _note_omitted(fig, omitted, "attitude or settling time")
    return fig


def _figure_fall_vs_tilt(data: Mapping, styles: Mapping) -> Figure:
    fig = Figure(figsize=_FIGSIZE, layout="constrained")
    ax = fig.add_subplot()
    omitted, top = {}, 0.0
    for name, d in data.items():
        st = styles[name]
        ok = np.isfinite(d["tilt"]) & np.isfinite(d["fall"])
        omitted[name] = int(d["n"] - ok.sum())
        if ok.any():
            top = max(top, float(d["fall"][ok].max()))
        ax.scatter(
            d["tilt"][ok],
            d["fall"][ok],
            s=14,
            marker=st["marker"],
            color=st["colour"],
            alpha=0.7,
            linewidths=0,
            label=f"{name} ({int(ok.sum())} samples)",
            gid=f"{name}/fall",
            zorder=3,
        )
    top = top if top > 0 else 1.0
    ax.set_ylim(-0.02 * top, 1.08 * top)  # a margin below 0 keeps the zero falls' markers whole
    _angle_axis(ax, "initial tilt ∠(R₀e₃, e₃) (deg)")
    ax.set_ylabel("fall height max z − z₀ (m; z points down)")
    ax.set_title("Fall height vs initial tilt" + _title_suffix(data), fontsize="medium")
    if not any(omitted[name] < d["n"] for name, d in data.items()):
        _no_data_note(ax, "no sample has a finite fall height")
    _legend(ax)
    _note_omitted(fig, omitted, "tilt or max z")
    return fig


def _histogram_edges(values: np.ndarray) -> np.ndarray:
    """Common bin edges: numpy's ``"auto"`` rule, at most :data:`_MAX_BINS` bins."""
    edges = np.histogram_bin_edges(values, bins="auto")
    if len(edges) - 1 > _MAX_BINS:
        edges = np.histogram_bin_edges(values, bins=_MAX_BINS)
    return edges


def _figure_settle_histogram(data: Mapping, styles: Mapping) -> Figure:
    fig = Figure(figsize=_FIGSIZE, layout="constrained")
    ax = fig.add_subplot()
    settled = {name: d["settle"][d["converged"] & np.isfinite(d["settle"])] for name, d in data.items()}
    pooled = np.concatenate(list(settled.values()))
    single = len(data) == 1
    for name, d in data.items():
        st = styles[name]
        k, fail = len(settled[name]), int((~d["converged"]).sum())
        label = f"{st['prefix']}{k} converged, {fail} not converged"
        if pooled.size:
            counts, edges = np.histogram(settled[name], bins=_histogram_edges(pooled))
            ax.stairs(
                counts,
                edges,
                fill=single,
                color=st["colour"],
                alpha=0.6 if single else 1.0,
                linewidth=1.6,
                label=label,
                gid=f"{name}/histogram",
            )
        else:  # nothing to bin: a legend entry still carries the counts
            ax.plot([], [], color=st["colour"], linewidth=1.6, label=label, gid=f"{name}/histogram")
    if pooled.size:
        ax.set_ylim(bottom=0.0)
    else:
        ax.set_xlim(0.0, 1.0)
        ax.set_ylim(0.0, 1.0)
        _no_data_note(ax, "no sample converged: no settling time to show")
    ax.set_xlabel("settling time (s)")
    ax.set_ylabel("converged samples per bin")
    ax.set_title("Settling-time distribution of the converged samples" + _title_suffix(data), fontsize="medium")
    ax.grid(True, alpha=0.3)
    _legend(ax)
    return fig


def verify_figures(results: Mapping[str, Mapping], *, target_attitude=None) -> dict:
    """Build the three report figures without writing them (what :func:`write_verify_plots` saves).

    Parameters
    ----------
    results : mapping of str to mapping of str to array_like
        Controller name to its per-sample table: at least the columns ``converged``,
        ``settle_time``, ``max_z``, ``z`` and ``qw, qx, qy, qz`` (e.g. from
        :func:`read_samples_csv`), the same samples in the same order for every controller.
    target_attitude : array_like, shape (3, 3) or (4,), optional
        ``R*`` for the attitude error (matrix or scalar-first quaternion); default the identity.

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        Keyed by :data:`FIGURE_NAMES`. Each data artist has a ``gid`` ``"<name>/converged"``,
        ``"<name>/not_converged"``, ``"<name>/fall"`` or ``"<name>/histogram"``.

    Raises
    ------
    ValueError
        No tables, a missing column, tables of different lengths or initial conditions, or a
        ``target_attitude`` that is not a rotation.
    """
    data = _prepare(results, target_attitude)
    styles = _styles(list(data))
    return {
        "settle_vs_attitude": _figure_settle_vs_attitude(data, styles),
        "fall_vs_tilt": _figure_fall_vs_tilt(data, styles),
        "settle_histogram": _figure_settle_histogram(data, styles),
    }


def _save_reproducible(fig: Figure, path: pathlib.Path) -> pathlib.Path:
    """Save like :func:`vtolpc.plots.trajectory._save` but without timestamps or random ids (same bytes per input)."""
    fmt = path.suffix[1:]
    metadata = {"pdf": {"CreationDate": None}, "svg": {"Date": None}}.get(fmt)
    with matplotlib.rc_context({"svg.hashsalt": "vtolpc", "svg.id": None}):
        fig.savefig(path, dpi=_DPI, format=fmt, metadata=metadata)
    return path


def write_verify_plots(
    out_dir, results: Mapping[str, Mapping], *, target_attitude=None, formats: Iterable[str] = ("png",)
) -> list[pathlib.Path]:
    """Write the Monte Carlo report's figures: settling time vs attitude error, fall vs tilt, and
    the settling-time histogram (see the module docstring).

    Parameters
    ----------
    out_dir : str or path-like
        Output folder (e.g. the ``vtolpc verify`` run directory); created if missing.
    results : mapping of str to mapping of str to array_like
        Controller name to its per-sample table (see :func:`verify_figures`); with several
        controllers the figures overlay them, one colour, marker and legend entry each.
    target_attitude : array_like, shape (3, 3) or (4,), optional
        ``R*`` of the run (matrix or scalar-first quaternion); default the identity.
    formats : iterable of str
        Any of ``"png"``, ``"pdf"``, ``"svg"``.

    Returns
    -------
    list of pathlib.Path
        Per format, ``settle_vs_attitude.<fmt>``, ``fall_vs_tilt.<fmt>`` and
        ``settle_histogram.<fmt>`` in ``out_dir``.

    Raises
    ------
    ValueError
        An unsupported format, or invalid tables (see :func:`verify_figures`); nothing is
        written then.
    """
    formats = _check_formats(formats)
    figures = verify_figures(results, target_attitude=target_attitude)
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [_save_reproducible(figures[stem], out_dir / f"{stem}.{fmt}") for fmt in formats for stem in FIGURE_NAMES]


def write_verify_report(out_dir, *, target_attitude=None, formats: Iterable[str] = ("png",)) -> list[pathlib.Path]:
    """Write the figures of the finished ``vtolpc verify`` run in ``out_dir`` into it.

    Reads the ``samples.csv`` of every controller its ``manifest.json`` names (``out_dir`` for
    one, ``out_dir/<name>/`` for several) and calls :func:`write_verify_plots` with them: the
    same figures as from the tables in memory (:func:`read_samples_csv` reads back exactly what
    :func:`samples_table` builds).

    Parameters
    ----------
    out_dir : str or path-like
        A run directory whose report is written (all chunks done).
    target_attitude : array_like, shape (3, 3) or (4,), optional
        ``R*`` of the run; default the identity.
    formats : iterable of str
        Any of ``"png"``, ``"pdf"``, ``"svg"``.

    Returns
    -------
    list of pathlib.Path
        The files written (see :func:`write_verify_plots`).

    Raises
    ------
    ValueError
        ``out_dir`` holds no finished run, or a ``samples.csv`` does not parse.
    """
    tables = {name: read_samples_csv(path) for name, path in samples_files(out_dir).items()}
    return write_verify_plots(out_dir, tables, target_attitude=target_attitude, formats=formats)
