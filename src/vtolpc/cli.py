"""Command-line interface: ``vtolpc simulate | figure3 | scenarios | bench``.

Exit status: 0 on success, 2 on bad input (one ``vtolpc: error: ...`` line on stderr, checked
before anything is simulated), 1 when a simulation diverges or an output file cannot be
written or read back. Compiled simulators are kept in JAX's persistent compilation cache (see
:mod:`vtolpc._cache`), so repeating a command does not compile again.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import sys
import time
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

__all__ = ["app", "main"]

EXIT_BAD_INPUT = 2
EXIT_FAILED = 1

_EPILOG = (
    "Exit status: 0 success; 2 bad input (one 'vtolpc: error:' line on stderr); "
    "1 the simulation diverged or an output file could not be written. "
    "Compiled simulators are cached in $VTOLPC_CACHE_DIR (default $XDG_CACHE_HOME/vtolpc/jax "
    "or ~/.cache/vtolpc/jax; VTOLPC_CACHE_DIR=off disables it)."
)

app = typer.Typer(
    name="vtolpc",
    help="Modular two-stage position control of underactuated VTOL vehicles (Roza & Maggiore, IEEE TAC 2014).",
    epilog=_EPILOG,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

_TRAJECTORY_SUFFIXES = (".npz", ".csv")
_FIGURE_FORMATS = ("png", "pdf", "svg")
# Arrays the .npz written by `simulate` must hold, with their shapes (N samples).
_NPZ_SHAPES = {
    "t": ("N",),
    "x": ("N", 3),
    "v": ("N", 3),
    "R": ("N", 3, 3),
    "omega": ("N", 3),
    "thrust": ("N",),
    "torque": ("N", 3),
}
# Messages of the core validation name the Python parameters; the CLI shows its options.
_OPTION_NAMES = (
    (re.compile(r"control='digital'"), "--control digital"),
    (re.compile(r"control='continuous'"), "--control continuous"),
    (re.compile(r"\bcontrol_rate\b"), "--control-rate"),
    (re.compile(r"\bt_final\b"), "--t-final"),
    (re.compile(r"(?<![\w-])dt\b"), "--dt"),
)


class _Fail(Exception):
    """A user-facing failure: one line on stderr and an exit code."""

    def __init__(self, message: str, code: int = EXIT_BAD_INPUT):
        super().__init__(message)
        self.code = code


def _one_line(message: str) -> str:
    return " ".join(str(message).split())


def _exit(err: _Fail):
    typer.echo(f"vtolpc: error: {_one_line(err)}", err=True)
    raise typer.Exit(err.code)


def _cli_names(message: str) -> str:
    for pattern, name in _OPTION_NAMES:
        message = pattern.sub(name, message)
    return message


def _progress(message: str) -> None:
    """Progress goes to stderr, and only to a terminal (so errors stay one line in logs)."""
    if sys.stderr.isatty():
        typer.echo(message, err=True)


def _enable_cache() -> None:
    from ._cache import enable_compilation_cache

    enable_compilation_cache()


# ----------------------------------------------------------------------------- validation
def _scenario(name: str):
    from . import UnknownScenario, get_scenario

    try:
        return get_scenario(name)
    except UnknownScenario as exc:
        raise _Fail(str(exc)) from None


def _simulation_config(t_final: float, dt: float, control: str, control_rate: Optional[float]):
    from ._simulate import SimulationConfig

    if control not in ("continuous", "digital"):
        raise _Fail(f"--control must be 'continuous' or 'digital', got {control!r}.")
    for name, val in (("--t-final", t_final), ("--dt", dt)):
        if not (math.isfinite(val) and val > 0):
            raise _Fail(f"{name} must be a finite number of seconds > 0, got {val:g}.")
    if control == "continuous" and control_rate is not None:
        raise _Fail("--control-rate applies to --control digital only (continuous control has no sample rate).")
    if control == "digital" and control_rate is None:
        raise _Fail("--control digital needs --control-rate HZ (e.g. --control-rate 1000).")
    try:
        return SimulationConfig.make(t_final, dt, control, control_rate)
    except ValueError as exc:
        raise _Fail(_cli_names(str(exc))) from None


def _check_writable(path: Path, option: str) -> Path:
    """Fail unless ``path`` can be created or overwritten (checked before any simulation)."""
    if path.exists():
        if path.is_dir():
            raise _Fail(f"{option} {str(path)!r} is a directory, not a file.")
        if not os.access(path, os.W_OK):
            raise _Fail(f"{option} {str(path)!r} is not writable.")
        return path
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise _Fail(f"{option} {str(path)!r}: directory {str(parent)!r} does not exist.")
    if not parent.is_dir():
        raise _Fail(f"{option} {str(path)!r}: {str(parent)!r} is not a directory.")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise _Fail(f"{option} {str(path)!r}: directory {str(parent)!r} is not writable.")
    return path


def _check_out(path: Path) -> Path:
    if path.suffix.lower() not in _TRAJECTORY_SUFFIXES:
        raise _Fail(f"--out {str(path)!r}: unknown file type {path.suffix or '(none)'!r}; use .npz or .csv.")
    if path.suffix not in _TRAJECTORY_SUFFIXES:  # Trajectory.save dispatches on the exact suffix
        raise _Fail(f"--out {str(path)!r}: write the suffix in lower case ({path.suffix.lower()}).")
    return _check_writable(path, "--out")


def _check_plot(path: Path) -> Path:
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()
    ext = path.suffix.lower().lstrip(".")
    if ext not in formats:
        raise _Fail(
            f"--plot {str(path)!r}: unknown image type {path.suffix or '(none)'!r}; use one of "
            f"{', '.join('.' + f for f in sorted(formats))}."
        )
    return _check_writable(path, "--plot")


# ----------------------------------------------------------------------------- metadata
def describe(obj):
    """A JSON-serialisable description of a controller module tree (type and every field)."""
    import equinox as eqx
    import numpy as np

    if isinstance(obj, eqx.Module):
        out = {"type": f"{type(obj).__module__.split('._')[0]}.{type(obj).__qualname__}"}
        for f in dataclasses.fields(obj):
            out[f.name] = describe(getattr(obj, f.name))
        return out
    if hasattr(obj, "__array__") and not isinstance(obj, (str, bytes)):
        a = np.asarray(obj)
        return a.item() if a.ndim == 0 else a.tolist()
    if isinstance(obj, (bool, int, float, str)) or obj is None:
        return obj
    if isinstance(obj, dict):
        return {str(k): describe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [describe(v) for v in obj]
    return repr(obj)


def _meta(scenario, controller, cfg) -> dict:
    import jax

    from . import __version__

    return {
        "vtolpc_version": __version__,
        "jax_version": jax.__version__,
        "command": "simulate",
        "scenario": scenario.to_dict(),
        "parameters": {
            "scenario": scenario.name,
            "t_final": cfg.t_final,
            "dt": cfg.dt,
            "control": cfg.control,
            "control_rate": cfg.control_rate,
            "n_steps": cfg.n_steps,
        },
        "controller": {
            "pmpc": describe(controller.pmpc),
            "extraction": describe(controller.extraction),
            "attitude": describe(controller.attitude),
            "nominal_vehicle": describe(controller.vehicle),
            "target": describe(controller.target),
        },
    }


def _verify_npz(path: Path, n: int) -> None:
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in (*_NPZ_SHAPES, "meta") if k not in data.files]
            if missing:
                raise _Fail(f"{path} lacks {', '.join(missing)} after writing.", EXIT_FAILED)
            for key, shape in _NPZ_SHAPES.items():
                want = tuple(n if s == "N" else s for s in shape)
                if data[key].shape != want:
                    raise _Fail(f"{path}: {key} has shape {data[key].shape}, expected {want}.", EXIT_FAILED)
            json.loads(str(data["meta"]))
    except (OSError, ValueError) as exc:
        raise _Fail(f"could not read back {path}: {exc}", EXIT_FAILED) from None


# ----------------------------------------------------------------------------- summary
def settle_time(t, err, tol: float = 0.01):
    """First time after which ``err`` stays below ``tol`` until the end (``None`` if it never does)."""
    import numpy as np

    inside = np.asarray(err) < tol
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return float(t[0] if outside.size == 0 else t[outside[-1] + 1])


def _summary(scenario, cfg, traj, wall_s: float) -> Table:
    import numpy as np

    err = traj.position_error()
    att = traj.attitude_error_deg()
    t_in = settle_time(traj.t, err, 0.01)
    mode = "continuous" if cfg.control == "continuous" else f"digital, {cfg.control_rate:g} Hz"
    table = Table(title=f"vtolpc simulate {scenario.name}", show_header=False, title_justify="left")
    table.add_column("quantity", style="bold")
    table.add_column("value")
    table.add_row("simulated", f"{cfg.t_final:g} s, dt = {cfg.dt:g} s ({cfg.n_steps} steps), {mode} control")
    table.add_row("final |x - x*|", f"{err[-1]:.3e} m")
    table.add_row("final attitude error", f"{att[-1]:.3e} deg")
    table.add_row("within 1 cm from", "never (not within 1 cm at the end)" if t_in is None else f"t = {t_in:.3f} s")
    k = int(np.argmax(traj.u))
    table.add_row("peak thrust", f"{traj.u[k]:.4g} N at t = {traj.t[k]:.3f} s")
    table.add_row("wall time", f"{wall_s:.3f} s ({cfg.n_steps / wall_s:,.0f} steps/s, incl. any compilation)")
    return table


# ----------------------------------------------------------------------------- commands
@app.command(epilog=_EPILOG)
def simulate(
    scenario: Annotated[str, typer.Argument(metavar="SCENARIO", help="Scenario name (see `vtolpc scenarios`).", show_default=False)],
    t_final: Annotated[float, typer.Option("--t-final", help="Simulated duration, s (> 0, a whole number of steps).")] = 30.0,
    dt: Annotated[float, typer.Option("--dt", help="Plant integration step, s (> 0).")] = 1e-3,
    control: Annotated[
        str, typer.Option("--control", help="'continuous' (feedback at every RK stage) or 'digital' (sampled, zero-order hold).")
    ] = "continuous",
    control_rate: Annotated[
        Optional[float],
        typer.Option("--control-rate", help="Controller rate in Hz for --control digital; --dt must divide its period.", show_default=False),
    ] = None,
    out: Annotated[
        Optional[Path], typer.Option("--out", help="Save the trajectory: FILE.npz (arrays + JSON meta) or FILE.csv.", show_default=False)
    ] = None,
    plot: Annotated[Optional[Path], typer.Option("--plot", help="Plot the trajectory to FILE.png (or .pdf, .svg).", show_default=False)] = None,
):
    """Simulate a scenario under the paper's composed controller and print a summary.

    Exits 2 on bad input (checked before simulating) and 1 if the simulation diverges (the message gives the time and the last good state).
    """
    try:
        sc = _scenario(scenario)
        cfg = _simulation_config(t_final, dt, control, control_rate)
        if out is not None:
            _check_out(out)
        if plot is not None:
            _check_plot(plot)
    except _Fail as exc:
        _exit(exc)

    _enable_cache()
    from . import SimulationDiverged
    from . import simulate as run_simulation

    ctl = sc.build_controller()
    meta = _meta(sc, ctl, cfg)
    _progress(f"simulating {sc.name}: {cfg.t_final:g} s, dt = {cfg.dt:g} s, {cfg.control} control ...")
    t0 = time.perf_counter()
    try:
        traj = run_simulation(
            ctl, sc.initial, plant=sc.vehicle, t_final=cfg.t_final, dt=cfg.dt, control=cfg.control,
            control_rate=cfg.control_rate, meta=meta,
        )
    except SimulationDiverged as exc:
        _exit(_Fail(str(exc), EXIT_FAILED))
    except ValueError as exc:
        _exit(_Fail(_cli_names(str(exc))))
    wall = time.perf_counter() - t0

    written = []
    try:
        if out is not None:
            try:
                traj.save(out)
            except OSError as exc:
                raise _Fail(f"could not write --out {str(out)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
            if out.suffix == ".npz":
                _verify_npz(out, len(traj))
            written.append(out)
        if plot is not None:
            try:
                from ._plots import plot_trajectory
            except ImportError as exc:
                raise _Fail(f"plotting is not available: {exc}", EXIT_FAILED) from None
            try:
                written.append(Path(plot_trajectory(traj, plot)))
            except OSError as exc:
                raise _Fail(f"could not write --plot {str(plot)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
    except _Fail as exc:
        _exit(exc)
    Console().print(_summary(sc, cfg, traj, wall))
    for p in written:  # plain lines, never wrapped or truncated
        typer.echo(f"wrote {p}")


_FIGURE3_CASES = (("Case 1 (upright)", "paper-case1"), ("Case 2 (upside-down)", "paper-case2"))


@app.command(epilog=_EPILOG)
def figure3(
    out_dir: Annotated[Path, typer.Option("--out-dir", help="Directory for the figures (created if missing).")] = Path("figures"),
    formats: Annotated[
        Optional[list[str]],
        typer.Option("--format", help="Image format: png, pdf or svg; repeat (or separate by commas) for several. [default: png]", show_default=False),
    ] = None,
):
    """Reproduce the paper's Fig. 3: simulate cases 1 and 2 (continuous, dt = 1 ms) and plot them.

    Prints the paths of the files written.
    """
    try:
        fmts = []
        for item in formats or ["png"]:
            for f in item.split(","):
                f = f.strip().lower().lstrip(".")
                if f not in _FIGURE_FORMATS:
                    raise _Fail(f"--format must be one of {', '.join(_FIGURE_FORMATS)}, got {f!r}.")
                if f not in fmts:
                    fmts.append(f)
        if out_dir.exists() and not out_dir.is_dir():
            raise _Fail(f"--out-dir {str(out_dir)!r} is not a directory.")
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _Fail(f"--out-dir {str(out_dir)!r} cannot be created: {exc.strerror or exc}.") from None
        if not os.access(out_dir, os.W_OK | os.X_OK):
            raise _Fail(f"--out-dir {str(out_dir)!r} is not writable.")
        try:
            from ._plots import write_figure3
        except ImportError as exc:
            raise _Fail(f"plotting is not available: {exc}", EXIT_FAILED) from None
    except _Fail as exc:
        _exit(exc)

    _enable_cache()
    from . import SimulationDiverged
    from . import simulate as run_simulation

    trajectories = {}
    for label, name in _FIGURE3_CASES:
        sc = _scenario(name)
        ctl = sc.build_controller()
        cfg = _simulation_config(sc.t_final, 1e-3, "continuous", None)
        _progress(f"simulating {name} ({cfg.t_final:g} s) ...")
        try:
            trajectories[label] = run_simulation(
                ctl, sc.initial, plant=sc.vehicle, t_final=cfg.t_final, dt=cfg.dt, control="continuous",
                meta=_meta(sc, ctl, cfg),
            )
        except SimulationDiverged as exc:
            _exit(_Fail(f"{name}: {exc}", EXIT_FAILED))
    try:
        paths = write_figure3(trajectories, out_dir, formats=tuple(fmts))
    except OSError as exc:
        _exit(_Fail(f"could not write the figures to {str(out_dir)!r}: {exc.strerror or exc}", EXIT_FAILED))
    for p in paths:
        typer.echo(str(p))


@app.command(epilog=_EPILOG)
def scenarios():
    """List the registered scenarios (name and description)."""
    from . import get_scenario, scenario_names

    rows = [(n, get_scenario(n)) for n in scenario_names()]
    table = Table(title="vtolpc scenarios", title_justify="left")
    table.add_column("name", style="bold", no_wrap=True)
    table.add_column("t_final", justify="right", no_wrap=True)
    table.add_column("description", no_wrap=True, overflow="fold")
    for name, sc in rows:
        table.add_row(name, f"{sc.t_final:g} s", sc.description)
    console = Console()
    if not console.is_terminal:  # one line per scenario in pipes and logs
        need = max(len(n) + len(sc.description) for n, sc in rows) + 24
        console = Console(width=max(console.width, need))
    console.print(table)


@app.command(epilog=_EPILOG)
def bench(
    repeats: Annotated[int, typer.Option("--repeats", min=1, help="Timed runs per measurement (the median is reported).")] = 5,
    t_final: Annotated[float, typer.Option("--t-final", hidden=True, help="Workload length, s (tests only).")] = 30.0,
    baseline: Annotated[bool, typer.Option("--baseline/--no-baseline", hidden=True, help="Time the SciPy reference.")] = True,
    controller_calls: Annotated[int, typer.Option("--controller-calls", hidden=True, min=1)] = 2000,
):
    """Benchmark the simulator (paper case 1, 30 s at dt = 1 ms) and print ONE JSON object on stdout.

    Measures the cold compile time (persistent cache disabled), continuous and digital (1 kHz) steps per second (median of --repeats runs), one jitted controller call from Python, and the time of an adaptive SciPy DOP853 integration of the same closed loop (skipped if SciPy is missing). Progress goes to stderr.
    """
    try:
        _simulation_config(t_final, 1e-3, "digital", 1000.0)
    except _Fail as exc:
        _exit(exc)
    _enable_cache()
    from ._bench import run_benchmark

    result = run_benchmark(
        repeats,
        t_final=t_final,
        baseline=baseline,
        controller_calls=controller_calls,
        progress=lambda msg: typer.echo(f"[bench] {msg}", err=True),
    )
    typer.echo(json.dumps(result, indent=2, allow_nan=False))


def main() -> None:
    """Entry point of the ``vtolpc`` console script."""
    app(prog_name="vtolpc")


if __name__ == "__main__":  # pragma: no cover
    main()
