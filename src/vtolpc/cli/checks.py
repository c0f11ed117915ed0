"""Checks of the inputs every command shares, made before anything is simulated.

Each raises :class:`~vtolpc.cli.errors.CLIError` naming the option and how to fix it. The
numerical modules are imported inside the functions (the start-up time of ``vtolpc --help``).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from vtolpc.cli.errors import EXIT_FAILED, CLIError, option_names

__all__ = [
    "ENGINES",
    "scenario",
    "simulation_config",
    "engine_choice",
    "check_out_dir",
    "check_writable",
    "check_trajectory_out",
    "figure_formats",
    "check_plot",
]

_TRAJECTORY_SUFFIXES = (".npz", ".csv")
ENGINES = ("auto", "native", "xla")


def scenario(name: str):
    """The built-in scenario ``name``."""
    from vtolpc.scenarios.library import UnknownScenario, get_scenario

    try:
        return get_scenario(name)
    except UnknownScenario as exc:
        raise CLIError(str(exc)) from None


def simulation_config(t_final: float, dt: float, control: str, control_rate: float | None):
    """The :class:`~vtolpc.sim.simulate.SimulationConfig` of ``--t-final --dt --control --control-rate``."""
    from vtolpc.sim.simulate import SimulationConfig

    if control not in ("continuous", "digital"):
        raise CLIError(f"--control must be 'continuous' or 'digital', got {control!r}.")
    for name, val in (("--t-final", t_final), ("--dt", dt)):
        if not (math.isfinite(val) and val > 0):
            raise CLIError(f"{name} must be a finite number of seconds > 0, got {val:g}.")
    if control == "continuous" and control_rate is not None:
        raise CLIError("--control-rate applies to --control digital only (continuous control has no sample rate).")
    if control == "digital" and control_rate is None:
        raise CLIError("--control digital needs --control-rate HZ (e.g. --control-rate 1000).")
    try:
        return SimulationConfig.make(t_final, dt, control, control_rate)
    except ValueError as exc:
        raise CLIError(option_names(str(exc))) from None


def engine_choice(engine: str) -> str:
    """``--engine``: one of ``auto``, ``native``, ``xla``."""
    if engine not in ENGINES:
        raise CLIError(f"--engine must be 'auto', 'native' or 'xla', got {engine!r}.")
    return engine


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
