"""``vtolpc simulate``: fly one scenario under the composed controller (eq. 6), or any registered
controller, and print a summary.

The numerical modules (JAX, the simulator, the plots) are imported inside the functions, not at
the top: building the command line must not import them (the start-up time of ``vtolpc --help``).
"""

import dataclasses
import json
import time
from pathlib import Path
from typing import Annotated

import typer

from vtolpc.cli import checks, options
from vtolpc.cli.errors import EXIT_FAILED, CLIError, reports_errors, spec_error, warn
from vtolpc.cli.laws import (
    build_controller,
    build_law,
    hover_analysis,
    hover_warning,
    law_label,
    law_names,
    saturation_choice,
    with_masses,
)
from vtolpc.cli.meta import run_meta
from vtolpc.cli.output import print_table, progress

__all__ = ["simulate"]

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


def _registered_name(registry, obj) -> str:
    """The registry key of ``obj``'s class (its class name if it is not registered)."""
    return next((k for k, cls in registry.items() if type(obj) is cls), type(obj).__name__)


def _scenario_law(sc, pmpc: str | None, saturation: str | None):
    """``(position law, {"pmpc": name, "saturation": name})``.

    Without --pmpc and --saturation: the scenario's own law if it defines one, else the paper's
    eq. (9) with tanh. Otherwise the named law (default nested-saturation) with the named
    saturation (default tanh), built with the registry's default gains."""
    from vtolpc.control.registry import PMPC_LAWS, SATURATIONS

    if pmpc is not None:
        names = law_names([pmpc], default=[])
        if len(names) != 1:
            raise CLIError(
                f"--pmpc takes one position law here, got {pmpc!r} (compare several with `vtolpc compare-laws`)."
            )
        pmpc = names[0]
    if saturation is not None:
        saturation = saturation_choice(saturation)
    own = getattr(sc, "pmpc", None)  # a scenario may carry its own law
    if own is not None and pmpc is None and saturation is None:
        sat = getattr(own, "saturation", None)
        return own, {
            "pmpc": _registered_name(PMPC_LAWS, own),
            "saturation": None if sat is None else _registered_name(SATURATIONS, sat),
        }
    name, sat = pmpc or "nested-saturation", saturation or "tanh"
    return build_law(name, sat), {"pmpc": name, "saturation": sat}


def _with_initial(sc, initial: Path | None, row: int | None):
    """``sc`` starting from row ``row`` of an initial-conditions CSV (e.g. a ``verify`` samples.csv,
    whose ``index`` column is the row number)."""
    if initial is None:
        if row is not None:
            raise CLIError("--row selects a row of --initial FILE.csv; give --initial too.")
        return sc
    from vtolpc.model.vehicle import State
    from vtolpc.verify.sampling import read_initial_csv

    try:
        ic = read_initial_csv(initial)
    except ValueError as exc:
        raise CLIError(f"--initial: {exc}") from None
    if row is None:
        if len(ic) != 1:
            raise CLIError(
                f"--initial {initial} has {len(ic)} rows; choose one with --row K (0 to {len(ic) - 1}, the index column of a samples.csv)."
            )
        row = 0
    if not 0 <= row < len(ic):
        raise CLIError(f"--row must be in 0..{len(ic) - 1} for {initial}, got {row}.")
    state = State(ic.x[row], ic.v[row], ic.rotations()[row], ic.w[row])
    return dataclasses.replace(sc, initial=state)


def _scenario_or_file(scenario: str | None, config: Path | None):
    """The :class:`Scenario` of the SCENARIO argument or of ``--config`` (a scenario file carries
    its timing, perturbations and seed)."""
    from vtolpc.cli.config import resolve_scenario

    if (scenario is None) == (config is None):
        raise CLIError(
            "give exactly one of SCENARIO (a name or FILE.toml) and --config FILE.toml; see `vtolpc scenarios`."
        )
    try:
        return resolve_scenario(str(config) if config is not None else str(scenario))
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def _run_spec(sc, t_final, dt, control, control_rate, seed, delay):
    """The scenario with the options that were given over its timing, seed and delay (a
    ``--control`` other than the scenario's drops the scenario's control rate)."""
    from vtolpc.validation import SpecError

    given = {"t_final": t_final, "dt": dt, "control": control, "control_rate": control_rate}
    given = {k: v for k, v in given.items() if v is not None}
    if control is not None and control != sc.timing.control and control_rate is None:
        given["control_rate"] = None  # the scenario's rate belongs to its own mode
    try:
        timing = sc.timing.replace(**given)
        perturbations = sc.perturbations if delay is None else sc.perturbations.replace(delay=bool(delay))
        perturbations.check(timing)
        return sc.replace(timing=timing, perturbations=perturbations, seed=sc.seed if seed is None else seed)
    except SpecError as exc:
        raise spec_error(exc) from None


def _verify_npz(path: Path, n: int) -> None:
    """Read back the .npz just written: every array of :data:`_NPZ_SHAPES` with ``n`` samples, and the meta."""
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in (*_NPZ_SHAPES, "meta") if k not in data.files]
            if missing:
                raise CLIError(f"{path} lacks {', '.join(missing)} after writing.", EXIT_FAILED)
            for key, shape in _NPZ_SHAPES.items():
                want = tuple(n if s == "N" else s for s in shape)
                if data[key].shape != want:
                    raise CLIError(f"{path}: {key} has shape {data[key].shape}, expected {want}.", EXIT_FAILED)
            json.loads(str(data["meta"]))
    except (OSError, ValueError) as exc:
        raise CLIError(f"could not read back {path}: {exc}", EXIT_FAILED) from None


def _state_rows(traj) -> list[tuple[str, str]]:
    """The summary's rows of the controller state at the end, by part."""
    import numpy as np

    rows = []
    z = traj.z
    feedback = {k: np.asarray(v[-1]) for k, v in z.feedback.items() if np.size(v[-1])}
    if feedback:
        parts = ", ".join(f"|{k}| = {float(np.linalg.norm(v)):.4g}" for k, v in feedback.items())
        rows.append(("final controller state", parts))
    for k, v in z.goal.items():
        rows.append((f"goal state {k}", f"{float(np.asarray(v[-1])):.6g} at the end"))
    if z.hybrid:
        rows.append(
            (
                "hybrid logic",
                f"{int(traj.jumps[-1])} jumps; final logic {np.round(np.asarray(z.logic[-1]), 4).tolist()}",
            )
        )
    return rows


def _summary(scenario, traj, wall_s: float, law: dict | None = None, hover: dict | None = None, controller=None):
    """The summary table: the numbers `compare-laws` reports (settling band 1 cm), and the run's cost."""
    import numpy as np
    from rich.table import Table

    from vtolpc.analysis.laws import position_law_metrics

    timing = scenario.timing
    mt = position_law_metrics(traj, tolerance=0.01)
    t_in = mt["settle_time"]
    mode = "continuous" if timing.control == "continuous" else f"digital, {timing.control_rate:g} Hz"
    table = Table(title=f"vtolpc simulate {scenario.name}", show_header=False, title_justify="left")
    table.add_column("quantity", style="bold")
    table.add_column("value")
    table.add_row("simulated", f"{timing.t_final:g} s, dt = {timing.dt:g} s ({timing.n_steps} steps), {mode} control")
    reference = traj.meta.get("reference")
    if reference is not None:
        table.add_row("reference", f"{reference['type']} (errors against its point x*(t) and eq. (8)'s Rr)")
    if controller is not None:
        table.add_row("controller", controller)
    if law is not None:
        p = int(np.size(traj.z.feedback["pmpc"][-1]))
        state = "static" if p == 0 else f"integral state p = {p}"
        table.add_row("position law", f"{law_label(law['pmpc'])}, {law['saturation']} saturation, {state}")
        nominal = scenario.nominal_vehicle
        table.add_row(
            "masses",
            f"plant {float(scenario.vehicle.mass):g} kg, controller's nominal {float(nominal.mass):g} kg "
            f"(m/m_nominal = {float(scenario.vehicle.mass) / float(nominal.mass):.4g})",
        )
    if hover is not None:
        table.add_row("hover analysis", hover["summary"])
    table.add_row("final |x - x*(t)|" if reference else "final |x - x*|", f"{mt['final_error']:.3e} m")
    table.add_row("final attitude error", f"{mt['final_attitude_error_deg']:.3e} deg")
    table.add_row("within 1 cm from", "never (not within 1 cm at the end)" if t_in is None else f"t = {t_in:.3f} s")
    k = int(np.argmax(traj.u))
    table.add_row("peak thrust", f"{mt['peak_thrust']:.4g} N at t = {traj.t[k]:.3f} s")
    table.add_row("peak tilt", f"{mt['peak_tilt_deg']:.4g} deg")
    for row in _state_rows(traj):
        table.add_row(*row)
    table.add_row("wall time", f"{wall_s:.3f} s ({timing.n_steps / wall_s:,.0f} steps/s, incl. any compilation)")
    return table


def _write(traj, out: Path | None, plot: Path | None) -> list[Path]:
    """Save the trajectory to ``out`` (read back when .npz) and plot it to ``plot``; the paths written."""
    written = []
    if out is not None:
        try:
            traj.save(out)
        except OSError as exc:
            raise CLIError(f"could not write --out {str(out)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
        if out.suffix == ".npz":
            _verify_npz(out, len(traj))
        written.append(out)
    if plot is not None:
        from vtolpc.plots.trajectory import plot_trajectory  # available: checks.check_plot imported it

        try:
            written.append(Path(plot_trajectory(traj, plot)))
        except OSError as exc:
            raise CLIError(f"could not write --plot {str(plot)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
    return written


@reports_errors
def simulate(
    scenario: options.scenario_argument(" or a scenario file FILE.toml") = None,
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            help="Scenario file (TOML; `vtolpc scenarios --show NAME` prints an example). Its simulation table sets the defaults of the options below.",
            show_default=False,
        ),
    ] = None,
    t_final: options.t_final("30") = None,
    dt: options.dt("0.001") = None,
    control: options.control("continuous") = None,
    seed: options.seed("every random source (disturbances, sensor noise)", "0") = None,
    delay: Annotated[
        bool | None,
        typer.Option(
            "--delay/--no-delay",
            help="Digital control: use the measurement of the previous sample.",
            show_default=False,
        ),
    ] = None,
    control_rate: options.control_rate() = None,
    out: options.out("Save the trajectory: FILE.npz (arrays + JSON meta) or FILE.csv.") = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Plot the trajectory to FILE.png (or .pdf, .svg).", show_default=False)
    ] = None,
    controller: Annotated[
        str | None,
        typer.Option(
            "--controller",
            "-c",
            help="Fly this registered controller (see `vtolpc controllers`) on the scenario's goal instead of its own composition; excludes --pmpc and --saturation.",
            show_default=False,
        ),
    ] = None,
    pmpc: options.pmpc(False, "the scenario's, i.e. the paper's nested-saturation") = None,
    saturation: options.saturation("tanh") = None,
    mass: options.Mass = None,
    nominal_mass: options.NominalMass = None,
    initial: options.initial("start from one of its rows instead of the scenario's initial state") = None,
    row: Annotated[
        int | None,
        typer.Option(
            "--row",
            help="The row of --initial (0-based; the `index` column of a samples.csv). Needed when the file has several rows.",
            show_default=False,
        ),
    ] = None,
    engine: options.Engine = "auto",
):
    """Simulate a scenario under the composed controller (eq. 6), or a registered one, and print a summary.

    The position law and its saturation are chosen with --pmpc and --saturation (extraction eq. 12 and attitude stabiliser eq. 13 as in the paper), or any registered controller with --controller. Before simulating, the law's hover analysis for the actual mass ratio m/m_nominal is printed in the summary, with a warning on stderr when the law cannot hold hover or keeps a steady offset (eq. 9 does under a mass error, by design). Options left out take the scenario's own values (a scenario file's simulation table). The saved run holds the controller state by part (z.pmpc, a reference's z.clock, a hybrid law's z.logic and z.jumps). Exits 2 on bad input (checked before simulating) and 1 if the simulation diverges (the message gives the time and the last good state).
    """
    from vtolpc.cache import enable_compilation_cache

    checks.engine_choice(engine)
    sc = _scenario_or_file(scenario, config)
    sc = _run_spec(sc, t_final, dt, control, control_rate, seed, delay)
    sc = with_masses(sc, mass, nominal_mass)
    sc = _with_initial(sc, initial, row)
    if out is not None:
        checks.check_trajectory_out(out)
    if plot is not None:
        checks.check_plot(plot)
    law = hover = position_law = None
    if controller is not None:
        if pmpc is not None or saturation is not None:
            raise CLIError("--controller names a whole controller; it excludes --pmpc and --saturation.")
        ctl = _registered(controller, sc)
    else:
        position_law, law = _scenario_law(sc, pmpc, saturation)
        ctl = build_controller(sc, position_law, f"--pmpc {law['pmpc']} --saturation {law['saturation']}")
    # after every check: bad input answers with its one line before any compiled program is loaded
    # (XLA logs a line on stderr for each executable it loads from the cache on some CPUs)
    enable_compilation_cache()

    if position_law is not None:
        hover = hover_analysis(position_law, sc)
        warning = hover_warning(position_law, hover)
        if warning is not None:
            warn(warning)

    import vtolpc
    from vtolpc.engines.policy import fallback_lines

    meta = run_meta(sc, ctl, law, hover)
    meta["parameters"].update(seed=sc.seed, delay=bool(sc.perturbations.delay), controller=controller)
    timing = sc.timing
    progress(f"simulating {sc.name}: {timing.t_final:g} s, dt = {timing.dt:g} s, {timing.control} control ...")
    t0 = time.perf_counter()
    try:
        traj = sc.simulate(ctl, meta=meta, engine=engine)
    except vtolpc.SimulationDiverged as exc:
        raise CLIError(str(exc), EXIT_FAILED) from None
    except ValueError as exc:
        raise spec_error(exc) from None
    wall = time.perf_counter() - t0
    for line in fallback_lines([traj.meta]):
        typer.echo(line, err=True)

    written = _write(traj, out, plot)
    print_table(_summary(sc, traj, wall, law, hover, controller))
    for p in written:  # plain lines, never wrapped or truncated
        typer.echo(f"wrote {p}")


def _registered(name: str, sc):
    """The registered controller ``name`` flying the scenario's goal (refused, named, if it cannot)."""
    from vtolpc.analysis.comparison import build_comparison_controller
    from vtolpc.control.registry import UnknownController

    try:
        return build_comparison_controller(name, sc)
    except UnknownController as exc:
        raise CLIError(f"--controller: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise CLIError(f"--controller {name} cannot fly {sc.name}: {exc}") from None
