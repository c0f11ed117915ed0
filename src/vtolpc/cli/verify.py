"""``vtolpc verify`` (:func:`verify_command`) and the work behind it.

:func:`prepare` checks every input and raises ``ValueError`` with a one-line message naming the
CLI option (exit 2, before anything is simulated); :func:`execute` runs the verification with a
Rich progress bar on stderr (shown only on a terminal) and returns the summary. NumPy and the
numerical modules are imported inside the functions (the start-up time of ``vtolpc --help``).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from vtolpc.cli import options
from vtolpc.cli.errors import EXIT_FAILED, CLIError, option_names, reports_errors
from vtolpc.cli.output import progress_bar

__all__ = ["VerifyPlan", "prepare", "execute", "summary_text", "verify_command"]


@dataclasses.dataclass
class VerifyPlan:
    controller: dict
    plant: Any
    ic: Any
    vcfg: Any
    describe: dict
    out: Path
    resume: bool
    overwrite: bool = False
    backend: object = None
    plots: bool = True
    perturbations: dict | None = None
    seed: int = 0


def prepare(
    scenario: str,
    *,
    samples: int,
    t_final: float | None,
    dt: float,
    control: str,
    control_rate: float | None,
    seed: int,
    out: Path,
    resume: bool,
    chunk: int,
    initial: Path | None,
    radius: float,
    max_speed: float,
    max_rate: float,
    center: str,
    sobol: bool,
    eps_x: float,
    eps_deg: float,
    t_hold: float,
    controllers: list | None = None,
    precision: str = "float64",
    threads: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    plots: bool = True,
    attitude: str = "full",
    engine: str = "auto",
    overwrite: bool = False,
) -> VerifyPlan:
    import numpy as np

    from vtolpc.scenarios.library import UnknownScenario, get_scenario
    from vtolpc.verify.run import VerifyConfig, read_initial_csv, sample_initial_conditions
    from vtolpc.verify.store import check_destination

    try:
        sc = get_scenario(scenario)
    except UnknownScenario as exc:
        raise ValueError(str(exc)) from None
    if precision not in ("float64", "float32"):
        raise ValueError(f"--precision must be 'float64' or 'float32', got {precision!r}.")
    if engine not in ("auto", "native", "xla"):
        raise ValueError(
            f"--engine must be 'auto' (native where it can run, else XLA), 'native' or 'xla', got {engine!r}."
        )
    if attitude not in ("full", "tilt"):
        raise ValueError(
            f"--attitude must be 'full' (the attitude R*) or 'tilt' (the thrust axis R* e3, any heading), got {attitude!r}."
        )
    backend = _backend(threads, workers, scheduler)
    ctls = _controllers(controllers, sc)
    if control not in ("digital", "continuous"):
        raise ValueError(f"--control must be 'digital' or 'continuous', got {control!r}.")
    if control == "continuous" and control_rate is not None:
        raise ValueError("--control-rate applies to --control digital only.")
    if control == "digital" and control_rate is None:
        control_rate = 1000.0
    if center not in ("initial", "target"):
        raise ValueError(f"--center must be 'initial' (the scenario's x0) or 'target' (x*), got {center!r}.")
    for name, val, strict in (
        ("--radius", radius, False),
        ("--max-speed", max_speed, False),
        ("--max-rate", max_rate, False),
        ("--eps-x", eps_x, True),
        ("--eps-deg", eps_deg, True),
        ("--t-hold", t_hold, True),
        ("--dt", dt, True),
    ):
        if not math.isfinite(val) or val < 0 or (strict and val == 0):
            raise ValueError(f"{name} must be a finite number {'>' if strict else '>='} 0, got {val:g}.")
    if eps_deg >= 180:
        raise ValueError(f"--eps-deg must be < 180, got {eps_deg:g}.")
    if samples < 1:
        raise ValueError(f"--samples must be >= 1, got {samples}.")
    if chunk < 1:
        raise ValueError(f"--chunk must be >= 1, got {chunk}.")
    if not 0 <= seed < 2**32:
        raise ValueError(f"--seed must be an integer in [0, 2**32), got {seed}.")
    t_final = sc.t_final if t_final is None else t_final
    if not (math.isfinite(t_final) and t_final > 0):
        raise ValueError(f"--t-final must be a finite number of seconds > 0, got {t_final:g}.")
    if t_hold > t_final:
        raise ValueError(f"--t-hold {t_hold:g} s must not exceed --t-final {t_final:g} s.")
    vcfg = VerifyConfig(
        t_final=float(t_final),
        dt=float(dt),
        control=control,
        control_rate=None if control_rate is None else float(control_rate),
        eps_x=float(eps_x),
        eps_R_deg=float(eps_deg),
        t_hold=float(t_hold),
        chunk=int(chunk),
        precision=precision,
        attitude=attitude,
        engine=engine,
    )
    try:
        vcfg.simulation()
    except ValueError as exc:
        raise ValueError(option_names(str(exc))) from None
    check_destination(
        out, resume=bool(resume), overwrite=bool(overwrite)
    )  # busy, another run's results, nothing to resume
    centre = np.asarray(sc.initial.x if center == "initial" else sc.target.position, float)
    if initial is not None:
        ic = read_initial_csv(initial)
        sampling = {"initial_file": str(initial)}
    else:
        ic = sample_initial_conditions(
            int(samples),
            centre,
            radius=float(radius),
            max_speed=float(max_speed),
            max_rate=float(max_rate),
            seed=int(seed),
            sobol=bool(sobol),
        )
        sampling = {
            "seed": int(seed),
            "sobol": bool(sobol),
            "center": center,
            "center_point": centre.tolist(),
            "radius": float(radius),
            "max_speed": float(max_speed),
            "max_rate": float(max_rate),
        }
    describe = {"scenario": sc.name, "sampling": sampling}
    perturbations = None
    if sc.perturbed:
        perturbations = {"disturbance": sc.disturbance, "measurement": sc.measurement, "actuator": sc.actuator}
    return VerifyPlan(
        ctls,
        sc.vehicle,
        ic,
        vcfg,
        describe,
        out,
        bool(resume),
        bool(overwrite),
        backend,
        bool(plots),
        perturbations,
        int(seed),
    )


def _backend(threads, workers, scheduler):
    """Threads of this process (default), a local Dask cluster (--workers) or a remote one (--scheduler)."""
    from vtolpc.verify.backends import DaskBackend, ThreadBackend, dask_available

    if threads is not None and (workers is not None or scheduler is not None):
        raise ValueError("--threads runs chunks in this process; it cannot be combined with --workers or --scheduler.")
    if workers is None and scheduler is None:
        if threads is None:
            return None
        try:
            return ThreadBackend(int(threads))
        except ValueError as exc:
            raise ValueError(f"--threads: {exc}") from None
    if not dask_available():
        raise ValueError("--workers/--scheduler need dask.distributed: pip install 'vtolpc[dask]'.")
    try:
        return DaskBackend(scheduler=scheduler, workers=workers)
    except ValueError as exc:  # the backend validates; name the options
        raise ValueError(f"--workers/--scheduler: {exc}") from None


def _controllers(names, sc) -> dict:
    """``{name: controller}`` for --controller NAME ... (the registry of `vtolpc controllers`);
    without any, the scenario's own controller, named ``scenario``."""
    from vtolpc.analysis.comparison import build_comparison_controller
    from vtolpc.control.registry import UnknownController

    if not names:
        return {"scenario": sc.build_controller()}
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"--controller {dup[0]!r} is given twice; name each controller once.")
    out = {}
    for name in names:
        if name == "scenario":
            out[name] = sc.build_controller()
            continue
        try:
            out[name] = build_comparison_controller(name, sc)
        except UnknownController as exc:
            raise ValueError(
                f"{exc} (or 'scenario', the scenario's own controller); see `vtolpc controllers`."
            ) from None
    return out


def execute(plan: VerifyPlan, *, max_chunks: int | None = None, quiet: bool = False) -> dict | None:
    """Run the plan with a progress bar on stderr (not with ``quiet``), then (``plan.plots``, the
    run finished) write the report's figures; the summary, or None if chunks remain."""
    import numpy as np

    from vtolpc.plots.verify import write_verify_report
    from vtolpc.verify.run import run_verify

    with progress_bar("verify", len(plan.ic) * len(plan.controller), quiet=quiet) as bar:
        summary = run_verify(
            plan.controller,
            plan.plant,
            plan.ic,
            plan.vcfg,
            plan.out,
            resume=plan.resume,
            overwrite=plan.overwrite,
            max_chunks=max_chunks,
            describe=plan.describe,
            progress=bar.update,
            backend=plan.backend,
            perturbations=plan.perturbations,
            seed=plan.seed,
        )
    if summary is not None and plan.plots:
        first = next(iter(plan.controller.values()))
        write_verify_report(plan.out, target_attitude=np.asarray(first.target.attitude))
    return summary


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

    from vtolpc.verify.run import _COMPARISON_COLUMNS, comparison_cells

    table = Table(title="verify: same samples, controllers side by side")
    for _, head in _COMPARISON_COLUMNS:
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

    try:
        plan = prepare(
            scenario,
            samples=samples,
            t_final=t_final,
            dt=dt,
            control=control,
            control_rate=control_rate,
            seed=seed,
            out=out,
            resume=resume,
            chunk=chunk,
            initial=initial,
            radius=radius,
            max_speed=max_speed,
            max_rate=max_rate,
            center=center,
            sobol=sobol,
            eps_x=eps_x,
            eps_deg=eps_deg,
            t_hold=t_hold,
            controllers=controller,
            precision=precision,
            threads=threads,
            workers=workers,
            scheduler=scheduler,
            plots=plots,
            attitude=attitude,
            engine=engine,
            overwrite=overwrite,
        )
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    enable_compilation_cache()
    try:
        summary = execute(plan, max_chunks=max_chunks, quiet=quiet)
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
