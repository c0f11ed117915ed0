"""Checks of the inputs every command shares, made before anything is simulated.

Each raises :class:`~vtolpc.cli.errors.CLIError` naming the option and how to fix it. The
numerical modules are imported inside the functions (the start-up time of ``vtolpc --help``).
"""

from __future__ import annotations

import os
from pathlib import Path

from vtolpc.cli.errors import EXIT_FAILED, CLIError, spec_error

__all__ = [
    "scenario",
    "timing",
    "engine_choice",
    "check_out_dir",
    "check_writable",
    "check_trajectory_out",
    "figure_formats",
    "check_plot",
]

_TRAJECTORY_SUFFIXES = (".npz", ".csv")


def scenario(name: str):
    """The built-in scenario ``name``."""
    from vtolpc.scenarios.library import UnknownScenario, get_scenario

    try:
        return get_scenario(name)
    except UnknownScenario as exc:
        raise CLIError(str(exc)) from None


def timing(t_final: float, dt: float, control: str, control_rate: float | None):
    """The :class:`~vtolpc.Timing` of ``--t-final --dt --control --control-rate``; a bad value is
    refused naming its option (:func:`~vtolpc.cli.errors.spec_error`)."""
    from vtolpc.sim.spec import SpecError, Timing

    try:
        return Timing(t_final, dt, control, control_rate)  # type: ignore[arg-type]
    except SpecError as exc:
        raise spec_error(exc) from None


def engine_choice(engine: str) -> str:
    """``--engine``: one of the engines' names (:data:`vtolpc.engines.ENGINES`)."""
    from vtolpc.engines.policy import check_engine
    from vtolpc.validation import SpecError

    try:
        return check_engine(engine)
    except SpecError as exc:
        raise spec_error(exc) from None


def check_out_dir(out_dir: Path, option: str = "--out-dir") -> Path:
    """``out_dir`` created if missing; fails unless it is a writable directory."""
    if out_dir.exists() and not out_dir.is_dir():
        raise CLIError(f"{option} {str(out_dir)!r} is not a directory.")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CLIError(f"{option} {str(out_dir)!r} cannot be created: {exc.strerror or exc}.") from None
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise CLIError(f"{option} {str(out_dir)!r} is not writable.")
    return out_dir


def check_writable(path: Path, option: str) -> Path:
    """Fail unless ``path`` can be created or overwritten (checked before any simulation)."""
    if path.exists():
        if path.is_dir():
            raise CLIError(f"{option} {str(path)!r} is a directory, not a file.")
        if not os.access(path, os.W_OK):
            raise CLIError(f"{option} {str(path)!r} is not writable.")
        return path
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise CLIError(f"{option} {str(path)!r}: directory {str(parent)!r} does not exist.")
    if not parent.is_dir():
        raise CLIError(f"{option} {str(path)!r}: {str(parent)!r} is not a directory.")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise CLIError(f"{option} {str(path)!r}: directory {str(parent)!r} is not writable.")
    return path


def check_trajectory_out(path: Path) -> Path:
    """``--out FILE.npz|FILE.csv`` of ``simulate``: a known suffix, in a writable place."""
    if path.suffix.lower() not in _TRAJECTORY_SUFFIXES:
        raise CLIError(f"--out {str(path)!r}: unknown file type {path.suffix or '(none)'!r}; use .npz or .csv.")
    if path.suffix not in _TRAJECTORY_SUFFIXES:  # Trajectory.save dispatches on the exact suffix
        raise CLIError(f"--out {str(path)!r}: write the suffix in lower case ({path.suffix.lower()}).")
    return check_writable(path, "--out")


def figure_formats() -> tuple[str, ...]:
    """The image formats the figure writers accept (:data:`vtolpc.plots.trajectory.ALLOWED_FORMATS`).

    Fails with exit status 1 when plotting is not installed."""
    try:
        from vtolpc.plots.trajectory import ALLOWED_FORMATS
    except ImportError as exc:
        raise CLIError(f"plotting is not available: {exc}", EXIT_FAILED) from None
    return ALLOWED_FORMATS


def check_plot(path: Path) -> Path:
    """``--plot FILE``: an image type the figure writers accept, in a writable place."""
    formats = figure_formats()
    if path.suffix.lower().lstrip(".") not in formats:
        raise CLIError(
            f"--plot {str(path)!r}: unknown image type {path.suffix or '(none)'!r}; use one of "
            f"{', '.join('.' + f for f in formats)}."
        )
    return check_writable(path, "--plot")
