"""Throughput of the batched simulator: vehicle-steps per second, and ratios measured in pairs.

A ratio of two throughputs measured minutes apart (one row, then the other) carries the drift of a
shared machine between the two: on a 2-core machine the same row measured twice in one benchmark
differed by 25 %. :func:`interleaved_throughput` therefore times several workloads in *rounds*:
every round runs each workload once, in the given order, and the ratio of a workload to a
baseline is the median over the rounds of the ratio within each round (a paired measurement), so
a slow stretch of the machine slows both sides of a ratio. :func:`batch_throughput` is the same
measurement for one workload.

A workload (:class:`Workload`) is digital control at 1 kHz with ``dt = 1 ms`` (one plant step per
control sample) of :func:`vtolpc.sim.batch.batch_summaries` on a scenario's controller (or a
registered controller built for the scenario), from random initial conditions about the
scenario's ``x0``. With ``workers = k > 1`` the ``N`` samples run as ``k`` calls of ``ceil(N / k)``
in ``k`` threads (as :func:`vtolpc.verify.run.run_verify` runs chunks side by side). Each shape is
compiled first (not timed, reported as ``compile_s``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import statistics
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from vtolpc.analysis.comparison import build_comparison_controller
from vtolpc.engines.toolchain import forced_isa
from vtolpc.model.vehicle import State
from vtolpc.scenarios.library import get_scenario
from vtolpc.sim.batch import PRECISIONS, BatchStart, batch_summaries
from vtolpc.sim.spec import Perturbations, Timing
from vtolpc.verify.sampling import sample_initial_conditions

__all__ = ["Workload", "batch_throughput", "interleaved_throughput"]


@dataclasses.dataclass(frozen=True)
class Workload:
    """One batched-simulator workload of :func:`interleaved_throughput`.

    Parameters
    ----------
    scenario : str
        Registered scenario (its vehicle, initial position and, by default, its controller).
    controller : str, optional
        A registered controller built for the scenario instead of the scenario's own.
    precision : ``"float64"`` or ``"float32"``
        As in :func:`vtolpc.sim.batch.batch_summaries`.
    engine : ``"auto"``, ``"native"`` or ``"xla"``
        As in :func:`vtolpc.sim.batch.batch_summaries`.
    perturbed : bool
        With the scenario's disturbance, sensor noise and actuator, and its sensors and estimator
        (sample ``i`` seeded ``seed + i``).
    isa : str, optional
        The native kernels' instruction set, forced for this workload's runs
        (:func:`vtolpc.engines.toolchain.forced_isa`, e.g. ``"avx2"`` on an AVX-512 machine);
        default the machine's own.
    """

    scenario: str = "paper-case2"
    controller: str | None = None
    precision: str = "float64"
    engine: str = "auto"
    perturbed: bool = False
    isa: str | None = None

    def __post_init__(self):
        if self.precision not in PRECISIONS:
            raise ValueError(f"Workload precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}.")
        if self.isa is not None:
            with forced_isa(self.isa):  # the clear error of an unknown or unavailable ISA, now
                pass


def _runner(work: Workload, n: int, *, t_final: float, seed: int, workers: int) -> tuple[Callable[[], None], dict, int]:
    """``(run, report, vehicle_steps)``: a call that simulates the ``n`` samples of ``work`` once,
    the dict the engine's report lands in, and the vehicle-steps one call makes (``n`` rounded up
    to the threads, times the steps)."""
    sc = get_scenario(work.scenario)
    ctl = sc.build_controller() if work.controller is None else build_comparison_controller(work.controller, sc)
    timing = Timing(t_final, 1e-3, "digital", 1000.0)
    pert = sc.perturbations if work.perturbed else Perturbations()
    k = min(max(1, int(workers)), n)
    part = -(-n // k)
    ic = sample_initial_conditions(part * k, np.asarray(sc.initial.x), seed=seed)
    R = ic.rotations()
    parts = [slice(j * part, (j + 1) * part) for j in range(k)]
    report: dict = {}

    def call(sl):
        seeds = (seed + np.arange(sl.start, sl.stop)) % 2**32 if work.perturbed else None
        start = BatchStart(State(ic.x[sl], ic.v[sl], R[sl], ic.w[sl]), seeds=seeds)
        _, ran = batch_summaries(ctl, sc.vehicle, start, timing, pert, precision=work.precision, engine=work.engine)
        report.update(ran.as_dict())

    def run():
        with forced_isa(work.isa) if work.isa is not None else contextlib.nullcontext():
            if k == 1:
                call(parts[0])
            else:
                with ThreadPoolExecutor(k) as pool:
                    list(pool.map(call, parts))

    return run, report, part * k * timing.n_steps


def interleaved_throughput(
    ns,
    workloads: Mapping[str, Workload],
    *,
    baseline: str | None = None,
    t_final: float = 1.0,
    repeats: int = 3,
    seed: int = 0,
    workers: int = 1,
) -> dict:
    """Vehicle-steps per second of several workloads per batch size ``N``, timed in rounds.

    For each ``N``, every workload is built and compiled, then ``repeats`` rounds each run every
    workload once in the order of ``workloads`` (module docstring).

    Parameters
    ----------
    ns : iterable of int
        Batch sizes.
    workloads : mapping of label -> :class:`Workload`
    baseline : str, optional
        The label that ratios are taken against.
    t_final : float
        Simulated seconds per run.
    repeats : int
        Rounds (``>= 1``); the median is reported.
    seed, workers : int
        Seed of the initial conditions (and of the random streams of a perturbed workload);
        threads per run.

    Returns
    -------
    dict
        ``{label: {N: {"steps_per_s", "seconds", "compile_s", "workers", "times", "engine"}}}`` and,
        with a ``baseline``, ``"ratios": {label: {N: median over rounds of (label's rate / the
        baseline's rate in that round)}}`` for every other label.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}.")
    if not workloads:
        raise ValueError("interleaved_throughput needs at least one workload.")
    if baseline is not None and baseline not in workloads:
        raise ValueError(f"baseline {baseline!r} is not among the workloads ({', '.join(workloads)}).")
    out: dict = {label: {} for label in workloads}
    ratios: dict = {label: {} for label in workloads if label != baseline}
    for n in (int(n) for n in ns):
        runs = {}
        for label, work in workloads.items():
            run, report, steps = _runner(work, n, t_final=t_final, seed=seed, workers=workers)
            t0 = time.perf_counter()
            run()
            runs[label] = (run, report, steps, time.perf_counter() - t0)
        times: dict = {label: [] for label in workloads}
        for _ in range(repeats):
            for label, (run, *_) in runs.items():
                t0 = time.perf_counter()
                run()
                times[label].append(time.perf_counter() - t0)
        for label, (_, report, steps, compile_s) in runs.items():
            med = statistics.median(times[label])
            out[label][n] = {
                "steps_per_s": steps / med,
                "seconds": med,
                "compile_s": compile_s,
                "workers": min(max(1, int(workers)), n),
                "times": times[label],
                "engine": report.get("engine"),
            }
        if baseline is not None:
            base = times[baseline]
            for label in ratios:
                per_round = [b * runs[label][2] / (t * runs[baseline][2]) for t, b in zip(times[label], base)]
                ratios[label][n] = statistics.median(per_round)
    if baseline is not None:
        out["ratios"] = ratios
    return out


def batch_throughput(
    ns=(1, 100, 1000),
    *,
    t_final: float = 1.0,
    scenario: str = "paper-case2",
    repeats: int = 3,
    seed: int = 0,
    workers: int = 1,
    precision: str = "float64",
    engine: str = "auto",
    perturbed: bool = False,
    controller: str | None = None,
) -> dict:
    """Vehicle-steps per second of one :class:`Workload` per batch size ``N``
    (:func:`interleaved_throughput` with that workload alone).

    Returns ``{N: {"steps_per_s": ..., "seconds": ..., "compile_s": ..., "times": [...], "engine": ...}}``
    (``engine``: the one that ran).
    """
    work = Workload(scenario, controller, precision, engine, perturbed)
    res = interleaved_throughput(ns, {"run": work}, t_final=t_final, repeats=repeats, seed=seed, workers=workers)
    return res["run"]
