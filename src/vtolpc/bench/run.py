"""``run_benchmark``: every row of ``vtolpc bench`` on the paper's case 1, with the targets.

The workload is the paper's case 1 for 30 s at ``dt = 1 ms`` (digital control at 1 kHz) by
default; shorter workloads are for tests and are marked ``"default": false`` in the result.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import version

import numpy as np

from vtolpc.bench.baseline import scipy_baseline
from vtolpc.bench.batch import batch_rows
from vtolpc.bench.controller import controller_call_rows, export_call_row
from vtolpc.bench.simulator import simulator_rows
from vtolpc.bench.timing import machine_record, strict_json
from vtolpc.scenarios.library import get_scenario
from vtolpc.sim.spec import Timing

__all__ = ["run_benchmark", "TARGETS", "targets"]

#: Performance targets recorded with every benchmark: metric -> (comparison, value).
TARGETS = {
    "continuous_steps_per_s": (">=", 100_000.0),
    "digital_steps_per_s": (">=", 200_000.0),
    "compile_s": ("<", 5.0),
    "controller_call_us": ("<", 50.0),
    "export_call_ns": ("<", 2_000.0),
    "batch_vehicle_steps_per_s_at_1000": (">=", 3_000_000.0),
    "batch_float32_vehicle_steps_per_s_at_1000": (">=", 3_000_000.0),
    "batch_hybrid_ratio_at_1000": (">=", 0.8),
    "batch_observer_fraction_of_unperturbed": (">=", 0.5),
}


def targets(result: dict) -> dict:
    """Each of :data:`TARGETS` with the measured value and whether it is met (``None``: not measured)."""
    out = {}
    for key, (op, bound) in TARGETS.items():
        value = result.get(key)
        met = None if value is None else (value >= bound if op == ">=" else value < bound)
        out[key] = {"target": f"{op} {bound:g}", "value": value, "met": met}
    return out


def run_benchmark(
    repeats: int = 5,
    *,
    t_final: float = 30.0,
    dt: float = 1e-3,
    control_rate: float = 1000.0,
    scenario: str = "paper-case1",
    baseline: bool = True,
    controller_calls: int = 2000,
    batch_sizes: tuple = (1, 100, 1000, 10000),
    batch_t_final: float = 1.0,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Run the benchmark and return its results as a JSON-serialisable dict.

    Parameters
    ----------
    repeats : int
        Timed runs per simulator measurement (the median is reported), >= 1; the batch rows are
        timed in ``max(3, repeats)`` rounds (``batch_rounds``).
    t_final, dt, control_rate : float
        The workload: ``t_final`` seconds at plant step ``dt``; digital control at
        ``control_rate`` Hz.
    scenario : str
        The scenario simulated (default the paper's case 1).
    baseline : bool
        Also time the adaptive SciPy DOP853 reference integration (:mod:`vtolpc.bench.baseline`).
    controller_calls : int
        Number of timed controller evaluations (the median is reported).
    batch_sizes : tuple of int
        Batch sizes ``N`` of the batch rows (:mod:`vtolpc.bench.batch`), each run for
        ``batch_t_final`` seconds; ``()`` skips them.
    progress : callable, optional
        Receives human-readable progress messages (the CLI sends them to stderr).

    Returns
    -------
    dict
        The rows of :mod:`vtolpc.bench.simulator`, :mod:`vtolpc.bench.controller`,
        :mod:`vtolpc.bench.baseline` (``baseline``) and :mod:`vtolpc.bench.batch`, the workload,
        the machine and ``targets`` (:func:`targets`); NaN and infinities as ``None``.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}.")
    say = progress or (lambda msg: None)
    sc = get_scenario(scenario)
    ctl = sc.build_controller()
    timings = {
        "continuous": Timing(t_final, dt, "continuous", None),
        "digital": Timing(t_final, dt, "digital", control_rate),
    }
    default = t_final == 30.0 and dt == 1e-3 and control_rate == 1000.0 and scenario == "paper-case1"
    result: dict = {
        "benchmark": "vtolpc simulator",
        "vtolpc_version": version("vtolpc"),
        "workload": {
            "scenario": scenario,
            "t_final_s": t_final,
            "dt_s": dt,
            "n_steps": timings["continuous"].n_steps,
            "digital_control_rate_hz": control_rate,
            "repeats": repeats,
            "default": bool(default),
        },
        "machine": machine_record(),
    }
    sim = simulator_rows(ctl, sc.vehicle, sc.initial, timings, repeats, say)
    result.update(sim.rows)

    say(f"timing {controller_calls} controller calls from Python (vtolpc.compile_feedback) ...")
    result.update(controller_call_rows(ctl, sc.initial, controller_calls))
    say("timing one call of the float64 C export (vtolpc export; clock_gettime in C) ...")
    result.update(export_call_row(ctl, sc.initial))

    if baseline:
        base = scipy_baseline(ctl, sc.vehicle, sc.initial, t_final, say)
        if not base.get("skipped"):
            s = base["scipy_dop853_s"]
            base["speedup_vs_scipy"] = s / sim.run_s["continuous"]
            base["digital_speedup_vs_scipy"] = s / sim.run_s["digital"]
            base["final_x_difference_m"] = float(np.linalg.norm(np.asarray(base["final_x"]) - sim.final_x))
            result["speedup_vs_scipy"] = base["speedup_vs_scipy"]
        result["baseline"] = base
    else:
        result["baseline"] = {"skipped": True, "note": "baseline disabled (--no-baseline)."}

    if batch_sizes:
        result.update(batch_rows(tuple(batch_sizes), batch_t_final, max(3, repeats), say))

    result["targets"] = targets(result)
    say("done.")
    return strict_json(result)
