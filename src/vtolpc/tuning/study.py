"""Tuning as a study one runs from Python: a :class:`TunePlan`, made from a scenario by
:func:`plan_tuning`, run by :func:`run_tuning` into a :class:`TuneStudy`.

``vtolpc tune`` parses its options into exactly these calls and prints the study, so a script
gives the command's numbers::

    plan = vtolpc.plan_tuning("paper-case2", "paper", TuneSettings(steps=40), samples=64, eval_samples=100)
    study = vtolpc.run_tuning(plan, "tune-out")
    study.rows  # start, tuned, CMA-ES on fresh samples

The study: Adam through the simulator from the registered controller's gains
(:func:`~vtolpc.tuning.optimise.tune`), CMA-ES for the same wall time
(:func:`~vtolpc.tuning.baseline.cma_es`), then all three fly fresh samples with the verify
machinery (:func:`~vtolpc.tuning.evaluate.compare_fresh`); the tuned gains are written as a
scenario file.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np

from vtolpc.control.composition import PositionController
from vtolpc.control.extraction.paper import FixedHeadingExtraction
from vtolpc.control.registry import controller_spec
from vtolpc.scenarios.library import Scenario, get_scenario
from vtolpc.sim.spec import SpecError
from vtolpc.tuning.baseline import BaselineResult, cma_es
from vtolpc.tuning.caps import check_thrust_cap
from vtolpc.tuning.evaluate import compare_fresh, write_comparison
from vtolpc.tuning.optimise import TuneResult, TuneSettings, tune
from vtolpc.tuning.parametrisation import ControllerGains, controller_gains
from vtolpc.tuning.report import tuned_scenario, write_history, write_json, write_scenario
from vtolpc.verify.config import VerifyConfig
from vtolpc.verify.sampling import InitialConditions, sample_initial_conditions

__all__ = ["TunePlan", "TuneStudy", "plan_tuning", "run_tuning"]


@dataclasses.dataclass(frozen=True, eq=False)
class TunePlan:
    """Everything a tuning study flies (made by :func:`plan_tuning`, which validates it).

    Attributes
    ----------
    scenario : Scenario
        A set-point scenario without perturbations (its plant, ``x0`` and ``x*``).
    name : str
        The registered controller tuned (its gains are the start).
    start : PositionController
        That controller for the scenario.
    gains : ControllerGains
        Its tunable gains.
    settings : TuneSettings
    train, fresh : InitialConditions
        The training samples (seed ``settings.seed``) and the fresh ones of the comparison (seed + 1).
    pool : InitialConditions or None
        The pool of the torque and tilt limits (seed + 2, no special attitudes).
    evaluation : VerifyConfig
        How the comparison flies the fresh samples.
    baseline : bool
        Whether CMA-ES runs for the same wall time.
    """

    scenario: Scenario
    name: str
    start: PositionController
    gains: ControllerGains
    settings: TuneSettings
    train: InitialConditions
    fresh: InitialConditions
    pool: InitialConditions | None
    evaluation: VerifyConfig
    baseline: bool = True


@dataclasses.dataclass(frozen=True)
class TuneStudy:
    """The outcome of :func:`run_tuning`: the tuned :class:`TuneResult`, the CMA-ES baseline (or
    ``None``), the comparison rows on fresh samples (start, tuned, CMA-ES; keyed as
    :data:`~vtolpc.tuning.evaluate.COMPARISON_COLUMNS`) and the files written."""

    plan: TunePlan
    result: TuneResult
    baseline: BaselineResult | None
    rows: list
    files: list


def plan_tuning(
    scenario: str | Scenario,
    controller: str = "paper",
    settings: TuneSettings | None = None,
    *,
    samples: int = 256,
    eval_samples: int = 1000,
    pool_samples: int = 1024,
    evaluation: VerifyConfig | None = None,
    baseline: bool = True,
) -> TunePlan:
    """The plan of tuning the registered ``controller`` on ``scenario``.

    Parameters
    ----------
    scenario : str or Scenario
        A set-point scenario without perturbations (tuning flies the unperturbed set-point loop).
    controller : str
        A registered controller (``vtolpc controllers``) with the fixed-heading extraction map
        (eq. 12, which a scenario file holds) and tunable gains.
    settings : TuneSettings, optional
    samples, eval_samples, pool_samples : int
        Training samples, fresh samples of the comparison, pool samples (0: no pool).
    evaluation : VerifyConfig, optional
        How the comparison flies (default: the scenario's horizon at 1 ms, digital at 1 kHz).
    baseline : bool
        Run CMA-ES for the same wall time.

    Raises
    ------
    SpecError, UnknownScenario, UnknownController, NoTunableGains
        Bad input, named.
    """
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    settings = TuneSettings() if settings is None else settings
    if sc.goal.moving or sc.perturbed:
        raise SpecError(
            f"scenario {sc.name!r} is not a plain set-point scenario: tune flies the unperturbed set-point loop; "
            "choose one such as paper-case2.",
            "scenario",
        )
    start = controller_spec(controller).build(sc.nominal_vehicle, sc.goal)
    gains = controller_gains(start, f"--controller {controller}")
    if not isinstance(start.extraction, FixedHeadingExtraction):
        raise SpecError(
            f"--controller {controller}: its extraction map {type(start.extraction).__name__} cannot be written to "
            "DIR/tuned.toml (a scenario file holds eq. (12)); choose a controller with the fixed-heading map, e.g. paper.",
            "controller",
        )
    for name, val in (("samples", samples), ("eval_samples", eval_samples)):
        if isinstance(val, bool) or not isinstance(val, int) or val < 1:
            raise SpecError(f"{name} must be a positive integer (a budget of at least 1), got {val!r}.", name)
    if isinstance(pool_samples, bool) or not isinstance(pool_samples, int) or pool_samples < 0:
        raise SpecError(f"pool_samples must be an integer >= 0 (0: no pool), got {pool_samples!r}.", "pool_samples")
    if settings.batch > samples:
        raise SpecError(f"batch {settings.batch} must not exceed samples {samples}.", "batch")
    if settings.max_thrust is not None:
        nominal = sc.nominal_vehicle
        check_thrust_cap(settings.max_thrust, float(nominal.mass), float(nominal.gravity), "max_thrust")
    if evaluation is None:
        evaluation = VerifyConfig(VerifyConfig().timing.replace(t_final=sc.t_final))
    if settings.pool_timing is None:  # the limits are checked at the rate the comparison flies
        rate = evaluation.timing.control_rate or 1.0 / evaluation.timing.dt
        settings = dataclasses.replace(settings, pool_timing=settings.pool_at(rate))
    x0 = np.asarray(sc.initial.x, float)
    seed = settings.seed
    pool = None
    if pool_samples > 0:  # the special attitudes are already among the training samples
        pool = sample_initial_conditions(pool_samples, x0, seed=(seed + 2) % 2**32, special=False)
    return TunePlan(
        sc,
        controller,
        start,
        gains,
        settings if pool is not None else dataclasses.replace(settings, pool_slots=0),
        sample_initial_conditions(samples, x0, seed=seed),
        sample_initial_conditions(eval_samples, x0, seed=(seed + 1) % 2**32),
        pool,
        evaluation,
        bool(baseline),
    )


def run_tuning(
    plan: TunePlan,
    out_dir,
    *,
    progress: Callable[[str, int, int, dict | None], None] | None = None,
) -> TuneStudy:
    """Run the study of ``plan`` and write its files into ``out_dir``: ``tuned.toml``,
    ``convergence.csv`` (and ``cma_es.csv``), ``comparison.csv``/``.md``, ``tuning.json`` and the
    fresh-sample verification in ``verify/``. ``progress(stage, done, total, row)`` is called as
    each stage moves (``"tune"`` with the step's history row, ``"cma-es"``, ``"verify"``).
    The convergence figure is the caller's (:func:`vtolpc.plots.tuning.plot_convergence`)."""
    out = Path(out_dir)
    sc, settings = plan.scenario, plan.settings
    say = progress or (lambda *args: None)
    result = tune(
        plan.start,
        sc.vehicle,
        plan.train,
        settings,
        pool=plan.pool,
        progress=lambda step, total, row: say("tune", step, total, row),
    )
    runs = {plan.name: plan.start, "tuned": result.controller}
    base = None
    if plan.baseline:
        say("cma-es", 0, 1, None)
        base = cma_es(plan.start, sc.vehicle, plan.train, settings, result.wall_s, pool=plan.pool, seed=settings.seed)
        runs["cma-es"] = base.controller
    rows = compare_fresh(
        runs,
        sc.vehicle,
        plan.fresh,
        plan.evaluation,
        out / "verify",
        describe={"scenario": sc.name, "sampling": {"seed": (settings.seed + 1) % 2**32, "fresh": True}},
        progress=lambda done, total: say("verify", done, total, None),
    )
    files = [
        write_scenario(tuned_scenario(sc, result.controller, settings.objective), out / "tuned.toml"),
        write_history(result.history, out / "convergence.csv"),
    ]
    if base is not None:
        files.append(write_history(base.history, out / "cma_es.csv"))
    files += list(write_comparison(rows, out))
    files.append(write_json(_record(plan, result, base, rows), out / "tuning.json"))
    return TuneStudy(plan, result, base, rows, files)


def _record(plan: TunePlan, result: TuneResult, base: BaselineResult | None, rows: list) -> dict:
    """What ``tuning.json`` holds."""
    return {
        "scenario": plan.scenario.name,
        "controller": plan.name,
        "objective": plan.settings.objective,
        "settings": plan.settings.to_dict(),
        "parameters": list(plan.gains.names),
        "start": plan.gains.table(result.theta0),
        "tuned": result.gains,
        "cma_es": None if base is None else base.gains,
        "cma_es_evaluations": None if base is None else base.evaluations,
        "start_in_caps": result.start_gains,
        "limits": result.limits,
        "pool_samples": 0 if plan.pool is None else len(plan.pool),
        "margins": result.margins,
        "best_margins": result.best_margins,
        "feasible": result.feasible,
        "wall_s": result.wall_s,
        "gradient_s": result.grad_s,
        "forward_s": result.forward_s,
        "gradient_over_forward": result.grad_s / result.forward_s,
        "comparison": rows,
    }
