"""The work behind ``vtolpc verify`` (the command function itself is in :mod:`vtolpc.cli`).

:func:`prepare` checks every input and raises ``ValueError`` with a one-line message naming the
CLI option (exit 2, before anything is simulated); :func:`execute` runs the verification with a
Rich progress bar on stderr (shown only on a terminal) and returns the summary.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Optional

import numpy as np

__all__ = ["VerifyPlan", "prepare", "execute", "summary_text"]


@dataclasses.dataclass
class VerifyPlan:
    controller: object
    plant: object
    ic: object
    vcfg: object
    describe: dict
    out: Path
    resume: bool
    overwrite: bool = False
    backend: object = None
    plots: bool = True
    perturbations: Optional[dict] = None
    seed: int = 0


def prepare(
    scenario: str,
    *,
    samples: int,
    t_final: Optional[float],
    dt: float,
    control: str,
    control_rate: Optional[float],
    seed: int,
    out: Path,
    resume: bool,
    chunk: int,
    initial: Optional[Path],
    radius: float,
    max_speed: float,
    max_rate: float,
    center: str,
    sobol: bool,
    eps_x: float,
    eps_deg: float,
    t_hold: float,
    controllers: Optional[list] = None,
    precision: str = "float64",
    threads: Optional[int] = None,
    workers: Optional[int] = None,
    scheduler: Optional[str] = None,
    plots: bool = True,
    attitude: str = "full",
    engine: str = "auto",
    overwrite: bool = False,
) -> VerifyPlan:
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
        raise ValueError(f"--engine must be 'auto' (native where it can run, else XLA), 'native' or 'xla', got {engine!r}.")
    if attitude not in ("full", "tilt"):
        raise ValueError(f"--attitude must be 'full' (the attitude R*) or 'tilt' (the thrust axis R* e3, any heading), got {attitude!r}.")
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
        ("--radius", radius, False), ("--max-speed", max_speed, False), ("--max-rate", max_rate, False),
        ("--eps-x", eps_x, True), ("--eps-deg", eps_deg, True), ("--t-hold", t_hold, True), ("--dt", dt, True),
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
        t_final=float(t_final), dt=float(dt), control=control,
        control_rate=None if control_rate is None else float(control_rate),
        eps_x=float(eps_x), eps_R_deg=float(eps_deg), t_hold=float(t_hold), chunk=int(chunk),
        precision=precision, attitude=attitude, engine=engine,
    )
    try:
        vcfg.simulation()
    except ValueError as exc:
        msg = str(exc)
        for a, b in (("control_rate", "--control-rate"), ("t_final", "--t-final"), ("dt =", "--dt =")):
            msg = msg.replace(a, b)
        raise ValueError(msg) from None
    check_destination(out, resume=bool(resume), overwrite=bool(overwrite))  # busy, another run's results, nothing to resume
    centre = np.asarray(sc.initial.x if center == "initial" else sc.target.position, float)
    if initial is not None:
        ic = read_initial_csv(initial)
        sampling = {"initial_file": str(initial)}
    else:
        ic = sample_initial_conditions(
            int(samples), centre, radius=float(radius), max_speed=float(max_speed), max_rate=float(max_rate),
            seed=int(seed), sobol=bool(sobol),
        )
        sampling = {
            "seed": int(seed), "sobol": bool(sobol), "center": center, "center_point": centre.tolist(),
            "radius": float(radius), "max_speed": float(max_speed), "max_rate": float(max_rate),
        }
    describe = {"scenario": sc.name, "sampling": sampling}
    perturbations = None
    if sc.perturbed:
        perturbations = {"disturbance": sc.disturbance, "measurement": sc.measurement, "actuator": sc.actuator}
    return VerifyPlan(
        ctls, sc.vehicle, ic, vcfg, describe, out, bool(resume), bool(overwrite), backend, bool(plots), perturbations, int(seed)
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
    from vtolpc.analysis.compare import UnknownController, build_comparison_controller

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
            raise ValueError(f"{exc} (or 'scenario', the scenario's own controller); see `vtolpc controllers`.") from None
    return out


def execute(plan: VerifyPlan, *, max_chunks: Optional[int] = None) -> Optional[dict]:
    """Run the plan with a progress bar on stderr, then (``plan.plots``, the run finished) write
    the report's figures; the summary, or None if chunks remain."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from vtolpc.plots.verify import write_verify_report
    from vtolpc.verify.run import run_verify

    console = Console(stderr=True)
    with Progress(
        TextColumn("verify"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
        console=console, disable=not console.is_terminal, transient=False,
    ) as bar:
        task = bar.add_task("samples", total=len(plan.ic))

        def progress(done, total):
            bar.update(task, completed=done)

        summary = run_verify(
            plan.controller, plan.plant, plan.ic, plan.vcfg, plan.out,
            resume=plan.resume, overwrite=plan.overwrite, max_chunks=max_chunks, describe=plan.describe,
            progress=progress, backend=plan.backend, perturbations=plan.perturbations, seed=plan.seed,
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
    if "comparison" in summary:
        lines.append(f"(the first controller, {summary['settings']['controller']}; all side by side in {out / 'comparison.md'})")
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
