"""``vtolpc verify`` (:func:`verify_command`): the options as a library plan, run, printed.

:func:`verify_command` parses the options into library values (the scenario, its sampling and the
settings); :func:`prepare` makes :func:`vtolpc.verify.plan.plan_verify`'s plan of them, every input
checked there; both raise :class:`~vtolpc.cli.errors.CLIError` naming the option (exit 2, before
anything is simulated); :func:`execute` runs it (:func:`vtolpc.verify.run.run_verify`) with a
Rich progress bar on stderr (shown only on a terminal) and returns the summary. NumPy and the
numerical modules are imported inside the functions (the start-up time of ``vtolpc --help``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any

import typer

from vtolpc.cli import checks, options
from vtolpc.cli.errors import EXIT_FAILED, CLIError, reports_errors, spec_error
from vtolpc.cli.output import progress_bar

__all__ = ["VerifyCommand", "prepare", "execute", "summary_text", "verify_command"]


@dataclasses.dataclass
class VerifyCommand:
    """What ``vtolpc verify`` runs: the library's plan (:class:`vtolpc.verify.plan.VerifyPlan`) and
    where and how: the folder, resume/overwrite, the backend and whether to draw the figures."""

    plan: Any
    out: Path
    resume: bool
    overwrite: bool = False
    backend: object = None
    plots: bool = True


def prepare(
    sc,
    sampling,
    config,
    *,
    controllers: list | None,
    initial: Path | None,
    out: Path,
    resume: bool,
    overwrite: bool,
    backend: object,
    plots: bool,
) -> VerifyCommand:
    """The scenario, its :class:`~vtolpc.verify.plan.Sampling` and
    :class:`~vtolpc.verify.config.VerifyConfig` as the library's plan
    (:func:`vtolpc.verify.plan.plan_verify`) and the folder checked; a bad value is refused with
    the option that sets it (:func:`~vtolpc.cli.errors.spec_error`), before anything is simulated."""
    from vtolpc.control.registry import UnknownController
    from vtolpc.validation import SpecError
    from vtolpc.verify.plan import plan_verify
    from vtolpc.verify.store import check_destination

    try:
        plan = plan_verify(sc, sampling, controllers=controllers, config=config, initial=initial)
    except SpecError as exc:
        raise spec_error(exc) from None
    except UnknownController as exc:
        raise CLIError(f"{exc} (or 'scenario', the scenario's own controller); see `vtolpc controllers`.") from None
    except ValueError as exc:  # an unreadable --initial file
        raise CLIError(f"--initial: {exc}" if initial is not None else str(exc)) from None
    try:
        check_destination(out, resume=bool(resume), overwrite=bool(overwrite))  # busy, another run's results
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    return VerifyCommand(plan, out, bool(resume), bool(overwrite), backend, bool(plots))


def _backend(threads, workers, scheduler):
    """Threads of this process (default), a local Dask cluster (--workers) or a remote one (--scheduler)."""
    from vtolpc.verify.backends import DaskBackend, ThreadBackend, dask_available

    if threads is not None and (workers is not None or scheduler is not None):
        raise CLIError("--threads runs chunks in this process; it cannot be combined with --workers or --scheduler.")
    if workers is None and scheduler is None:
        if threads is None:
            return None
        try:
            return ThreadBackend(int(threads))
        except ValueError as exc:
            raise CLIError(f"--threads: {exc}") from None
    if not dask_available():
        raise CLIError("--workers/--scheduler need dask.distributed: pip install 'vtolpc[dask]'.")
    try:
        return DaskBackend(scheduler=scheduler, workers=workers)
    except ValueError as exc:  # the backend validates; name the options
        raise CLIError(f"--workers/--scheduler: {exc}") from None


def execute(command: VerifyCommand, *, max_chunks: int | None = None, quiet: bool = False) -> dict | None:
    """Run the plan with a progress bar on stderr (not with ``quiet``), then (``plots``, the run
    finished) write the report's figures; the summary, or None if chunks remain."""
    import numpy as np

    from vtolpc.plots.verify import write_verify_report
    from vtolpc.verify.run import run_verify

    plan = command.plan
    with progress_bar("verify", len(plan.initial) * len(plan.controllers), quiet=quiet) as bar:
        result = run_verify(
            plan,
            command.out,
            resume=command.resume,
            overwrite=command.overwrite,
            max_chunks=max_chunks,
            progress=bar.update,
            backend=command.backend,
        )
    if result is not None and command.plots:
        first = next(iter(plan.controllers.values()))
        write_verify_report(command.out, target_attitude=np.asarray(first.target.attitude))
    return None if result is None else result.summary


def summary_text(summary: dict, out: Path) -> str:
    lo, hi = summary["ci95"]
    q = summary["settle_time_quantiles"]
    fmt = lambda v: "-" if v is None else f"{v:.3g} s"  # noqa: E731
    lines = [
        f"converged {summary['converged']}/{summary['samples']} = {summary['fraction_converged']:.4f} "
        f"(95% Wilson CI [{lo:.4f}, {hi:.4f}]); diverged {summary['diverged']}",
        f"settling time p50 {fmt(q['p50'])}, p90 {fmt(q['p90'])}, p99 {fmt(q['p99'])}, max {fmt(q['max'])}",
    ]
    failing = summary["failing_indices"]
    if failing:
        shown = ", ".join(map(str, failing[:20])) + (" ..." if len(failing) > 20 else "")
        lines.append(f"not converged: samples {shown}")
        counts = {r: c for r, c in summary.get("reasons", {}).items() if c and r != "converged"}
        lines.append("why: " + ", ".join(f"{r} {c}" for r, c in counts.items()) + " (the reason column of samples.csv)")
    if summary.get("suggested_t_final"):
        lines.append(
            f"every failure was still settling at the end: try --t-final {summary['suggested_t_final']:g} "
            f"(>= --t-final + --t-hold = {summary['settings']['t_final'] + summary['settings']['t_hold']:g} s)"
        )
    if "comparison" in summary:
        lines.append(
            f"(the first controller, {summary['settings']['controller']}; all side by side in {out / 'comparison.md'})"
        )
    if summary.get("engine_used"):
        note = f" ({summary['engine_note']})" if summary.get("engine_note") else ""
        lines.append(f"engine: {summary['engine_used']}{note}")
    lines.append(f"wrote {out / 'summary.json'} and {out / 'samples.csv'}")
    return "\n".join(lines)


def comparison_table(summary: dict):
    """A Rich table of the controllers side by side (``None`` for a single-controller run)."""
    if "comparison" not in summary:
        return None
    from rich.table import Table

    from vtolpc.verify.report import COMPARISON_COLUMNS, comparison_cells

    table = Table(title="verify: same samples, controllers side by side")
    for _, head in COMPARISON_COLUMNS:
        table.add_column(head, justify="left" if head == "controller" else "right")
    for row in summary["comparison"]["rows"]:
        table.add_row(*comparison_cells(row))
    return table


@reports_errors
def verify_command(
    scenario: options.scenario_argument(
        "; its plant, mass error and perturbations (wind, sensor noise, mixer) are flown"
    ) = "paper-case2",
    samples: Annotated[
        int, typer.Option("--samples", help="Number of initial conditions (the first 4 are the special attitudes).")
    ] = 1000,
    t_final: options.t_final("the scenario's") = None,
    seed: options.seed(
        "the sampling (jax.random, or the Sobol scrambling); for a perturbed scenario sample i also uses seed + i for its disturbances and noise"
    ) = 0,
    out: options.out("Output directory: summary.json, samples.csv, chunks/.") = Path("verify"),
    resume: Annotated[
        bool, typer.Option("--resume", help="Keep the chunks already in --out (same settings) and run the rest.")
    ] = False,
    overwrite: Annotated[
        bool,
        typer.Option(
            "--overwrite",
            help="Replace the run already in --out (its manifest, chunks and report are removed first). Without it (or --resume) a folder holding a run's results is refused.",
        ),
    ] = False,
    chunk: Annotated[
        int, typer.Option("--chunk", help="Samples simulated at once (bounds memory; one compiled shape).")
    ] = 256,
    control: options.control() = "digital",
    control_rate: options.control_rate("1000") = None,
    dt: options.Dt = 1e-3,
    initial: options.initial("fly these instead of sampling (the sampling options are then ignored)") = None,
    radius: Annotated[
        float, typer.Option("--radius", help="Positions uniform in the ball of this radius (m) about --center.")
    ] = 1.0,
    center: Annotated[
        str, typer.Option("--center", help="Ball centre: 'initial' (the scenario's x0) or 'target' (x*).")
    ] = "initial",
    max_speed: Annotated[
        float, typer.Option("--max-speed", help="Velocities uniform in the ball of this radius, m/s.")
    ] = 0.0,
    max_rate: Annotated[
        float, typer.Option("--max-rate", help="Angular velocities uniform in the ball of this radius, rad/s.")
    ] = 0.0,
    sobol: Annotated[
        bool, typer.Option("--sobol", help="Scrambled Sobol points instead of pseudo-random ones.")
    ] = False,
    eps_x: Annotated[float, typer.Option("--eps-x", help="Convergence tolerance on |x - x*|, m.")] = 0.05,
    eps_deg: Annotated[
        float, typer.Option("--eps-deg", help="Convergence tolerance on the attitude error to R*, deg.")
    ] = 2.0,
    t_hold: Annotated[
        float, typer.Option("--t-hold", help="Both tolerances must hold for the last T_HOLD seconds.")
    ] = 5.0,
    controller: options.controllers(" or 'scenario' (the scenario's own)", "the scenario's own") = None,
    attitude: Annotated[
        str,
        typer.Option(
            "--attitude",
            help="Attitude test of convergence: 'full' (within --eps-deg of R*) or 'tilt' (thrust axis within --eps-deg of R* e3, any heading; for heading-hold laws).",
        ),
    ] = "full",
    precision: Annotated[
        str,
        typer.Option(
            "--precision",
            help="'float64', or 'float32' for throughput (its verdicts agree with float64; a test checks).",
        ),
    ] = "float64",
    engine: options.Engine = "auto",
    threads: Annotated[
        int | None,
        typer.Option(
            "--threads",
            help="Chunks simulated side by side in threads of this process. Default: the usable CPU cores.",
            show_default=False,
        ),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            help="Run the chunks on a local Dask cluster of this many worker processes (needs vtolpc[dask]).",
            show_default=False,
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Run the chunks on the Dask cluster at this address, e.g. tcp://host:8786 (needs vtolpc[dask] there too).",
            show_default=False,
        ),
    ] = None,
    plots: options.plots(
        "the report's figures (settling time vs initial attitude error, fall vs initial tilt, settling-time histogram)"
    ) = True,
    quiet: options.Quiet = False,
    max_chunks: Annotated[
        int | None, typer.Option("--max-chunks", hidden=True, min=0, help="Stop after this many chunks (tests).")
    ] = None,
):
    """Verify almost-global stability by batched Monte Carlo.

    Flies --samples initial conditions (attitudes uniform on SO(3) plus the identity, upside-down and pi rotations about e2 and e3; positions uniform in a ball) in vmapped chunks, keeping per-sample summaries only, and writes summary.json (fraction converged with a Wilson 95% interval, settling-time quantiles, worst cases with their initial conditions) and samples.csv (one row per sample, re-runnable with --initial), and three figures. Several --controller options fly the same samples through each (DIR/<name>/ per controller, comparison.md/.csv side by side with paired McNemar counts). Chunks are written as they finish; --resume continues an interrupted run and gives the same report, --overwrite replaces a finished one (without either, a folder holding results is refused); --workers N / --scheduler ADDRESS run the chunks on a Dask cluster with the same results. Exits 2 on bad input (checked before simulating).
    """
    from rich.console import Console

    from vtolpc.cache import enable_compilation_cache
    from vtolpc.engines.policy import fallback_lines
    from vtolpc.sim.recorders import Tolerance
    from vtolpc.sim.spec import Timing
    from vtolpc.validation import SpecError
    from vtolpc.verify.config import VerifyConfig
    from vtolpc.verify.plan import Sampling

    sc = checks.scenario(scenario)
    backend = _backend(threads, workers, scheduler)
    if control == "digital" and control_rate is None:
        control_rate = 1000.0
    try:
        timing = Timing(sc.t_final if t_final is None else t_final, dt, control, control_rate)  # type: ignore[arg-type]
        config = VerifyConfig(timing, Tolerance(eps_x, eps_deg, attitude), t_hold, chunk, precision, engine)
        sampling = Sampling(samples, center, radius, max_speed, max_rate, seed, bool(sobol))
    except SpecError as exc:
        raise spec_error(exc) from None
    command = prepare(
        sc,
        sampling,
        config,
        controllers=controller,
        initial=initial,
        out=out,
        resume=resume,
        overwrite=overwrite,
        backend=backend,
        plots=plots,
    )
    enable_compilation_cache()
    try:
        summary = execute(command, max_chunks=max_chunks, quiet=quiet)
    except ValueError as exc:  # e.g. --resume onto a run with other settings
        raise CLIError(str(exc)) from None
    except OSError as exc:
        raise CLIError(f"cannot write to --out {str(out)!r}: {exc.strerror or exc}.", EXIT_FAILED) from None
    if summary is None:
        typer.echo(f"stopped after --max-chunks {max_chunks}; continue with --resume --out {out}", err=True)
        return
    for line in fallback_lines([summary]):
        typer.echo(line, err=True)
    table = comparison_table(summary)
    if table is not None:
        Console(width=200).print(table)
    typer.echo(summary_text(summary, out))
