"""``vtolpc tune``: gain design by gradient through the simulator, inside the paper's class conditions.

Exit status as the other commands (:mod:`vtolpc.cli.errors`): 2 on bad input (checked before
anything is simulated), 1 when an output cannot be written or when the tuned gains do not meet a
limit (the outputs are written and the best margin found is reported). The numerical modules are
imported inside the function (the start-up time of ``vtolpc --help``).
"""

import re
from pathlib import Path
from typing import Annotated

import typer

from vtolpc.cli import checks, options
from vtolpc.cli.errors import EXIT_FAILED, CLIError, reports_errors
from vtolpc.cli.output import print_table, progress_bar

__all__ = ["tune_command"]

_OPTIONS = {
    "objective": "--objective",
    "steps": "--steps",
    "batch": "--batch",
    "learning_rate": "--lr",
    "t_final": "--t-final",
    "dt": "--dt",
    "cvar": "--cvar",
    "eval_every": "--eval-every",
    "seed": "--seed",
    "max_thrust": "--max-thrust",
    "max_torque": "--max-torque",
    "max_tilt_deg": "--max-tilt",
    "samples": "--samples",
    "budget_s": "--budget",
    "control": "--control",
    "pool_horizon": "--pool-horizon",
    "pool_slots": "--pool-slots",
    "pool_dt": "1 / --eval-rate",
}


_EVAL_OPTIONS = {"dt": "--eval-dt", "control_rate": "--eval-rate", "control period": "period of --eval-rate"}
"""The comparison's (``VerifyConfig``) parameter names as this command's options."""


def _options(message: str, names: dict[str, str] = _OPTIONS) -> str:
    """A library message with its parameter names spelled as this command's options."""
    return re.sub(r"\b(" + "|".join(names) + r")\b", lambda m: names[m.group(1)], message)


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

    import numpy as np

    from vtolpc.cache import enable_compilation_cache
    from vtolpc.control.extraction.paper import FixedHeadingExtraction
    from vtolpc.control.registry import UnknownController, controller_spec
    from vtolpc.plots.tuning import plot_convergence
    from vtolpc.tuning.baseline import cma_es
    from vtolpc.tuning.caps import check_thrust_cap
    from vtolpc.tuning.evaluate import COMPARISON_COLUMNS, compare_fresh, write_comparison
    from vtolpc.tuning.optimise import TuneSettings, tune
    from vtolpc.tuning.parametrisation import NoTunableGains, controller_gains
    from vtolpc.tuning.report import tuned_scenario, write_history, write_json, write_scenario
    from vtolpc.verify.run import VerifyConfig, sample_initial_conditions

    sc = checks.scenario(scenario)
    if sc.reference is not None or sc.perturbed:
        raise CLIError(
            f"scenario {sc.name!r} is not a plain set-point scenario: tune flies the unperturbed set-point loop; "
            "choose one such as paper-case2."
        )
    try:
        spec = controller_spec(controller)
    except UnknownController as exc:
        raise CLIError(f"--controller: {exc}") from None
    nominal = sc.nominal or sc.vehicle
    start = spec.build(nominal, sc.target)
    try:
        gains = controller_gains(start, f"--controller {controller}")
    except NoTunableGains as exc:
        raise CLIError(str(exc)) from None
    if not isinstance(start.extraction, FixedHeadingExtraction):
        raise CLIError(
            f"--controller {controller}: its extraction map {type(start.extraction).__name__} cannot be written to "
            "DIR/tuned.toml (a scenario file holds eq. (12)); choose a controller with the fixed-heading map, e.g. paper."
        )
    for name, val in (("--samples", samples), ("--eval-samples", eval_samples)):
        if val < 1:
            raise CLIError(f"{name} must be a positive integer (a budget of at least 1), got {val}.")
    if pool_samples < 0:
        raise CLIError(f"--pool-samples must be an integer >= 0 (0: no pool), got {pool_samples}.")
    if batch > samples:
        raise CLIError(f"--batch {batch} must not exceed --samples {samples}.")
    try:  # the comparison's settings first: the pool flies at its rate
        vcfg = VerifyConfig(t_final=sc.t_final, dt=eval_dt, control="digital", control_rate=eval_rate)
        vcfg.simulation()
    except ValueError as exc:
        raise CLIError(_options(str(exc), _EVAL_OPTIONS)) from None
    try:
        settings = TuneSettings(
            objective=objective,
            steps=steps,
            batch=batch,
            learning_rate=lr,
            dt=dt,
            t_final=t_final,
            control=control,
            cvar=cvar,
            eval_every=max(1, min(20, steps)),
            seed=0 if seed is None else seed,
            max_thrust=max_thrust,
            max_torque=max_torque,
            max_tilt_deg=max_tilt,
            pool_horizon=pool_horizon,
            pool_slots=pool_slots if pool_samples > 0 else 0,
            pool_dt=1.0 / eval_rate if math.isfinite(eval_rate) and eval_rate > 0 else None,
        )
        if max_thrust is not None:
            check_thrust_cap(max_thrust, float(nominal.mass), float(nominal.gravity), "max_thrust")
    except ValueError as exc:
        raise CLIError(_options(str(exc))) from None
    if not (math.isfinite(eval_dt) and eval_dt > 0):
        raise CLIError(f"--eval-dt must be a finite number of seconds > 0, got {eval_dt:g}.")
    checks.check_out_dir(out, "--out")

    enable_compilation_cache()
    x0 = np.asarray(sc.initial.x, float)
    train = sample_initial_conditions(samples, x0, seed=settings.seed)
    fresh = sample_initial_conditions(eval_samples, x0, seed=(settings.seed + 1) % 2**32)
    pool = None
    if pool_samples > 0:  # the special attitudes are already among the training samples
        pool = sample_initial_conditions(pool_samples, x0, seed=(settings.seed + 2) % 2**32, special=False)

    with progress_bar(f"tune {controller} on {sc.name}", steps, quiet=quiet) as bar:

        def shown(step, total, row):
            margins = ", ".join(f"{k} {row[k]:+.3g}" for k in ("thrust", "torque", "tilt") if k in row)
            bar.begin(f"loss {row['loss']:.4g} (objective {row['objective']:.4g}); margins {margins}")

        result = tune(start, sc.vehicle, train, settings, pool=pool, progress=shown)
    runs = {controller: start, "tuned": result.controller}
    base = None
    if baseline:
        with progress_bar(f"CMA-ES for {result.wall_s:.0f} s", 1, quiet=quiet) as bar:
            bar.begin("same loss, same minibatches")
            base = cma_es(start, sc.vehicle, train, settings, result.wall_s, pool=pool, seed=settings.seed)
        runs["cma-es"] = base.controller
    with progress_bar("verify on fresh samples", eval_samples * len(runs), quiet=quiet) as bar:
        rows = compare_fresh(
            runs,
            sc.vehicle,
            fresh,
            vcfg,
            out / "verify",
            describe={"scenario": sc.name, "sampling": {"seed": (settings.seed + 1) % 2**32, "fresh": True}},
            progress=bar.update,
        )
    try:
        files = [
            write_scenario(tuned_scenario(sc, result.controller, objective), out / "tuned.toml"),
            write_history(result.history, out / "convergence.csv"),
        ]
        if base is not None:
            files.append(write_history(base.history, out / "cma_es.csv"))
        files.append(plot_convergence(result.history, out / "convergence.png", None if base is None else base.history))
        files += list(write_comparison(rows, out))
        files.append(
            write_json(
                {
                    "scenario": sc.name,
                    "controller": controller,
                    "objective": objective,
                    "settings": {k: getattr(settings, k) for k in settings.__dataclass_fields__},
                    "parameters": list(gains.names),
                    "start": gains.table(result.theta0),
                    "tuned": result.gains,
                    "cma_es": None if base is None else base.gains,
                    "cma_es_evaluations": None if base is None else base.evaluations,
                    "start_in_caps": result.start_gains,
                    "limits": result.limits,
                    "pool_samples": pool_samples,
                    "margins": result.margins,
                    "best_margins": result.best_margins,
                    "feasible": result.feasible,
                    "wall_s": result.wall_s,
                    "gradient_s": result.grad_s,
                    "forward_s": result.forward_s,
                    "gradient_over_forward": result.grad_s / result.forward_s,
                    "comparison": rows,
                },
                out / "tuning.json",
            )
        )
    except OSError as exc:
        raise CLIError(f"could not write to --out {str(out)!r}: {exc.strerror or exc}", EXIT_FAILED) from None

    from rich.table import Table

    table = Table(title=f"tune: {sc.name}, {eval_samples} fresh samples (verify, dt {eval_dt:g} s, {eval_rate:g} Hz)")
    for _, head in COMPARISON_COLUMNS:
        table.add_column(head, justify="left" if head == "controller" else "right")
    for r in rows:
        table.add_row(
            *(
                "-" if r[k] is None else (r[k] if isinstance(r[k], str) else f"{r[k]:.4g}")
                for k, _ in COMPARISON_COLUMNS
            )
        )
    print_table(table, 160)
    typer.echo(
        f"tuning: {steps} Adam steps in {result.wall_s:.1f} s; one gradient = {result.grad_s / result.forward_s:.1f} "
        f"forward passes ({result.grad_s:.3g} s vs {result.forward_s:.3g} s: {min(batch, samples)} training runs of "
        f"{settings.n_steps} steps"
        + (f" and {pool_slots} pool runs of {settings.pool_steps})" if pool is not None else ")")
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
