"""Command-line interface: ``vtolpc simulate | compare-laws | figure3 | scenarios | bench``.

Exit status: 0 on success, 2 on bad input (one ``vtolpc: error: ...`` line on stderr, checked
before anything is simulated), 1 when a simulation diverges or an output file cannot be
written or read back. Compiled simulators are kept in JAX's persistent compilation cache (see
:mod:`vtolpc.cache`), so repeating a command does not compile again.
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
    (re.compile(r"engine='(\w+)'"), r"--engine \1"),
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
    from vtolpc.cache import enable_compilation_cache

    enable_compilation_cache()


# ----------------------------------------------------------------------------- validation
def _scenario(name: str):
    from vtolpc import UnknownScenario, get_scenario

    try:
        return get_scenario(name)
    except UnknownScenario as exc:
        raise _Fail(str(exc)) from None


def _simulation_config(t_final: float, dt: float, control: str, control_rate: Optional[float]):
    from vtolpc.sim.simulate import SimulationConfig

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


def _law_names(values: Optional[list[str]], *, default: list[str]) -> list[str]:
    """Position-law names from repeated and/or comma-separated ``--pmpc`` values (deduplicated)."""
    from vtolpc.analysis.laws import PMPC_LAWS

    names = []
    for item in values or default:
        for name in item.split(","):
            name = name.strip()
            if name not in PMPC_LAWS:
                raise _Fail(f"--pmpc: unknown position law {name!r}; known: {', '.join(PMPC_LAWS)}.")
            if name not in names:
                names.append(name)
    return names


def _saturation_choice(name: str) -> str:
    from vtolpc.analysis.laws import SATURATIONS

    if name not in SATURATIONS:
        raise _Fail(f"--saturation: unknown saturation {name!r}; known: {', '.join(SATURATIONS)}.")
    return name


def _check_mass(value: Optional[float], option: str) -> Optional[float]:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise _Fail(f"{option} must be a finite mass > 0 (kg), got {value:g}.")
    return value


def _with_masses(sc, mass: Optional[float], nominal_mass: Optional[float]):
    """``sc`` with the plant's true mass and the controller's nominal mass replaced where given.

    The plant keeps the scenario's inertia and gravity, and so does the nominal vehicle (the
    scenario's ``nominal``, or its plant when it has none)."""
    from vtolpc import Vehicle

    _check_mass(mass, "--mass")
    _check_mass(nominal_mass, "--nominal-mass")
    plant, nominal = sc.vehicle, sc.nominal or sc.vehicle
    if mass is not None:
        plant = Vehicle(mass, plant.inertia, plant.gravity)
    if nominal_mass is not None:
        nominal = Vehicle(nominal_mass, nominal.inertia, nominal.gravity)
    return dataclasses.replace(sc, vehicle=plant, nominal=nominal)


def _with_initial(sc, initial: Optional[Path], row: Optional[int]):
    """``sc`` starting from row ``row`` of an initial-conditions CSV (e.g. a ``verify`` samples.csv,
    whose ``index`` column is the row number)."""
    if initial is None:
        if row is not None:
            raise _Fail("--row selects a row of --initial FILE.csv; give --initial too.")
        return sc
    from vtolpc import State
    from vtolpc.verify.run import read_initial_csv

    try:
        ic = read_initial_csv(initial)
    except ValueError as exc:
        raise _Fail(f"--initial: {exc}") from None
    if row is None:
        if len(ic) != 1:
            raise _Fail(f"--initial {initial} has {len(ic)} rows; choose one with --row K (0 to {len(ic) - 1}, the index column of a samples.csv).")
        row = 0
    if not 0 <= row < len(ic):
        raise _Fail(f"--row must be in 0..{len(ic) - 1} for {initial}, got {row}.")
    state = State(ic.x[row], ic.v[row], ic.rotations()[row], ic.w[row])
    return dataclasses.replace(sc, initial=state)


def _build_law(name: str, saturation: str):
    from vtolpc.analysis.laws import UnknownLaw, build_pmpc

    try:
        return build_pmpc(name, saturation)
    except UnknownLaw as exc:
        raise _Fail(str(exc)) from None
    except ValueError as exc:
        raise _Fail(f"--pmpc {name} --saturation {saturation}: {exc}") from None


def _registered_name(registry, obj) -> str:
    """The registry key of ``obj``'s class (its class name if it is not registered)."""
    return next((k for k, cls in registry.items() if type(obj) is cls), type(obj).__name__)


def _scenario_law(sc, pmpc: Optional[str], saturation: Optional[str]):
    """``(position law, {"pmpc": name, "saturation": name})`` for ``simulate``.

    Without --pmpc and --saturation: the scenario's own law if it defines one, else the paper's
    eq. (9) with tanh. Otherwise the named law (default nested-saturation) with the named
    saturation (default tanh), built with the registry's default gains."""
    from vtolpc.analysis.laws import PMPC_LAWS, SATURATIONS

    if pmpc is not None:
        names = _law_names([pmpc], default=[])
        if len(names) != 1:
            raise _Fail(f"--pmpc takes one position law here, got {pmpc!r} (compare several with `vtolpc compare-laws`).")
        pmpc = names[0]
    if saturation is not None:
        saturation = _saturation_choice(saturation)
    own = getattr(sc, "pmpc", None)  # a scenario may carry its own law
    if own is not None and pmpc is None and saturation is None:
        sat = getattr(own, "saturation", None)
        return own, {"pmpc": _registered_name(PMPC_LAWS, own), "saturation": None if sat is None else _registered_name(SATURATIONS, sat)}
    name, sat = pmpc or "nested-saturation", saturation or "tanh"
    return _build_law(name, sat), {"pmpc": name, "saturation": sat}


def _build_controller(sc, pmpc, label: str):
    try:
        return sc.build_controller(pmpc=pmpc)
    except ValueError as exc:  # e.g. a saturation bound the nominal vehicle cannot use
        raise _Fail(f"{label}: {exc}") from None


def _check_out_dir(out_dir: Path) -> Path:
    if out_dir.exists() and not out_dir.is_dir():
        raise _Fail(f"--out-dir {str(out_dir)!r} is not a directory.")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _Fail(f"--out-dir {str(out_dir)!r} cannot be created: {exc.strerror or exc}.") from None
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise _Fail(f"--out-dir {str(out_dir)!r} is not writable.")
    return out_dir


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
        out = {"type": f"vtolpc.{type(obj).__qualname__}" if type(obj).__module__.startswith("vtolpc.") else f"{type(obj).__module__}.{type(obj).__qualname__}"}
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


# Equation numbers of the registered position laws in the paper (Sec. VI-A).
_LAW_EQUATIONS = {"nested-saturation": "9", "nested-integral": "10", "pid-antiwindup": "11"}


def _law_label(name: str) -> str:
    eq = _LAW_EQUATIONS.get(name)
    return name if eq is None else f"{name} (eq. {eq})"


def _hover_analysis(pmpc, scenario) -> dict:
    """The law's hover equilibrium for the scenario's mass ratio ``m_true / m_nominal``.

    The same analysis as :func:`vtolpc.compare_position_laws` (``pmpc.hover_equilibrium``)."""
    nominal = scenario.nominal or scenario.vehicle
    ratio = float(scenario.vehicle.mass) / float(nominal.mass)
    out = {"mass_ratio": ratio, "holds_hover": None, "predicted_offset": None}
    try:
        eq = pmpc.hover_equilibrium(ratio, nominal)
    except NotImplementedError as exc:
        return {**out, "description": str(exc), "summary": "no hover analysis for this law"}
    out.update(holds_hover=eq.exists, predicted_offset=eq.offset_norm if eq.exists else None, description=eq.describe())
    if eq.exists:
        out["summary"] = f"holds hover; predicted steady offset {eq.offset_norm:.4g} m"
    else:
        bad, m = eq.failing_level, float(nominal.mass)
        out["summary"] = (
            f"cannot hold hover: level '{bad.name}' must supply {bad.needed * m:.4g} N, "
            f"its authority is {bad.available * m:.4g} N"
        )
    return out


def _hover_warning(pmpc, hover: dict) -> Optional[str]:
    """A warning line when the law cannot hold hover or keeps a steady offset (else None)."""
    if hover["holds_hover"] is False:
        return f"{hover['description']}; simulating anyway."
    offset = hover["predicted_offset"]
    if offset is not None and offset > 1e-12:
        hint = (
            " (a static law keeps this offset by design; integral action, --pmpc nested-integral or "
            "pid-antiwindup, removes it)"
            if pmpc.integral_dim == 0
            else ""
        )
        return f"{hover['description']}{hint}."
    return None


def _warn(message: str) -> None:
    typer.echo(f"vtolpc: warning: {_one_line(message)}", err=True)


def _meta(scenario, controller, cfg, law: Optional[dict] = None, hover: Optional[dict] = None) -> dict:
    import jax

    from vtolpc import __version__

    law_params = {}
    if law is not None:
        nominal = scenario.nominal or scenario.vehicle
        law_params = {
            "pmpc": law["pmpc"],
            "saturation": law["saturation"],
            "mass": float(scenario.vehicle.mass),
            "nominal_mass": float(nominal.mass),
        }
    meta = {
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
            **law_params,
        },
        "controller": {
            "pmpc": describe(controller.pmpc),
            "extraction": describe(controller.extraction),
            "attitude": describe(controller.attitude),
            "nominal_vehicle": describe(controller.vehicle),
            "target": describe(controller.target),
        },
    }
    if hover is not None:
        meta["hover_analysis"] = {k: v for k, v in hover.items() if k != "summary"}
    return meta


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


def _summary(scenario, cfg, traj, wall_s: float, law: Optional[dict] = None, hover: Optional[dict] = None) -> Table:
    import numpy as np

    from vtolpc.analysis.laws import position_law_metrics

    mt = position_law_metrics(traj, tolerance=0.01)  # the numbers `compare-laws` reports
    t_in = mt["settle_time"]
    mode = "continuous" if cfg.control == "continuous" else f"digital, {cfg.control_rate:g} Hz"
    table = Table(title=f"vtolpc simulate {scenario.name}", show_header=False, title_justify="left")
    table.add_column("quantity", style="bold")
    table.add_column("value")
    table.add_row("simulated", f"{cfg.t_final:g} s, dt = {cfg.dt:g} s ({cfg.n_steps} steps), {mode} control")
    if law is not None:
        p = traj.z.shape[1]
        state = "static" if p == 0 else f"integral state p = {p}"
        table.add_row("position law", f"{_law_label(law['pmpc'])}, {law['saturation']} saturation, {state}")
        nominal = scenario.nominal or scenario.vehicle
        table.add_row(
            "masses",
            f"plant {float(scenario.vehicle.mass):g} kg, controller's nominal {float(nominal.mass):g} kg "
            f"(m/m_nominal = {float(scenario.vehicle.mass) / float(nominal.mass):.4g})",
        )
    if hover is not None:
        table.add_row("hover analysis", hover["summary"])
    table.add_row("final |x - x*|", f"{mt['final_error']:.3e} m")
    table.add_row("final attitude error", f"{mt['final_attitude_error_deg']:.3e} deg")
    table.add_row("within 1 cm from", "never (not within 1 cm at the end)" if t_in is None else f"t = {t_in:.3f} s")
    k = int(np.argmax(traj.u))
    table.add_row("peak thrust", f"{mt['peak_thrust']:.4g} N at t = {traj.t[k]:.3f} s")
    table.add_row("peak tilt", f"{mt['peak_tilt_deg']:.4g} deg")
    if traj.z.shape[1]:
        table.add_row("final integral state", f"|z| = {float(np.linalg.norm(traj.z[-1])):.4g}")
    table.add_row("wall time", f"{wall_s:.3f} s ({cfg.n_steps / wall_s:,.0f} steps/s, incl. any compilation)")
    return table


def _scenario_or_file(scenario: Optional[str], config: Optional[Path]):
    """``(Scenario, SimulationSettings or None)`` from the SCENARIO argument or ``--config``."""
    from vtolpc.cli.config import resolve_scenario

    if (scenario is None) == (config is None):
        raise _Fail("give exactly one of SCENARIO (a name or FILE.toml) and --config FILE.toml; see `vtolpc scenarios`.")
    try:
        return resolve_scenario(str(config) if config is not None else scenario)
    except ValueError as exc:
        raise _Fail(str(exc)) from None


def _settings(file_settings, t_final, dt, control, control_rate, seed, delay):
    """Command-line options override the scenario file's [simulation] table, which overrides the defaults."""
    from vtolpc.scenarios.toml_file import SimulationSettings

    base = file_settings if file_settings is not None else SimulationSettings()
    pick = lambda given, default: default if given is None else given  # noqa: E731
    return (
        pick(t_final, base.t_final),
        pick(dt, base.dt),
        pick(control, base.control),
        pick(control_rate, base.control_rate if control is None or control == base.control else None),
        pick(seed, base.seed),
        pick(delay, base.delay),
    )


def _perturbation_kwargs(sc, seed, delay, cfg) -> dict:
    """Keyword arguments of :func:`vtolpc.simulate` for the scenario's disturbances, sensors and actuators."""
    from vtolpc.cli.config import simulation_kwargs

    try:
        kwargs = simulation_kwargs(sc, seed)
    except ValueError as exc:
        raise _Fail(str(exc)) from None
    if delay:
        if cfg.control != "digital":
            raise _Fail("--delay applies to --control digital only.")
        kwargs["delay"] = True
    return kwargs


# ----------------------------------------------------------------------------- commands
@app.command(epilog=_EPILOG)
def simulate(
    scenario: Annotated[
        Optional[str],
        typer.Argument(metavar="[SCENARIO]", help="Scenario name (see `vtolpc scenarios`) or a scenario file FILE.toml.", show_default=False),
    ] = None,
    config: Annotated[
        Optional[Path],
        typer.Option("--config", help="Scenario file (TOML; `vtolpc scenarios --show NAME` prints an example). Its [simulation] table sets the defaults of the options below.", show_default=False),
    ] = None,
    t_final: Annotated[
        Optional[float], typer.Option("--t-final", help="Simulated duration, s (> 0, a whole number of steps). Default: 30.", show_default=False)
    ] = None,
    dt: Annotated[Optional[float], typer.Option("--dt", help="Plant integration step, s (> 0). Default: 0.001.", show_default=False)] = None,
    control: Annotated[
        Optional[str],
        typer.Option("--control", help="'continuous' (feedback at every RK stage) or 'digital' (sampled, zero-order hold). Default: continuous.", show_default=False),
    ] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", help="Seed of every random source (disturbances, sensor noise). Default: 0.", show_default=False)] = None,
    delay: Annotated[
        Optional[bool], typer.Option("--delay/--no-delay", help="Digital control: use the measurement of the previous sample.", show_default=False)
    ] = None,
    control_rate: Annotated[
        Optional[float],
        typer.Option("--control-rate", help="Controller rate in Hz for --control digital; --dt must divide its period.", show_default=False),
    ] = None,
    out: Annotated[
        Optional[Path], typer.Option("--out", help="Save the trajectory: FILE.npz (arrays + JSON meta) or FILE.csv.", show_default=False)
    ] = None,
    plot: Annotated[Optional[Path], typer.Option("--plot", help="Plot the trajectory to FILE.png (or .pdf, .svg).", show_default=False)] = None,
    pmpc: Annotated[
        Optional[str],
        typer.Option(
            "--pmpc",
            help="Position law: nested-saturation (eq. 9), nested-integral (eq. 10) or pid-antiwindup (eq. 11). "
            "Default: the scenario's, i.e. the paper's nested-saturation.",
            show_default=False,
        ),
    ] = None,
    saturation: Annotated[
        Optional[str],
        typer.Option("--saturation", help="Saturation of the position law: tanh or linear-zone. Default: tanh.", show_default=False),
    ] = None,
    mass: Annotated[
        Optional[float],
        typer.Option("--mass", help="The plant's true mass, kg (> 0). Default: the scenario's.", show_default=False),
    ] = None,
    nominal_mass: Annotated[
        Optional[float],
        typer.Option(
            "--nominal-mass",
            help="The controller's nominal mass, kg (> 0); the plant keeps its true mass. Default: the scenario's nominal.",
            show_default=False,
        ),
    ] = None,
    initial: Annotated[
        Optional[Path],
        typer.Option("--initial", help="Start from a row of a CSV with columns x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz (e.g. the samples.csv of `vtolpc verify`) instead of the scenario's initial state.", show_default=False),
    ] = None,
    row: Annotated[
        Optional[int],
        typer.Option("--row", help="The row of --initial (0-based; the `index` column of a samples.csv). Needed when the file has several rows.", show_default=False),
    ] = None,
    engine: Annotated[
        str,
        typer.Option("--engine", help="What runs the loop: 'native' (compiled to SIMD C++, several times faster; needs a C++ compiler; unperturbed runs only), 'xla', or 'auto' (native where it can run). The saved meta says which ran."),
    ] = "auto",
):
    """Simulate a scenario under the composed controller (eq. 6) and print a summary.

    The position law and its saturation are chosen with --pmpc and --saturation (extraction eq. 12 and attitude stabiliser eq. 13 as in the paper). Before simulating, the law's hover analysis for the actual mass ratio m/m_nominal is printed in the summary, with a warning on stderr when the law cannot hold hover or keeps a steady offset (eq. 9 does under a mass error, by design). Exits 2 on bad input (checked before simulating) and 1 if the simulation diverges (the message gives the time and the last good state).
    """
    try:
        if engine not in ("auto", "native", "xla"):
            raise _Fail(f"--engine must be 'auto', 'native' or 'xla', got {engine!r}.")
        sc, file_settings = _scenario_or_file(scenario, config)
        t_final, dt, control, control_rate, seed, delay = _settings(file_settings, t_final, dt, control, control_rate, seed, delay)
        cfg = _simulation_config(t_final, dt, control, control_rate)
        sim_kwargs = _perturbation_kwargs(sc, seed, delay, cfg)
        position_law, law = _scenario_law(sc, pmpc, saturation)
        sc = _with_masses(sc, mass, nominal_mass)
        sc = _with_initial(sc, initial, row)
        if out is not None:
            _check_out(out)
        if plot is not None:
            _check_plot(plot)
        ctl = _build_controller(sc, position_law, f"--pmpc {law['pmpc']} --saturation {law['saturation']}")
    except _Fail as exc:
        _exit(exc)

    hover = _hover_analysis(position_law, sc)
    warning = _hover_warning(position_law, hover)
    if warning is not None:
        _warn(warning)

    _enable_cache()
    from vtolpc import SimulationDiverged
    from vtolpc import simulate as run_simulation

    meta = _meta(sc, ctl, cfg, law, hover)
    meta["parameters"].update(seed=seed, delay=bool(delay))
    _progress(f"simulating {sc.name}: {cfg.t_final:g} s, dt = {cfg.dt:g} s, {cfg.control} control ...")
    t0 = time.perf_counter()
    try:
        traj = run_simulation(
            ctl, sc.initial, t_final=cfg.t_final, dt=cfg.dt, control=cfg.control,
            control_rate=cfg.control_rate, meta=meta, engine=engine, **{**sim_kwargs, "plant": sc.vehicle},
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
                from vtolpc.plots.trajectory import plot_trajectory
            except ImportError as exc:
                raise _Fail(f"plotting is not available: {exc}", EXIT_FAILED) from None
            try:
                written.append(Path(plot_trajectory(traj, plot)))
            except OSError as exc:
                raise _Fail(f"could not write --plot {str(plot)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
    except _Fail as exc:
        _exit(exc)
    Console().print(_summary(sc, cfg, traj, wall, law, hover))
    for p in written:  # plain lines, never wrapped or truncated
        typer.echo(f"wrote {p}")


# ----------------------------------------------------------------------------- compare-laws
# Columns of laws.csv: (header, key of a compare_position_laws row). Numbers are written at full
# precision (repr), so they read back as the very floats computed; an empty cell is None (no
# settling time within the run, no hover equilibrium, or a diverged run).
_LAW_CSV_COLUMNS = (
    ("law", "law"),
    ("pmpc_class", "pmpc_class"),
    ("saturation", "saturation"),
    ("status", "status"),
    ("final_error_m", "final_error"),
    ("settle_time_s", "settle_time"),
    ("peak_thrust_N", "peak_thrust"),
    ("peak_tilt_deg", "peak_tilt_deg"),
    ("final_attitude_error_deg", "final_attitude_error_deg"),
    ("predicted_offset_m", "predicted_offset"),
    ("holds_hover", "holds_hover"),
    ("mass_ratio", "mass_ratio"),
)


def _csv_cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _band(tolerance: float) -> str:
    return f"{tolerance * 100:g} cm" if tolerance < 1 else f"{tolerance:g} m"


def _law_cells(row: dict) -> list[str]:
    """The human-readable cells of one law (Rich table and laws.md)."""
    hover = {True: "yes", False: "no", None: "n/a"}[row["holds_hover"]]
    offset = "none" if row["predicted_offset"] is None else f"{row['predicted_offset']:.3g}"
    if row["status"] != "ok":
        at = row.get("diverged_at")
        return [_law_label(row["law"]), "diverged" if at is None else f"diverged at t = {at:g} s", "-", "-", "-", offset, hover]
    t_in = row["settle_time"]
    return [
        _law_label(row["law"]),
        f"{row['final_error']:.3e}",
        "never" if t_in is None else f"{t_in:.3f}",
        f"{row['peak_thrust']:.4g}",
        f"{row['peak_tilt_deg']:.4g}",
        offset,
        hover,
    ]


def _failure(row: dict) -> str:
    """The reason a law has no numbers (its status without the 'diverged: ' prefix)."""
    status = row["status"]
    return status[len("diverged: "):] if status.startswith("diverged: ") else status


def _law_headers(tolerance: float) -> list[str]:
    return [
        "law",
        "final |x - x*| (m)",
        f"within {_band(tolerance)} from (s)",
        "peak thrust (N)",
        "peak tilt (deg)",
        "predicted offset (m)",
        "holds hover",
    ]


def _laws_markdown(rows, sc, cfg, saturation: str, tolerance: float) -> str:
    nominal = sc.nominal or sc.vehicle
    m, mh = float(sc.vehicle.mass), float(nominal.mass)
    head = _law_headers(tolerance)
    lines = [
        f"# Position laws on `{sc.name}`",
        "",
        f"Plant mass {m:g} kg, controller's nominal mass {mh:g} kg (m/m_nominal = {m / mh:.4g}); "
        f"{saturation} saturation; {cfg.t_final:g} s, dt = {cfg.dt:g} s, continuous control; "
        f"settling band {tolerance:g} m. Predicted offset and holds hover: the law's hover analysis "
        "(`hover_equilibrium`) for this mass ratio.",
        "",
        "| " + " | ".join(h.replace("|", "\\|") for h in head) + " |",
        "|" + "|".join("---" if i == 0 else "---:" for i in range(len(head))) + "|",
    ]
    lines += ["| " + " | ".join(_law_cells(r)) + " |" for r in rows]
    notes = [f"- {r['law']}: {_failure(r)}" for r in rows if r["status"] != "ok"]
    if notes:
        lines += ["", *notes]
    return "\n".join(lines) + "\n"


def _write_laws_csv(path: Path, rows, sc, tolerance: float) -> None:
    import csv

    nominal = sc.nominal or sc.vehicle
    extra = {"plant_mass_kg": float(sc.vehicle.mass), "nominal_mass_kg": float(nominal.mass), "tolerance_m": float(tolerance)}
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([h for h, _ in _LAW_CSV_COLUMNS] + list(extra))
        for r in rows:
            w.writerow([_csv_cell(r[k]) for _, k in _LAW_CSV_COLUMNS] + [_csv_cell(v) for v in extra.values()])


@app.command("compare-laws", epilog=_EPILOG)
def compare_laws(
    scenario: Annotated[
        str, typer.Argument(metavar="SCENARIO", help="Scenario name (see `vtolpc scenarios`).")
    ] = "mass-mismatch",
    pmpc: Annotated[
        Optional[list[str]],
        typer.Option(
            "--pmpc",
            help="Position law to compare: nested-saturation (eq. 9), nested-integral (eq. 10), pid-antiwindup (eq. 11); "
            "repeat (or separate by commas) for several. Default: all three.",
            show_default=False,
        ),
    ] = None,
    saturation: Annotated[str, typer.Option("--saturation", help="Saturation of every law: tanh or linear-zone.")] = "tanh",
    mass: Annotated[
        Optional[float],
        typer.Option("--mass", help="The plant's true mass, kg (> 0). Default: the scenario's.", show_default=False),
    ] = None,
    nominal_mass: Annotated[
        Optional[float],
        typer.Option(
            "--nominal-mass",
            help="The controllers' nominal mass, kg (> 0); the plant keeps its true mass. Default: the scenario's nominal.",
            show_default=False,
        ),
    ] = None,
    t_final: Annotated[
        Optional[float],
        typer.Option("--t-final", help="Simulated duration, s (> 0). Default: the scenario's (60 s for mass-mismatch).", show_default=False),
    ] = None,
    dt: Annotated[float, typer.Option("--dt", help="Plant integration step, s (> 0).")] = 0.01,
    out_dir: Annotated[Path, typer.Option("--out-dir", help="Directory for laws.csv, laws.md and position_error.png (created if missing).")] = Path("laws"),
    tolerance: Annotated[float, typer.Option("--tolerance", help="Settling band for the 'within' column, m (> 0).")] = 0.01,
):
    """Compare position laws on one scenario (default: mass-mismatch, a 10 % mass error).

    Simulates the scenario once per law (continuous control, the same extraction eq. 12 and attitude stabiliser eq. 13) and prints, per law: the final |x - x*|, the time after which it stays within --tolerance ("never" if it is outside at the end), the peak thrust, the peak tilt, and the steady offset predicted by the law's hover analysis with whether an equilibrium exists. Writes the same numbers to DIR/laws.csv (full precision; an empty cell means none) and DIR/laws.md, and the errors over time to DIR/position_error.png. A law whose simulation diverges is reported as such in its row. Exits 2 on bad input (checked before simulating) and 1 if an output file cannot be written.
    """
    import vtolpc.analysis.laws as _laws
    from vtolpc import SimulationDiverged

    try:
        sc = _scenario(scenario)
        names = _law_names(pmpc, default=list(_laws.PMPC_LAWS))
        sat = _saturation_choice(saturation)
        sc = _with_masses(sc, mass, nominal_mass)
        cfg = _simulation_config(sc.t_final if t_final is None else t_final, dt, "continuous", None)
        if not (math.isfinite(tolerance) and tolerance > 0):
            raise _Fail(f"--tolerance must be a finite distance > 0 (m), got {tolerance:g}.")
        built = {}
        for name in names:
            built[name] = _build_law(name, sat)
            _build_controller(sc, built[name], f"--pmpc {name} --saturation {sat}")
        _check_out_dir(out_dir)
        paths = {k: out_dir / f for k, f in (("csv", "laws.csv"), ("md", "laws.md"), ("png", "position_error.png"))}
        for p in paths.values():
            _check_writable(p, "--out-dir")
    except _Fail as exc:
        _exit(exc)

    _enable_cache()
    trajectories = {}
    for name in names:
        _progress(f"simulating {sc.name} under {_law_label(name)}: {cfg.t_final:g} s, dt = {cfg.dt:g} s ...")
        trajectories.update(_laws.simulate_position_laws(sc, {name: built[name]}, t_final=cfg.t_final, dt=cfg.dt))
    rows = _laws.compare_position_laws(sc, built, tolerance=tolerance, trajectories=trajectories)
    rows = [{**r, "saturation": sat} for r in rows]  # the --saturation name (pmpc_class names the law's class)
    for r in rows:
        run = trajectories[r["law"]]
        if isinstance(run, SimulationDiverged):
            r["diverged_at"] = float(run.time)

    nominal = sc.nominal or sc.vehicle
    ratio = float(sc.vehicle.mass) / float(nominal.mass)
    table = Table(
        title=(
            f"vtolpc compare-laws {sc.name}: m = {float(sc.vehicle.mass):g} kg, m_nominal = {float(nominal.mass):g} kg "
            f"(ratio {ratio:.4g}), {sat} saturation, {cfg.t_final:g} s, dt = {cfg.dt:g} s"
        ),
        title_justify="left",
    )
    for i, h in enumerate(_law_headers(tolerance)):
        table.add_column(h, justify="left" if i == 0 else "right", no_wrap=i == 0)
    for r in rows:
        table.add_row(*_law_cells(r))

    try:
        try:
            _write_laws_csv(paths["csv"], rows, sc, tolerance)
            paths["md"].write_text(_laws_markdown(rows, sc, cfg, sat, tolerance))
        except OSError as exc:
            raise _Fail(f"could not write to --out-dir {str(out_dir)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
        try:
            _laws.plot_position_error_overlay(
                {_law_label(k): v for k, v in trajectories.items()},
                paths["png"],
                tolerance=tolerance,
                title=f"{sc.name}: m/m_nominal = {ratio:.4g}, {sat} saturation",
            )
        except ImportError as exc:
            raise _Fail(f"plotting is not available: {exc}", EXIT_FAILED) from None
        except OSError as exc:
            raise _Fail(f"could not write {str(paths['png'])!r}: {exc.strerror or exc}", EXIT_FAILED) from None
    except _Fail as exc:
        _exit(exc)

    console = Console()
    if not console.is_terminal:  # keep the rows whole in pipes and logs
        console = Console(width=max(console.width, 150))
    console.print(table)
    for r in rows:
        if r["status"] != "ok":
            typer.echo(f"{r['law']}: {_one_line(_failure(r))}")
    for p in paths.values():
        typer.echo(f"wrote {p}")


@app.command(epilog=_EPILOG)
def figure3(
    out_dir: Annotated[Path, typer.Option("--out-dir", help="Directory for the figures (created if missing).")] = Path("figures"),
    formats: Annotated[
        Optional[list[str]],
        typer.Option("--format", help="Image format: png, pdf or svg; repeat (or separate by commas) for several. Default: png.", show_default=False),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the disturbed case's noise.")] = 0,
):
    """Reproduce the paper's Fig. 3: simulate case 1, case 1 disturbed and case 2 (continuous, dt = 1 ms) and plot them.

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
        _check_out_dir(out_dir)
        try:
            from vtolpc.plots.trajectory import write_figure3
        except ImportError as exc:
            raise _Fail(f"plotting is not available: {exc}", EXIT_FAILED) from None
    except _Fail as exc:
        _exit(exc)

    _enable_cache()
    from vtolpc import SimulationDiverged
    from vtolpc.cli.config import figure3_runs

    _progress("simulating the three cases of Fig. 3 ...")
    try:
        trajectories = figure3_runs(
            seed, meta=lambda sc, ctl: _meta(sc, ctl, _simulation_config(sc.t_final, 1e-3, "continuous", None))
        )
    except ValueError as exc:
        _exit(_Fail(str(exc)))
    except SimulationDiverged as exc:
        _exit(_Fail(str(exc), EXIT_FAILED))
    try:
        paths = write_figure3(trajectories, out_dir, formats=tuple(fmts))
    except OSError as exc:
        _exit(_Fail(f"could not write the figures to {str(out_dir)!r}: {exc.strerror or exc}", EXIT_FAILED))
    for p in paths:
        typer.echo(str(p))


@app.command(epilog=_EPILOG)
def scenarios(
    show: Annotated[
        Optional[str],
        typer.Option("--show", metavar="NAME", help="Print the documented TOML file of scenario NAME (for `simulate --config`).", show_default=False),
    ] = None,
):
    """List the registered scenarios (name and description), or print one as a scenario file."""
    from vtolpc import get_scenario, scenario_names

    if show is not None:
        from vtolpc.cli.config import show_scenario

        try:
            typer.echo(show_scenario(show))
        except ValueError as exc:
            _exit(_Fail(str(exc)))
        return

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
    batch_sizes: Annotated[
        Optional[list[int]], typer.Option("--batch-size", hidden=True, min=1, help="Batch sizes of the batched simulator (tests).")
    ] = None,
    batch: Annotated[bool, typer.Option("--batch/--no-batch", hidden=True, help="Time the batched simulator.")] = True,
):
    """Benchmark the simulator (paper case 1, 30 s at dt = 1 ms) and print ONE JSON object on stdout.

    Measures the cold compile time (persistent cache disabled), continuous and digital (1 kHz) steps per second (median of --repeats runs), one jitted controller call from Python, and the time of an adaptive SciPy DOP853 integration of the same closed loop (skipped if SciPy is missing). Progress goes to stderr.
    """
    try:
        _simulation_config(t_final, 1e-3, "digital", 1000.0)
    except _Fail as exc:
        _exit(exc)
    _enable_cache()
    from vtolpc.cli.bench import run_benchmark

    result = run_benchmark(
        repeats,
        t_final=t_final,
        baseline=baseline,
        controller_calls=controller_calls,
        batch_sizes=(tuple(batch_sizes) if batch_sizes else (1, 100, 1000, 10000)) if batch else (),
        progress=lambda msg: typer.echo(f"[bench] {msg}", err=True),
    )
    typer.echo(json.dumps(result, indent=2, allow_nan=False))


from vtolpc.cli.compare import compare_command, controllers_command  # noqa: E402

app.command("compare", epilog=_EPILOG)(compare_command)
app.command("controllers", epilog=_EPILOG)(controllers_command)


def _configure_jax() -> None:
    """The process-wide JAX settings the command-line tool runs with (the library sets none).

    float64 (the controller's derivatives and the simulator's accuracy need it) and synchronous
    CPU dispatch (one small call from Python is about three times faster; set
    ``VTOLPC_CPU_ASYNC_DISPATCH=1`` to keep JAX's default).
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    if os.environ.get("VTOLPC_CPU_ASYNC_DISPATCH", "0") != "1":
        jax.config.update("jax_cpu_enable_async_dispatch", False)


def main() -> None:
    """Entry point of the ``vtolpc`` console script."""
    if not {"-h", "--help"} & set(sys.argv[1:]) and len(sys.argv) > 1:
        _configure_jax()
    app(prog_name="vtolpc")



@app.command(epilog=_EPILOG)
def verify(
    scenario: Annotated[str, typer.Argument(metavar="[SCENARIO]", help="Scenario name (see `vtolpc scenarios`); its plant, mass error and perturbations (wind, sensor noise, mixer) are flown.")] = "paper-case2",
    samples: Annotated[int, typer.Option("--samples", help="Number of initial conditions (the first 4 are the special attitudes).")] = 1000,
    t_final: Annotated[Optional[float], typer.Option("--t-final", help="Simulated duration, s. Default: the scenario's.", show_default=False)] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the sampling (jax.random, or the Sobol scrambling); for a perturbed scenario sample i also uses seed + i for its disturbances and noise.")] = 0,
    out: Annotated[Path, typer.Option("--out", help="Output directory: summary.json, samples.csv, chunks/.")] = Path("verify"),
    resume: Annotated[bool, typer.Option("--resume", help="Keep the chunks already in --out (same settings) and run the rest.")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace the run already in --out (its manifest, chunks and report are removed first). Without it (or --resume) a folder holding a run's results is refused.")] = False,
    chunk: Annotated[int, typer.Option("--chunk", help="Samples simulated at once (bounds memory; one compiled shape).")] = 256,
    control: Annotated[str, typer.Option("--control", help="'digital' (sampled, zero-order hold) or 'continuous'.")] = "digital",
    control_rate: Annotated[Optional[float], typer.Option("--control-rate", help="Digital control rate, Hz. Default: 1000.", show_default=False)] = None,
    dt: Annotated[float, typer.Option("--dt", help="Plant integration step, s.")] = 1e-3,
    initial: Annotated[Optional[Path], typer.Option("--initial", help="CSV of initial conditions x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz (e.g. a samples.csv) instead of sampling; the sampling options are then ignored.", show_default=False)] = None,
    radius: Annotated[float, typer.Option("--radius", help="Positions uniform in the ball of this radius (m) about --center.")] = 1.0,
    center: Annotated[str, typer.Option("--center", help="Ball centre: 'initial' (the scenario's x0) or 'target' (x*).")] = "initial",
    max_speed: Annotated[float, typer.Option("--max-speed", help="Velocities uniform in the ball of this radius, m/s.")] = 0.0,
    max_rate: Annotated[float, typer.Option("--max-rate", help="Angular velocities uniform in the ball of this radius, rad/s.")] = 0.0,
    sobol: Annotated[bool, typer.Option("--sobol", help="Scrambled Sobol points instead of pseudo-random ones.")] = False,
    eps_x: Annotated[float, typer.Option("--eps-x", help="Convergence tolerance on |x - x*|, m.")] = 0.05,
    eps_deg: Annotated[float, typer.Option("--eps-deg", help="Convergence tolerance on the attitude error to R*, deg.")] = 2.0,
    t_hold: Annotated[float, typer.Option("--t-hold", help="Both tolerances must hold for the last T_HOLD seconds.")] = 5.0,
    controller: Annotated[Optional[list[str]], typer.Option("--controller", help="Controller to verify (repeat for a paired comparison on the same samples): a name of `vtolpc controllers`, or 'scenario' (the scenario's own). Default: the scenario's own.", show_default=False)] = None,
    attitude: Annotated[str, typer.Option("--attitude", help="Attitude test of convergence: 'full' (within --eps-deg of R*) or 'tilt' (thrust axis within --eps-deg of R* e3, any heading; for heading-hold laws).")] = "full",
    precision: Annotated[str, typer.Option("--precision", help="'float64', or 'float32' for throughput (its verdicts agree with float64; a test checks).")] = "float64",
    engine: Annotated[str, typer.Option("--engine", help="What runs the loop: 'native' (the traced loop body compiled to SIMD C++; about 10x faster; needs a C++ compiler), 'xla' (the vmapped lax.scan), or 'auto' (native where it can run: no random perturbations, a compiler present; else xla). summary.json says which ran.")] = "auto",
    threads: Annotated[Optional[int], typer.Option("--threads", help="Chunks simulated side by side in threads of this process. Default: the usable CPU cores.", show_default=False)] = None,
    workers: Annotated[Optional[int], typer.Option("--workers", help="Run the chunks on a local Dask cluster of this many worker processes (needs vtolpc[dask]).", show_default=False)] = None,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="Run the chunks on the Dask cluster at this address, e.g. tcp://host:8786 (needs vtolpc[dask] there too).", show_default=False)] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the report's figures (settling time vs initial attitude error, fall vs initial tilt, settling-time histogram).")] = True,
    max_chunks: Annotated[Optional[int], typer.Option("--max-chunks", hidden=True, min=0, help="Stop after this many chunks (tests).")] = None,
):
    """Verify almost-global stability by batched Monte Carlo (GitHub issue 5).

    Flies --samples initial conditions (attitudes uniform on SO(3) plus the identity, upside-down and pi rotations about e2 and e3; positions uniform in a ball) in vmapped chunks, keeping per-sample summaries only, and writes summary.json (fraction converged with a Wilson 95% interval, settling-time quantiles, worst cases with their initial conditions) and samples.csv (one row per sample, re-runnable with --initial), and three figures. Several --controller options fly the same samples through each (DIR/<name>/ per controller, comparison.md/.csv side by side with paired McNemar counts). Chunks are written as they finish; --resume continues an interrupted run and gives the same report; --workers N / --scheduler ADDRESS run the chunks on a Dask cluster with the same results. Exits 2 on bad input (checked before simulating).
    """
    from vtolpc.cli.verify import comparison_table, execute, prepare, summary_text

    try:
        plan = prepare(
            scenario, samples=samples, t_final=t_final, dt=dt, control=control, control_rate=control_rate,
            seed=seed, out=out, resume=resume, chunk=chunk, initial=initial, radius=radius, max_speed=max_speed,
            max_rate=max_rate, center=center, sobol=sobol, eps_x=eps_x, eps_deg=eps_deg, t_hold=t_hold,
            controllers=controller, precision=precision, threads=threads, workers=workers, scheduler=scheduler,
            plots=plots, attitude=attitude, engine=engine, overwrite=overwrite,
        )
    except ValueError as exc:
        _exit(_Fail(str(exc)))
    _enable_cache()
    try:
        summary = execute(plan, max_chunks=max_chunks)
    except ValueError as exc:  # e.g. --resume onto a run with other settings
        _exit(_Fail(str(exc)))
    except OSError as exc:
        _exit(_Fail(f"cannot write to --out {str(out)!r}: {exc.strerror or exc}.", EXIT_FAILED))
    if summary is None:
        typer.echo(f"stopped after --max-chunks {max_chunks}; continue with --resume --out {out}", err=True)
        return
    table = comparison_table(summary)
    if table is not None:
        from rich.console import Console

        Console(width=200).print(table)
    typer.echo(summary_text(summary, out))


if __name__ == "__main__":  # pragma: no cover
    main()
