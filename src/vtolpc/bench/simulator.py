"""The simulator rows of ``vtolpc bench``: cold compile and steps per second of :func:`vtolpc.simulate`.

``compile_s``
    First call of :func:`vtolpc.simulate` (continuous) minus the median steady-state run, with
    JAX's in-memory caches cleared and the persistent compilation cache disabled (and the native
    engine's kernels built afresh, not taken from its disk cache): the cold cost of tracing,
    lowering and compiling the closed loop (``digital_compile_s`` the same for digital control).
``continuous_steps_per_s`` / ``digital_steps_per_s``
    ``n_steps / median wall time`` of :func:`vtolpc.simulate` after compilation (continuous
    control, and digital control), end to end (validation, the loop, the copy to NumPy and the
    divergence check), on the default engine (``*_engine``: native where it can run).
    ``*_xla_steps_per_s`` is the same call with ``engine="xla"`` (the baseline, same run;
    ``*_speedup_vs_xla`` the ratio) and ``*_kernel_steps_per_s`` times XLA's jitted scan alone.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import numpy as np

import vtolpc.engines as engines
from vtolpc.bench.timing import median_time
from vtolpc.cache import compilation_cache_disabled
from vtolpc.control.base import AbstractController
from vtolpc.model.vehicle import State, Vehicle, check_state
from vtolpc.sim.simulate import _run, simulate
from vtolpc.sim.spec import Timing

__all__ = ["simulator_rows", "SimulatorRows"]


class SimulatorRows(NamedTuple):
    """The rows, and what the baseline's rows need: the median run time (s) by control mode
    and the final position of the continuous run."""

    rows: dict
    run_s: dict
    final_x: np.ndarray


def simulator_rows(
    controller: AbstractController,
    plant: Vehicle,
    initial: State,
    timings: dict[str, Timing],
    repeats: int,
    say: Callable[[str], None],
) -> SimulatorRows:
    """Time :func:`vtolpc.simulate` cold and warm for each ``{"continuous": Timing, "digital": Timing}``."""
    initial = check_state(initial)  # as simulate() passes it, so the compiled scan is shared
    z0 = controller.initial_state(initial)

    def sim(timing: Timing, engine: str = "auto"):
        return simulate(controller, initial, timing, plant=plant, engine=engine)

    def kernel(timing: Timing) -> None:
        jax.block_until_ready(_run(controller, plant, initial, z0, timing))

    rows: dict = {}
    jax.clear_caches()
    engines.clear_loop_cache()
    first = {}
    with compilation_cache_disabled(), engines.build_cache_disabled():
        for control, timing in timings.items():
            say(f"compiling the {control} closed loop (persistent cache disabled) ...")
            t0 = time.perf_counter()
            traj = sim(timing)
            first[control] = time.perf_counter() - t0
            rows[f"{control}_engine"] = traj.meta["engine"]
            if control == "continuous":
                final_x = traj.x[-1]
    run_s = {}
    for control, timing in timings.items():
        say(f"timing {repeats} {control} runs of {timing.n_steps} steps ...")
        med, times = median_time(lambda: sim(timing), repeats)
        kmed, _ = median_time(lambda: kernel(timing), repeats)
        sim(timing, "xla")  # compile the baseline
        xmed, _ = median_time(lambda: sim(timing, "xla"), repeats)
        run_s[control] = med
        rows[f"{control}_run_s"] = med
        rows[f"{control}_run_s_all"] = times
        rows[f"{control}_steps_per_s"] = timing.n_steps / med
        rows[f"{control}_kernel_steps_per_s"] = timing.n_steps / kmed
        rows[f"{control}_xla_steps_per_s"] = timing.n_steps / xmed
        rows[f"{control}_speedup_vs_xla"] = xmed / med
        rows[f"{control}_first_call_s"] = first[control]
    rows["compile_s"] = max(first["continuous"] - run_s["continuous"], 0.0)
    rows["digital_compile_s"] = max(first["digital"] - run_s["digital"], 0.0)
    return SimulatorRows(rows, run_s, final_x)
