"""Closed-loop simulation: the one closed loop (:mod:`vtolpc.sim.loop`) and its observers, run by
:func:`simulate` (every sample) and :func:`batch_summaries` (running summaries of many runs)."""

from vtolpc.sim.batch import batch_summaries
from vtolpc.sim.config import SimulationConfig
from vtolpc.sim.divergence import DivergenceBounds, SimulationDiverged
from vtolpc.sim.integrate import rkmk4_step
from vtolpc.sim.simulate import simulate
from vtolpc.sim.trajectory import Trajectory

__all__ = [
    "simulate",
    "batch_summaries",
    "SimulationDiverged",
    "DivergenceBounds",
    "SimulationConfig",
    "Trajectory",
    "rkmk4_step",
]
