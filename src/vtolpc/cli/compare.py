"""``vtolpc compare`` and ``vtolpc controllers``: the registered controllers, flown side by side.

Exit status as the other commands (:mod:`vtolpc.cli.errors`): 2 on bad input (checked before
anything is simulated), 1 if an output cannot be written. A diverging run is a row of the table
(``status``), not a failure. The numerical modules are imported inside the functions (the
start-up time of ``vtolpc --help``).
"""

from pathlib import Path
from typing import Annotated

import typer

from vtolpc.cli import checks, options
from vtolpc.cli.errors import EXIT_FAILED, CLIError, reports_errors, spec_error
from vtolpc.cli.listing import Json, print_listing
from vtolpc.cli.output import print_table, progress_bar

__all__ = ["compare_command", "controllers_command"]


def _known(names: list[str], registry, what: str) -> list[str]:
    """``names`` deduplicated, each a key of ``registry`` (``what``: "controller" or "scenario")."""
    for n in names:
        if n not in registry:
            raise CLIError(f"unknown {what} {n!r}; known {what}s: {', '.join(registry)}")
    return list(dict.fromkeys(names))


@reports_errors
def compare_command(
    controller: options.controllers("", "all", "-c") = None,
    scenario: Annotated[
        list[str] | None,
        typer.Option(
            "--scenario",
            "-s",
            help="Scenario name (see `vtolpc scenarios`); repeat for several. Default: paper-case1.",
            show_default=False,
        ),
    ] = None,
    out: options.out("Output directory for table.md, table.csv and <scenario>.png (created if missing).") = Path(
        "compare"
    ),
    t_final: options.t_final("each scenario's") = None,
    dt: options.Dt = 0.005,
    control: options.control() = "continuous",
    control_rate: options.control_rate() = None,
    plots: options.plots("the overlay figures") = True,
    seed: options.seed("a perturbed scenario's disturbances and noise, the same for every controller") = 0,
    unlimited: Annotated[
        bool,
        typer.Option(
            "--unlimited",
            help="Apply every command as it is, even outside the actuator range (labelled 'unlimited' in the table). "
            "Default: every controller flies through the same limits (the scenario's rotor limits, else thrust in "
            "[0, 2 m g] and |tau_i| <= 150 rad/s^2 J_ii).",
        ),
    ] = False,
    quiet: options.Quiet = False,
):
    """Fly controllers on scenarios and tabulate settling times, overshoot, tilt, thrust, torque, effort and fall.

    Every controller flies through the same actuator limits and every command outside them is flagged (--unlimited: flown as commanded). Writes DIR/table.md, DIR/table.csv (one row per controller x scenario) and DIR/<scenario>.png (overlays of |x - x*|, attitude error and thrust), and prints the table.
    """
    from vtolpc.analysis.comparison import compare, comparison_table
    from vtolpc.cache import enable_compilation_cache
    from vtolpc.control.registry import CONTROLLERS
    from vtolpc.engines.policy import fallback_lines
    from vtolpc.scenarios.library import SCENARIOS, get_scenario
    from vtolpc.sim.spec import SpecError, Timing

    names = _known(list(controller) if controller else list(CONTROLLERS), CONTROLLERS, "controller")
    scs = [get_scenario(n) for n in _known(list(scenario) if scenario else ["paper-case1"], SCENARIOS, "scenario")]
    timings = {}
    for sc in scs:
        try:
            timings[sc.name] = Timing(sc.t_final if t_final is None else t_final, dt, control, control_rate)  # type: ignore[arg-type]
        except SpecError as exc:
            raise CLIError(f"scenario {sc.name}: {spec_error(exc)}") from None
    checks.check_out_dir(out, "--out")

    enable_compilation_cache()
    try:
        with progress_bar("compare", len(names) * len(scs), quiet=quiet) as bar:
            result = compare(
                names,
                scs,
                timing=timings,
                out_dir=out,
                progress=bar.begin,
                seed=seed,
                limits=not unlimited,
            )
        if plots:
            from vtolpc.plots.compare import write_comparison_figures

            result.files += write_comparison_figures(result, out)
    except OSError as exc:
        raise CLIError(f"could not write to --out {str(out)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
    for line in fallback_lines([getattr(run, "meta", None) for run in result.trajectories.values()]):
        typer.echo(line, err=True)
    title = (
        "vtolpc compare (unlimited: commands applied as they are)" if unlimited else "vtolpc compare (actuator limits)"
    )
    print_table(comparison_table(result.rows, title), 240)
    for p in result.files:
        typer.echo(f"wrote {p}")


@reports_errors
def controllers_command(as_json: Json = False):
    """List the registered controllers: module compositions (class PC) and baselines, one line each."""
    from vtolpc.control.registry import CONTROLLERS, controller_kind, controller_summary

    rows = [{"name": n, "kind": controller_kind(n), "description": controller_summary(n)} for n in CONTROLLERS]
    print_listing("vtolpc controllers", rows, as_json)
