"""``vtolpc export``: a registered controller, or a scenario's own, as dependency-free C99 (``DIR/<prefix>.h``, ``.c``).

Bad input (an unknown controller or scenario, a bad scenario file, a prefix that is not a C
identifier, an output directory that cannot be written, a controller with a primitive the
exporter cannot write) ends with one ``vtolpc: error:`` line and exit status 2, before anything is
written; the files are written whole or not at all. The numerical modules are imported inside
the command (the start-up time of ``vtolpc --help``).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Annotated

import typer

from vtolpc.cli.errors import EXIT_FAILED, CLIError, reports_errors

__all__ = ["export"]

_PRECISIONS = ("float64", "float32")
_DEFAULT_RATE = 500.0


def _check_out(out: Path) -> Path:
    """``--out DIR``: an existing directory, or a new one under an existing directory, where a
    file can really be created (tried: permission bits do not tell for root or a read-only mount)."""
    if out.exists() and not out.is_dir():
        raise CLIError(f"--out {str(out)!r} is not a directory; give a directory for the .h and .c files.")
    where = out if out.exists() else next((p for p in out.absolute().parents if p.exists()), Path("/"))
    try:
        with tempfile.TemporaryFile(dir=where):
            pass
    except OSError as exc:
        raise CLIError(
            f"--out {str(out)!r} cannot be written ({str(where)!r}: {exc.strerror or exc}); choose another directory."
        ) from None
    return out


SCENARIO_CONTROLLER = "scenario"
"""The controller name that exports the scenario's own composition (:meth:`Scenario.build_controller`)."""


def _check_prefix(prefix: str) -> None:
    from vtolpc.deploy.c_export import check_prefix

    try:
        check_prefix(prefix)
    except ValueError as exc:
        raise CLIError(f"--{exc}") from None


@reports_errors
def export(
    controller: Annotated[
        str,
        typer.Argument(
            help="Controller name (see `vtolpc controllers`), or 'scenario' for the scenario's own modules and "
            "gains (e.g. crazyflie-hover's, scaled to the Crazyflie, or a tuned scenario file's).",
            show_default=False,
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="Directory for <prefix>.h and <prefix>.c (created if missing).")],
    scenario: Annotated[
        str | None,
        typer.Option(
            "--scenario",
            help="Scenario whose nominal vehicle and target the controller is built for. Default: paper-case1.",
            show_default=False,
        ),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            help="Scenario file (TOML) instead of --scenario; its control_rate is the default period.",
            show_default=False,
        ),
    ] = None,
    precision: Annotated[
        str,
        typer.Option(
            "--precision",
            help="'float64' (double) or 'float32' (float literals and the f functions of <math.h>, for an FPU without double).",
        ),
    ] = "float64",
    prefix: Annotated[
        str | None,
        typer.Option(
            "--prefix",
            help="Prefix of the files and of every C name (a C identifier). Default: vtolpc_<controller>.",
            show_default=False,
        ),
    ] = None,
    control_rate: Annotated[
        float | None,
        typer.Option(
            "--control-rate",
            help="Controller rate in Hz: the default period T_s = 1/rate of the controller-state update. Default: the scenario file's, else 500.",
            show_default=False,
        ),
    ] = None,
):
    """Export a controller as a dependency-free C99 function: DIR/<prefix>.h and DIR/<prefix>.c.

    The feedback (6) with its reference jet is generated from the same traced program as the native engine: a params struct (gains, nominal vehicle, goal; tunable at run time), an input struct (x, v, R, w and the controller state z, whose layout by part the header writes out), an output struct (thrust, torque, z at the next sample, Td, Rr, wr, wr') and int <prefix>_step(params, input, output), which applies a hybrid law's jump map first, and returns non-zero, with zero outputs, on non-finite input. See docs/how-to/export-c.md.
    """
    from vtolpc.analysis.comparison import build_comparison_controller
    from vtolpc.cli.config import resolve_scenario
    from vtolpc.control.registry import CONTROLLERS
    from vtolpc.deploy.c_export import export_c
    from vtolpc.engines import NativeUnsupported

    if controller != SCENARIO_CONTROLLER and controller not in CONTROLLERS:
        raise CLIError(
            f"unknown controller {controller!r}; known controllers: {', '.join(CONTROLLERS)}, "
            f"or {SCENARIO_CONTROLLER!r} (the scenario's own)"
        )
    if scenario is not None and config is not None:
        raise CLIError("give --scenario NAME or --config FILE.toml, not both.")
    if precision not in _PRECISIONS:
        raise CLIError(f"--precision must be 'float64' or 'float32', got {precision!r}.")
    if prefix is not None:
        _check_prefix(prefix)
    if control_rate is not None and not (math.isfinite(control_rate) and control_rate > 0):
        raise CLIError(f"--control-rate must be a finite rate in Hz > 0, got {control_rate:g}.")
    try:
        sc = resolve_scenario(str(config) if config is not None else (scenario or "paper-case1"))
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    own_rate = sc.timing.control_rate if config is not None else None
    rate = control_rate or own_rate or _DEFAULT_RATE
    own = controller == SCENARIO_CONTROLLER
    if prefix is None:
        prefix = "vtolpc_" + (sc.name if own else controller).replace("-", "_")
        _check_prefix(prefix)
    _check_out(out)
    ctl = sc.build_controller() if own else build_comparison_controller(controller, sc)
    try:
        exported = export_c(ctl, name=controller, precision=precision, prefix=prefix, period=1.0 / rate)
    except NativeUnsupported as exc:
        raise CLIError(f"controller {controller!r} cannot be exported to C: {exc}") from None
    try:
        paths = exported.write(out)
    except OSError as exc:
        raise CLIError(f"could not write to --out {str(out)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
    typer.echo(
        f"{controller} on {sc.name}: {exported.n_statements} scalar statements, {precision}, "
        f"{sum(f.size for f in exported.params)} parameters, period {1.0 / rate:g} s"
    )
    for p in paths:
        typer.echo(f"wrote {p}")
