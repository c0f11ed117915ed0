"""Gain design by gradient through the differentiable simulator, inside the paper's class conditions.

* :mod:`~vtolpc.tuning.parametrisation`: unconstrained vectors <-> gains that satisfy each module's
  class conditions (positive gains, ``M_3 < g``, distinct ``a_i``);
* :mod:`~vtolpc.tuning.objectives`: smooth surrogates (ITAE, ISE, effort) and soft peaks,
  accumulated inside the loop;
* :mod:`~vtolpc.tuning.problem`: the batch of runs as a differentiable function of the gains;
* :mod:`~vtolpc.tuning.optimise`: optax Adam with a cosine schedule (:func:`tune`);
* :mod:`~vtolpc.tuning.baseline`: CMA-ES for the same wall time (:func:`cma_es`);
* :mod:`~vtolpc.tuning.evaluate`: the comparison on fresh samples with the verify machinery;
* :mod:`~vtolpc.tuning.report`: the tuned scenario file and the curves;
* :mod:`~vtolpc.tuning.study`: the whole study of ``vtolpc tune`` from Python (:func:`plan_tuning`,
  :func:`run_tuning`).
"""

from vtolpc.tuning.baseline import BaselineResult, cma_es
from vtolpc.tuning.evaluate import compare_fresh
from vtolpc.tuning.objectives import CONSTRAINTS, OBJECTIVES
from vtolpc.tuning.optimise import TuneResult, TuneSettings, tune
from vtolpc.tuning.parametrisation import ControllerGains, NoTunableGains, controller_gains
from vtolpc.tuning.study import TunePlan, TuneStudy, plan_tuning, run_tuning

__all__ = [
    "BaselineResult",
    "CONSTRAINTS",
    "ControllerGains",
    "NoTunableGains",
    "OBJECTIVES",
    "TuneResult",
    "TuneSettings",
    "TunePlan",
    "TuneStudy",
    "plan_tuning",
    "run_tuning",
    "cma_es",
    "compare_fresh",
    "controller_gains",
    "tune",
]
