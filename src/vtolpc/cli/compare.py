"""``vtolpc compare`` and ``vtolpc controllers``: plain Typer-compatible command functions.

Registered in :mod:`vtolpc.cli` with::

    from vtolpc.cli.compare import compare_command, controllers_command
    app.command("compare", epilog=_EPILOG)(compare_command)
    app.command("controllers", epilog=_EPILOG)(controllers_command)

Exit status as the other commands: 2 on bad input (one ``vtolpc: error:`` line, checked before
anything is simulated), 1 if an output cannot be written. A diverging run is a row of the table
(``status``), not a failure.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

__all__ = ["compare_command", "controllers_command"]

EXIT_BAD_INPUT = 2
EXIT_FAILED = 1


def _fail(message: str, code: int = EXIT_BAD_INPUT):
    typer.echo(f"vtolpc: error: {' '.join(str(message).split())}", err=True)
    raise typer.Exit(code)


def compare_command(
    controller: Annotated[
        Optional[list[str]],
        typer.Option("--controller", "-c", help="Controller name (see `vtolpc controllers`); repeat for several. (default: all)", show_default=False),
    ] = None,
    scenario: Annotated[
        Optional[list[str]],
        typer.Option("--scenario", "-s", help="Scenario name (see `vtolpc scenarios`); repeat for several. (default: paper-case1)", show_default=False),
    ] = None,
    out: Annotated[Path, typer.Option("--out", help="Output directory for table.md, table.csv and <scenario>.png (created if missing).")] = Path("compare"),
    t_final: Annotated[
        Optional[float], typer.Option("--t-final", help="Duration of every run, s. (default: each scenario's)", show_default=False)
    ] = None,
    dt: Annotated[float, typer.Option("--dt", help="Plant integration step, s.")] = 0.005,
    control: Annotated[
        str, typer.Option("--control", help="'continuous' (feedback at every RK stage) or 'digital' (sampled, zero-order hold).")
    ] = "continuous",
    control_rate: Annotated[
        Optional[float],
        typer.Option("--control-rate", help="Controller rate in Hz for --control digital; --dt must divide its period.", show_default=False),
    ] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the overlay figures.")] = True,
    seed: Annotated[int, typer.Option("--seed", help="Seed of a perturbed scenario's disturbances and noise (same for every controller).")] = 0,
):
    """Fly controllers on scenarios and tabulate settling times, overshoot, tilt, thrust, torque, effort and fall.

    Writes DIR/table.md, DIR/table.csv (one row per controller x scenario) and DIR/<scenario>.png (overlays of |x - x*|, attitude error and thrust), and prints the table.
    """
    from rich.console import Console

    from vtolpc.analysis.compare import CONTROLLERS, compare, comparison_table
    from vtolpc.scenarios.library import SCENARIOS, get_scenario
    from vtolpc.sim.simulate import SimulationConfig

    names = list(controller) if controller else list(CONTROLLERS)
    for n in names:
        if n not in CONTROLLERS:
            _fail(f"unknown controller {n!r}; known controllers: {', '.join(CONTROLLERS)}")
    sc_names = list(scenario) if scenario else ["paper-case1"]
    for n in sc_names:
        if n not in SCENARIOS:
            _fail(f"unknown scenario {n!r}; known scenarios: {', '.join(SCENARIOS)}")
    names, sc_names = list(dict.fromkeys(names)), list(dict.fromkeys(sc_names))
    scs = [get_scenario(n) for n in sc_names]
    for sc in scs:
        tf = sc.t_final if t_final is None else t_final
        try:
            SimulationConfig.make(tf, dt, control, control_rate)
        except ValueError as exc:
            msg = str(exc)
            for old, new in (("control='digital'", "--control digital"), ("control_rate", "--control-rate"),
                             ("t_final", "--t-final"), (" dt ", " --dt "), ("control must", "--control must")):
                msg = msg.replace(old, new)
            _fail(f"scenario {sc.name}: {msg}")
    if out.exists() and not out.is_dir():
        _fail(f"--out {str(out)!r} is not a directory.")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _fail(f"--out {str(out)!r} cannot be created: {exc.strerror or exc}.")
    if not os.access(out, os.W_OK | os.X_OK):
        _fail(f"--out {str(out)!r} is not writable.")

    from vtolpc.cache import enable_compilation_cache

    enable_compilation_cache()

    def progress(msg):
        if sys.stderr.isatty():
            typer.echo(f"[compare] {msg}", err=True)

    try:
        result = compare(
            names, scs, t_final=t_final, dt=dt, control=control, control_rate=control_rate, out_dir=out, plots=plots,
            progress=progress, seed=seed,
        )
    except OSError as exc:
        _fail(f"could not write to --out {str(out)!r}: {exc.strerror or exc}", EXIT_FAILED)
    console = Console()
    if not console.is_terminal:
        console = Console(width=max(console.width, 240))
    console.print(comparison_table(result.rows))
    for p in result.files:
        typer.echo(f"wrote {p}")


def controllers_command():
    """List the registered controllers: module compositions (class PC) and baselines, one line each."""
    from rich.console import Console
    from rich.table import Table

    from vtolpc.analysis.compare import CONTROLLERS, controller_kind, controller_summary

    table = Table(title="vtolpc controllers", title_justify="left")
    table.add_column("name", style="bold", no_wrap=True)
    table.add_column("kind", no_wrap=True)
    table.add_column("description", no_wrap=True, overflow="fold")
    rows = [(n, controller_kind(n), controller_summary(n)) for n in CONTROLLERS]
    for row in rows:
        table.add_row(*row)
    console = Console()
    if not console.is_terminal:  # one line per controller in pipes and logs
        need = max(len(a) for a, _, _ in rows) + max(len(b) for _, b, _ in rows) + max(len(c) for _, _, c in rows) + 16
        console = Console(width=max(console.width, need))
    console.print(table)
