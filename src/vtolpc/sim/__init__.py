"""Closed-loop simulation: the one closed loop (:mod:`vtolpc.sim.loop`) and its recorders, run by
:func:`simulate` (every sample) and :func:`batch_summaries` (running summaries of many runs), both
specified by one :class:`Timing` and one :class:`Perturbations` (:mod:`vtolpc.sim.spec`)."""

from vtolpc.sim.batch import BatchStart, batch_summaries
from vtolpc.sim.divergence import DivergenceBounds, SimulationDiverged
from vtolpc.sim.integrate import rkmk4_step
from vtolpc.sim.recorders import Tolerance
from vtolpc.sim.simulate import simulate
from vtolpc.sim.spec import Perturbations, SpecError, Timing
from vtolpc.sim.trajectory import Trajectory

__all__ = [
    "simulate",
    "batch_summaries",
    "BatchStart",
    "Timing",
    "Perturbations",
    "Tolerance",
    "SpecError",
    "SimulationDiverged",
    "DivergenceBounds",
    "Trajectory",
    "rkmk4_step",
]
