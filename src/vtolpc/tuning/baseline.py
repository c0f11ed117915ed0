r"""A derivative-free baseline: CMA-ES (Hansen's ``cma`` package) on the same loss and budget.

:func:`cma_es` minimises the same :func:`~vtolpc.tuning.problem.penalised_loss` in the same
unconstrained ``theta`` (so its iterates are in the paper's classes too), from the same start,
with the same minibatches and limits (:func:`~vtolpc.tuning.optimise.prepare`: the same caps of
eq. (9)'s levels, the same pool; each generation's candidates see one minibatch, and the pool
samples nearest their limits under the start: a paired comparison within the generation), for a given wall-clock budget: pass the gradient run's
:attr:`~vtolpc.tuning.optimise.TuneResult.wall_s` and both methods have had the same time. A
generation's candidates fly in one call (``vmap`` over ``theta``). The result is CMA-ES's mean
or its best candidate, whichever ranks first on all training samples (as the gradient run ranks
its iterates: meeting every limit first, then by loss).
"""

from __future__ import annotations

import dataclasses
import time

import cma
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.composition import PositionController
from vtolpc.model.vehicle import Vehicle
from vtolpc.tuning.optimise import TuneSettings, _positive_float, _rank, minibatches, prepare
from vtolpc.tuning.problem import penalised_loss
from vtolpc.verify.sampling import InitialConditions

__all__ = ["BaselineResult", "cma_es"]

SIGMA0 = 0.5
"""CMA-ES's initial step size in ``theta`` (``theta = 0`` is the reference gains; 0.5 moves a
gain by about a third)."""


@dataclasses.dataclass(frozen=True)
class BaselineResult:
    """``controller`` (validated by the constructors), ``theta``, ``gains`` by name, ``history``
    (one dict per generation: ``generation, evaluations, best_loss, wall_s``), ``evaluations``
    and ``wall_s``."""

    controller: PositionController
    theta: np.ndarray
    gains: dict
    history: list
    evaluations: int
    wall_s: float


@eqx.filter_jit
def _population_loss(problem, pool, thetas, limits, pool_limits, objective, cvar):
    def loss(t):
        pool_costs = None if pool is None else pool.costs(t)
        return penalised_loss(problem.costs(t), limits, objective, cvar, pool_costs, pool_limits)[0]

    return jax.vmap(loss)(thetas)


def cma_es(
    controller,
    plant: Vehicle,
    ic: InitialConditions,
    settings: TuneSettings,
    budget_s: float,
    *,
    pool: InitialConditions | None = None,
    seed: int = 0,
) -> BaselineResult:
    """CMA-ES on ``controller``'s gains for ``budget_s`` seconds of wall time (see the module docstring)."""
    budget_s = _positive_float("budget_s", budget_s)
    t_start = time.perf_counter()
    prep = prepare(controller, plant, ic, settings, pool)
    gains, limits = prep.gains, prep.limits
    es = cma.CMAEvolutionStrategy(prep.theta0, SIGMA0, {"seed": int(seed) + 1, "verbose": -9})
    draws = minibatches(len(ic), settings.batch, 4096, settings.seed)  # Adam's first draws, then more
    history, evaluations, generation = [], 0, 0
    while time.perf_counter() - t_start < budget_s:
        sub, pool_sub = prep.minibatch(draws[generation % len(draws)], prep.worst)
        candidates = es.ask()
        losses = _population_loss(
            sub,
            pool_sub,
            jnp.asarray(np.stack(candidates)),
            limits,
            prep.pool_limits,
            settings.objective,
            settings.cvar,
        )
        losses = np.nan_to_num(np.asarray(losses), nan=1e300, posinf=1e300)
        es.tell(candidates, losses.tolist())
        generation += 1
        evaluations += len(candidates)
        history.append(
            {
                "generation": generation,
                "evaluations": evaluations,
                "best_loss": float(np.min(losses)),
                "wall_s": time.perf_counter() - t_start,
            }
        )
    best = es.result.xbest if es.result.xbest is not None else prep.theta0
    options = [np.asarray(es.result.xfavorite), np.asarray(best)]
    ranks = [_rank(*prep.evaluate(t)[:2]) for t in options]
    theta = options[min(range(len(options)), key=lambda i: ranks[i])]
    return BaselineResult(
        controller=gains.build(controller, theta),
        theta=theta,
        gains=gains.table(theta),
        history=history,
        evaluations=evaluations,
        wall_s=time.perf_counter() - t_start,
    )
