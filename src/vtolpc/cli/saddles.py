"""``vtolpc saddles``: the near-saddle Monte Carlo, smooth and hybrid attitude laws side by side.

Exit status as the other commands (:mod:`vtolpc.cli.errors`): 2 on bad input (checked before
anything is simulated), 1 if an output cannot be written. The numerical modules are imported
inside the function (the start-up time of ``vtolpc --help``).
"""

from pathlib import Path
from typing import Annotated

import typer

from vtolpc.cli import checks, options
from vtolpc.cli.errors import EXIT_FAILED, CLIError, reports_errors

__all__ = ["saddles_command"]

_DEFAULT_CONTROLLERS = ("paper", "synergistic-ac", "hysteretic-ac")


@reports_errors
def saddles_command(
    scenario: options.scenario_argument(
        " whose target, vehicle and sensor noise are used; default paper-case1-disturbed"
    ) = None,
    controller: options.controllers("", ", ".join(_DEFAULT_CONTROLLERS)) = None,
    samples: Annotated[int, typer.Option("--samples", help="Vehicles per saddle (> 0).")] = 100,
    radius_deg: Annotated[
        float, typer.Option("--radius-deg", help="Radius of the neighbourhood of each saddle, degrees (> 0).")
    ] = 1.0,
    t_escape: Annotated[float, typer.Option("--t-escape", help="Time allowed to leave, s (> 0).")] = 2.0,
    leave_deg: Annotated[
        float, typer.Option("--leave-deg", help="Left: an attitude error below 180 minus this, degrees (> 0).")
    ] = 10.0,
    noise: Annotated[bool, typer.Option("--noise/--no-noise", help="Fly with the scenario's sensor noise.")] = True,
    seed: options.seed("the attitudes and the noise", "0") = None,
    engine: options.Engine = "auto",
    out: options.out("Output directory for saddles.md and saddles.csv (created if missing).") = Path("saddles"),
):
    """Start vehicles within --radius-deg of each half-turn equilibrium of eq. (13) and count those that leave in --t-escape.

    At rest at the set point, with attitudes R* R_i exp(phi) (R_i the rotation by pi about e_i, |phi| <= --radius-deg), under the scenario's sensor noise: a sample has left when its attitude error is below 180 - --leave-deg degrees at --t-escape. Writes DIR/saddles.md and DIR/saddles.csv (one row per saddle and controller, with the hybrid laws' mean number of switches).
    """
    from vtolpc.analysis.comparison import build_comparison_controller
    from vtolpc.cache import enable_compilation_cache
    from vtolpc.control.registry import CONTROLLERS
    from vtolpc.validation import check_seed
    from vtolpc.verify.saddles import saddle_escape, saddle_table

    sc = checks.scenario(scenario or "paper-case1-disturbed")
    names = list(dict.fromkeys(controller or _DEFAULT_CONTROLLERS))
    for name in names:
        if name not in CONTROLLERS:
            raise CLIError(f"unknown controller {name!r}; known controllers: {', '.join(CONTROLLERS)}")
    if samples < 1:
        raise CLIError(f"--samples must be a positive integer, got {samples}.")
    for option, value in (("--radius-deg", radius_deg), ("--t-escape", t_escape), ("--leave-deg", leave_deg)):
        if not value > 0 or value != value or value == float("inf"):
            raise CLIError(f"{option} must be a finite number > 0, got {value:g}.")
    if radius_deg >= 180.0 - leave_deg:
        raise CLIError(
            f"--radius-deg {radius_deg:g} must be below 180 - --leave-deg = {180.0 - leave_deg:g}, "
            "or a sample would count as left at the start."
        )
    try:
        seed = check_seed(0 if seed is None else seed, "--seed")
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    checks.engine_choice(engine)
    if abs(t_escape * 1000.0 - round(t_escape * 1000.0)) > 1e-9 * max(1.0, t_escape * 1000.0):
        raise CLIError(f"--t-escape must be a whole number of 1 ms steps, got {t_escape:g} s.")
    checks.check_out_dir(out, "--out")
    ctls = {name: build_comparison_controller(name, sc) for name in names}

    enable_compilation_cache()
    rows = saddle_escape(
        ctls,
        sc.vehicle,
        sc.perturbations.measurement if noise else None,
        samples=samples,
        radius_deg=radius_deg,
        t_escape=t_escape,
        leave_deg=leave_deg,
        seed=seed,
        engine=engine,
    )
    table = saddle_table(rows)
    columns = ("saddle", "controller", "samples", "left", "fraction_left", "median_error_deg", "mean_switches")
    csv = "\n".join([",".join(columns)] + [",".join(str(r.get(c, "")) for c in columns) for r in rows]) + "\n"
    try:
        (out / "saddles.md").write_text(table)
        (out / "saddles.csv").write_text(csv)
    except OSError as exc:
        raise CLIError(f"could not write to --out {str(out)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
    typer.echo(table, nl=False)
    typer.echo(f"wrote {out / 'saddles.md'} and {out / 'saddles.csv'}")
