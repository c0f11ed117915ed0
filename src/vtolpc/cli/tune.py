"""``vtolpc tune``: gain design by gradient through the simulator, inside the paper's class conditions.

Exit status as the other commands (:mod:`vtolpc.cli.errors`): 2 on bad input (checked before
anything is simulated), 1 when an output cannot be written or when the tuned gains do not meet a
limit (the outputs are written and the best margin found is reported). The numerical modules are
imported inside the function (the start-up time of ``vtolpc --help``).
"""

from pathlib import Path
from typing import Annotated

import typer

from vtolpc.cli import checks, options
from vtolpc.cli.errors import EXIT_FAILED, CLIError, reports_errors, spec_error
from vtolpc.cli.output import print_table, progress_bar

__all__ = ["tune_command"]

_OPTIONS = {
    "objective": "--objective",
    "steps": "--steps",
    "batch": "--batch",
    "learning_rate": "--lr",
    "t_final": "--t-final",
    "dt": "--dt",
    "control": "--control",
    "control_rate": "--dt",
    "cvar": "--cvar",
    "seed": "--seed",
    "max_thrust": "--max-thrust",
    "max_torque": "--max-torque",
    "max_tilt_deg": "--max-tilt",
    "samples": "--samples",
    "eval_samples": "--eval-samples",
    "pool_samples": "--pool-samples",
    "pool_timing": "--pool-horizon",
    "pool_slots": "--pool-slots",
    "scenario": "SCENARIO",
    "controller": "--controller",
}
"""A library field -> this command's option (:func:`~vtolpc.cli.errors.spec_error`)."""

_EVAL_OPTIONS = {"t_final": "SCENARIO's horizon", "dt": "--eval-dt", "control_rate": "--eval-rate"}
"""The comparison's (``VerifyConfig`` timing) fields as this command's options."""


def _margin_text(margins: dict) -> str:
    units = {"thrust": "N", "torque": "N m", "tilt": "deg"}
    return ", ".join(f"{k} {v:+.3g} {units[k]}" for k, v in margins.items())


@reports_errors
def tune_command(
    scenario: options.scenario_argument(" to tune on; its plant, x0 and x*", optional=False) = None,
    controller: Annotated[
        str,
        typer.Option(
            "--controller", "-c", help="Controller to tune (see `vtolpc controllers`); its gains are the start."
        ),
    ] = "paper",
    objective: Annotated[
        str,
        typer.Option(
            "--objective", help="settle (ITAE, int t|x - x*| dt: the settling-time surrogate), ise or effort."
        ),
    ] = "settle",
    samples: Annotated[
        int, typer.Option("--samples", help="Training initial conditions, drawn as `vtolpc verify` draws them.")
    ] = 256,
    steps: Annotated[int, typer.Option("--steps", help="Adam steps (the gradient budget, > 0).")] = 200,
    batch: Annotated[
        int, typer.Option("--batch", help="Training samples per Adam step (a minibatch drawn afresh each step).")
    ] = 16,
    lr: Annotated[float, typer.Option("--lr", help="Adam's peak learning rate (cosine decay to a tenth).")] = 0.05,
    seed: options.seed("the training samples and minibatches (the fresh evaluation samples use SEED + 1)") = 0,
    t_final: Annotated[float, typer.Option("--t-final", help="Training horizon, s.")] = 15.0,
    dt: Annotated[
        float, typer.Option("--dt", help="Training step, s (RKMK4; the control period under digital control).")
    ] = 0.01,
    control: Annotated[
        str, typer.Option("--control", help="Training loop: 'digital' (feedback held over each step) or 'continuous'.")
    ] = "digital",
    cvar: Annotated[
        float,
        typer.Option("--cvar", help="0: minimise the mean over the samples; Q in (0, 1): the mean of the worst 1 - Q."),
    ] = 0.0,
    max_thrust: Annotated[
        float | None,
        typer.Option(
            "--max-thrust",
            help="Peak thrust limit, N: a cap of eq. (9)'s saturation levels, met on every state. Default: the start's peak.",
            show_default=False,
        ),
    ] = None,
    max_torque: Annotated[
        float | None,
        typer.Option("--max-torque", help="Peak torque limit, N m. Default: the start's peak.", show_default=False),
    ] = None,
    max_tilt: Annotated[
        float | None,
        typer.Option(
            "--max-tilt",
            help="Peak tilt limit, deg (largest over the samples; below 90 it also caps the tilt of Td). "
            "Default: the start's largest peak, and the start's bound on the tilt of Td.",
            show_default=False,
        ),
    ] = None,
    pool_samples: Annotated[
        int,
        typer.Option(
            "--pool-samples",
            help="Further initial conditions (verify's sampling, seed SEED + 2) on which the peak torque and tilt "
            "limits are also checked, over --pool-horizon; 0: none.",
        ),
    ] = 1024,
    pool_horizon: Annotated[
        float,
        typer.Option(
            "--pool-horizon",
            help="Horizon of the pool runs, s (the peak torque comes early); they fly at the comparison's rate --eval-rate.",
        ),
    ] = 1.0,
    pool_slots: Annotated[
        int, typer.Option("--pool-slots", help="Pool samples nearest their limits in each gradient step.")
    ] = 4,
    baseline: Annotated[
        bool, typer.Option("--baseline/--no-baseline", help="Run CMA-ES for the same wall time.")
    ] = True,
    eval_samples: Annotated[
        int, typer.Option("--eval-samples", help="Fresh samples of the final comparison (verify's sampling).")
    ] = 1000,
    eval_dt: Annotated[
        float, typer.Option("--eval-dt", help="Plant step of the comparison, s (digital control).")
    ] = 1e-3,
    eval_rate: Annotated[float, typer.Option("--eval-rate", help="Control rate of the comparison, Hz.")] = 1000.0,
    out: options.out(
        "Output directory: tuned.toml, convergence.csv/.png, comparison.csv/.md, tuning.json, verify/."
    ) = Path("tune"),
    quiet: options.Quiet = False,
):
    """Tune a controller's gains by gradient descent through the simulator, every iterate inside the paper's class conditions.

    Minimises a smooth surrogate (ITAE for settling time, ISE or effort) over training initial conditions drawn as verify draws them, keeping the peak thrust, torque and tilt within limits (default: the starting gains' own peaks): the thrust limit, and the start's bound on the tilt of Td, are caps of the saturation levels that hold on every state; the torque and tilt limits are penalised on the training samples and on a pool of short runs. Gains are parametrised so that every iterate is a valid module (positive gains, M3 < g, distinct a_i) and are validated by the modules' constructors. Then CMA-ES gets the same wall time, and all three (start, tuned, CMA-ES) fly FRESH samples with the verify machinery. Writes DIR/tuned.toml (fly it with `vtolpc simulate --config DIR/tuned.toml`), the convergence curve and the comparison table.
    """
    import math

    from vtolpc.cache import enable_compilation_cache
    from vtolpc.control.registry import UnknownController
    from vtolpc.plots.tuning import plot_convergence
    from vtolpc.sim.spec import Timing
    from vtolpc.tuning.optimise import TuneSettings
    from vtolpc.tuning.parametrisation import NoTunableGains
    from vtolpc.tuning.study import plan_tuning, run_tuning
    from vtolpc.validation import SpecError
    from vtolpc.verify.config import VerifyConfig

    sc = checks.scenario(scenario)
    try:  # the comparison's settings first: the pool flies at its rate
        evaluation = VerifyConfig(Timing(sc.t_final, eval_dt, "digital", eval_rate))
    except SpecError as exc:
        raise spec_error(exc, _EVAL_OPTIONS) from None
    try:
        pool_timing = Timing(pool_horizon, 1.0 / eval_rate, "digital", eval_rate)
    except SpecError as exc:
        raise spec_error(exc, {"t_final": "--pool-horizon"}) from None
    try:
        rate = 1.0 / dt if math.isfinite(dt) and dt > 0 else dt
        settings = TuneSettings(
            objective=objective,
            steps=steps,
            batch=batch,
            learning_rate=lr,
            timing=Timing(t_final, dt, control, rate if control == "digital" else None),  # type: ignore[arg-type]
            cvar=cvar,
            seed=0 if seed is None else seed,
            max_thrust=max_thrust,
            max_torque=max_torque,
            max_tilt_deg=max_tilt,
            pool_timing=pool_timing,
            pool_slots=pool_slots,
        )
        plan = plan_tuning(
            sc,
            controller,
            settings,
            samples=samples,
            eval_samples=eval_samples,
            pool_samples=pool_samples,
            evaluation=evaluation,
            baseline=baseline,
        )
    except UnknownController as exc:
        raise CLIError(f"--controller: {exc}") from None
    except NoTunableGains as exc:
        raise CLIError(str(exc)) from None
    except SpecError as exc:
        raise spec_error(exc, _OPTIONS) from None
    checks.check_out_dir(out, "--out")

    enable_compilation_cache()
    with progress_bar(f"tune {controller} on {sc.name}", steps, quiet=quiet) as bar:
        stages: dict = {}

        def shown(stage, done, total, row):
            if stage == "tune":
                margins = ", ".join(f"{k} {row[k]:+.3g}" for k in ("thrust", "torque", "tilt") if k in row)
                bar.begin(f"loss {row['loss']:.4g} (objective {row['objective']:.4g}); margins {margins}")
            elif stage not in stages:
                stages[stage] = True
                bar.begin("CMA-ES for the same wall time" if stage == "cma-es" else "verify on fresh samples")

        try:
            study = run_tuning(plan, out, progress=shown)
            files = list(study.files)
            base = study.baseline
            files.append(
                plot_convergence(study.result.history, out / "convergence.png", None if base is None else base.history)
            )
        except OSError as exc:
            raise CLIError(f"could not write to --out {str(out)!r}: {exc.strerror or exc}", EXIT_FAILED) from None
    result = study.result
    print_table(_comparison_table(plan, study.rows), 160)
    typer.echo(
        f"tuning: {steps} Adam steps in {result.wall_s:.1f} s; one gradient = {result.grad_s / result.forward_s:.1f} "
        f"forward passes ({result.grad_s:.3g} s vs {result.forward_s:.3g} s: {min(batch, samples)} training runs of "
        f"{plan.settings.n_steps} steps"
        + (f" and {pool_slots} pool runs of {plan.settings.pool_steps})" if plan.pool is not None else ")")
    )
    for p in files:
        typer.echo(f"wrote {p}")
    if not result.feasible:
        raise CLIError(
            "the tuned gains do not meet every limit on the training samples; best margins found: "
            f"{_margin_text(result.best_margins)} (at the result: {_margin_text(result.margins)}); "
            "relax --max-thrust/--max-torque/--max-tilt or start from other gains.",
            EXIT_FAILED,
        )


def _comparison_table(plan, rows):
    """The comparison on fresh samples, one row per controller (start, tuned, CMA-ES)."""
    from rich.table import Table

    from vtolpc.tuning.evaluate import COMPARISON_COLUMNS

    timing = plan.evaluation.timing
    table = Table(
        title=f"tune: {plan.scenario.name}, {len(plan.fresh)} fresh samples "
        f"(verify, dt {timing.dt:g} s, {timing.control_rate:g} Hz)"
    )
    for _, head in COMPARISON_COLUMNS:
        table.add_column(head, justify="left" if head == "controller" else "right")
    for r in rows:
        cells = (
            "-" if r[k] is None else (r[k] if isinstance(r[k], str) else f"{r[k]:.4g}") for k, _ in COMPARISON_COLUMNS
        )
        table.add_row(*cells)
    return table
