"""Benchmark of the simulator and the controller (the work behind ``vtolpc bench``, :mod:`vtolpc.cli.bench`).

:func:`run_benchmark` measures, on the paper's case 1 (30 s at ``dt = 1 ms`` by default):

``compile_s``
    First call of :func:`vtolpc.simulate` (continuous) minus the median steady-state run, with
    JAX's in-memory caches cleared and the persistent compilation cache disabled (and the native
    engine's kernels built afresh, not taken from its disk cache), i.e. the cold cost of tracing,
    lowering and compiling the closed loop.
``continuous_steps_per_s`` / ``digital_steps_per_s``
    ``n_steps / median wall time`` of :func:`vtolpc.simulate` after compilation (continuous
    control, and digital control at 1 kHz), end to end (validation, the loop, the copy to NumPy
    and the divergence check), on the default engine (``*_engine``: native where it can run).
    ``*_xla_steps_per_s`` is the same call with ``engine="xla"`` (the baseline, same run;
    ``*_speedup_vs_xla`` the ratio) and ``*_kernel_steps_per_s`` times XLA's jitted scan alone.
``controller_call_us``
    Median time of one jitted controller evaluation called from Python with NumPy inputs.
``export_call_ns``
    Median time of one call of the controller's float64 C export, timed in C
    (:mod:`vtolpc.deploy.export_bench`).
``baseline``
    An adaptive SciPy DOP853 integration (``rtol = atol = 1e-9``) of the same closed loop, with
    the feedback and rigid-body equations jitted and called from Python: the reference
    "adaptive SciPy integration" time, and speed-up ratios.
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

import vtolpc.engines as engines
from vtolpc import __version__
from vtolpc.cache import compilation_cache_disabled
from vtolpc.cli.benchmark_hybrid import HYBRID_ROWS, hybrid_ratios
from vtolpc.deploy.export_bench import export_call_row
from vtolpc.engines.toolchain import machine_isas, toolchain_record
from vtolpc.model.vehicle import State, check_state, rigid_body_rates
from vtolpc.scenarios.library import get_scenario
from vtolpc.sim.simulate import SimulationConfig, _run, simulate
from vtolpc.verify.throughput import Workload, interleaved_throughput

__all__ = ["run_benchmark", "TARGETS", "PERTURBED_SCENARIO", "TRACKING_SCENARIO"]

#: The scenario of the perturbed batch rows (``batch_perturbed``, ``batch_perturbed_xla`` and
#: their float32 pair ``batch_perturbed_float32``, ``batch_perturbed_float32_xla``).
PERTURBED_SCENARIO = "paper-case1-disturbed"
#: The scenario of the ``batch_observer`` row: the controller on the filters' estimates, no plant
#: disturbance (so the row measures what the sensors and the estimator cost).
OBSERVER_SCENARIO = "observer-mocap"

#: The scenario of the tracking batch row (``batch_tracking``: time as controller state, the reference by AD).
TRACKING_SCENARIO = "circle"

#: Performance targets recorded with every benchmark: (metric, comparison, value).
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


def _median_time(fn: Callable[[], object], repeats: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def _machine() -> dict:
    dev = jax.devices()[0]
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        usable = os.cpu_count() or 1
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor() or None,
        "cpu_count": os.cpu_count(),
        "cpu_usable": usable,
        "python": platform.python_version(),
        "jax_version": jax.__version__,
        "jaxlib_version": getattr(__import__("jaxlib"), "__version__", None),
        "numpy_version": np.__version__,
        "backend": jax.default_backend(),
        "device": str(dev),
        "device_kind": getattr(dev, "device_kind", None),
        "x64": bool(jax.config.jax_enable_x64),
    }


def _targets(result: dict) -> dict:
    out = {}
    for key, (op, bound) in TARGETS.items():
        value = result.get(key)
        met = None if value is None else (value >= bound if op == ">=" else value < bound)
        out[key] = {"target": f"{op} {bound:g}", "value": value, "met": met}
    return out


def _scipy_baseline(controller, plant, initial, z0, t_final, progress) -> dict:
    try:
        from scipy.integrate import solve_ivp
    except ImportError:
        return {"skipped": True, "note": "scipy is not installed (it is a test-only dependency); baseline skipped."}

    p = int(z0.shape[0])

    def field(y):
        x, v, R, w, z = y[0:3], y[3:6], y[6:15].reshape(3, 3), y[15:18], y[18 : 18 + p]
        out = controller(State(x, v, R, w), z)
        x_dot, v_dot, w_dot = rigid_body_rates(plant, State(x, v, R, w), out.thrust, out.torque)
        w_hat = jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        return jnp.concatenate([x_dot, v_dot, (R @ w_hat).reshape(9), w_dot, out.z_dot])

    rhs_jit = jax.jit(field)
    y0 = np.concatenate(
        [np.asarray(a, dtype=float).reshape(-1) for a in (initial.x, initial.v, initial.R, initial.w, z0)]
    )
    rhs_jit(y0).block_until_ready()  # compile outside the timing

    def rhs(t, y):
        return np.asarray(rhs_jit(y))

    progress(f"baseline: scipy DOP853 (rtol = atol = 1e-9), {t_final:g} s closed loop ...")
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, t_final), y0, method="DOP853", rtol=1e-9, atol=1e-9)
    elapsed = time.perf_counter() - t0
    if not sol.success:  # pragma: no cover - the closed loop is smooth and bounded
        return {"skipped": True, "note": f"scipy DOP853 failed: {sol.message}"}
    y_end = sol.y[:, -1]
    return {
        "method": "scipy.integrate.solve_ivp DOP853, rtol=1e-9, atol=1e-9, jitted closed-loop field",
        "scipy_dop853_s": elapsed,
        "nfev": int(sol.nfev),
        "n_accepted_steps": int(sol.t.size - 1),
        "us_per_field_eval": 1e6 * elapsed / max(int(sol.nfev), 1),
        "final_x": y_end[0:3].tolist(),
        "final_R_orthogonality_error": float(
            np.linalg.norm(y_end[6:15].reshape(3, 3).T @ y_end[6:15].reshape(3, 3) - np.eye(3))
        ),
    }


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
        Timed runs per simulator measurement (the median is reported), >= 1.
    t_final, dt, control_rate : float
        The workload: ``t_final`` seconds at plant step ``dt``; digital control at
        ``control_rate`` Hz. The defaults (30 s, 1 ms, 1 kHz) are the reported benchmark;
        shorter workloads are for tests.
    scenario : str
        The scenario simulated (default the paper's case 1).
    baseline : bool
        Also time the adaptive SciPy DOP853 reference integration.
    controller_calls : int
        Number of timed controller evaluations (the median is reported).
    batch_sizes : tuple of int
        Batch sizes ``N`` of the batched (vmapped) simulator, digital at 1 kHz with ``dt = 1 ms``
        and the full eq. (6) feedback every step, each run for ``batch_t_final`` seconds (``()``
        skips it); reported as ``batch``: ``[{"n", "vehicle_steps_per_s", "engine", ...}]`` (float64,
        the default engine: native where it can run), ``batch_float32`` (the same loop in float32,
        ``vtolpc verify --precision float32``) and ``batch_xla`` (float64 on XLA's vmapped scan, the
        baseline), with ``batch_float32_speedup`` and ``batch_speedup_vs_xla`` the ratios per ``N``
        measured in the same run; ``batch_perturbed`` and ``batch_perturbed_xla`` the same two
        float64 rows for :data:`PERTURBED_SCENARIO` (disturbances and sensor noise, random streams
        drawn in the loop), with ``batch_perturbed_speedup_vs_xla``, and in float32
        ``batch_perturbed_float32`` and ``batch_perturbed_float32_xla``, with
        ``batch_perturbed_float32_speedup_vs_xla``; ``batch_hybrid`` (and
        ``batch_hybrid_quaternion``) the ``batch`` row with a hybrid AC law, with
        ``batch_hybrid_ratio`` its throughput over the smooth law's (:mod:`vtolpc.cli.benchmark_hybrid`);
        ``batch_observer`` the native row for :data:`OBSERVER_SCENARIO` (sensors and filters in the
        loop), with ``batch_observer_vs_unperturbed`` its ratio to ``batch`` per ``N``; ``batch_tracking`` the
        default engine on :data:`TRACKING_SCENARIO` (a moving reference: time as controller state, the
        reference and its derivatives by AD in the loop), with ``batch_tracking_vs_setpoint`` its ratio
        to ``batch`` per ``N``; ``batch_isa`` the kernels' ISA and lane width, and on an
        AVX-512 machine the native rows again at the AVX2 width with the ratios. The rows of
        each group of :data:`BATCH_GROUPS` are timed in ``max(3, repeats)`` rounds
        (``batch_rounds``), each round running every row of the group once
        (:func:`vtolpc.verify.throughput.interleaved_throughput`), and every ratio is the median
        over the rounds of the ratio within a round (``batch_speedup_vs_xla`` the inverse of the
        XLA row's ratio to ``batch``): a slow stretch of a shared machine slows both sides.
    progress : callable, optional
        Receives human-readable progress messages (the CLI sends them to stderr).
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}.")
    say = progress or (lambda msg: None)
    sc = get_scenario(scenario)
    ctl = sc.build_controller()
    plant = sc.vehicle
    z0 = ctl.initial_integral_state()
    cont = SimulationConfig.make(t_final, dt, "continuous", None)
    digi = SimulationConfig.make(t_final, dt, "digital", control_rate)

    def sim(control, engine="auto"):
        rate = None if control == "continuous" else control_rate
        return simulate(
            ctl, sc.initial, plant=plant, t_final=t_final, dt=dt, control=control, control_rate=rate, engine=engine
        )

    initial = check_state(sc.initial)  # as simulate() passes it, so the compiled scan is shared

    def kernel(cfg):
        out = _run(ctl, plant, initial, z0, cfg.dt, n_steps=cfg.n_steps, substeps=cfg.substeps, control=cfg.control)
        jax.block_until_ready(out)

    result: dict = {
        "benchmark": "vtolpc simulator",
        "vtolpc_version": __version__,
        "workload": {
            "scenario": scenario,
            "t_final_s": t_final,
            "dt_s": dt,
            "n_steps": cont.n_steps,
            "digital_control_rate_hz": control_rate,
            "repeats": repeats,
            "default": bool(t_final == 30.0 and dt == 1e-3 and control_rate == 1000.0 and scenario == "paper-case1"),
        },
        "machine": _machine(),
    }

    # --- cold compile: empty in-memory caches, persistent cache off -------------------------
    jax.clear_caches()
    engines.clear_loop_cache()
    first = {}
    with compilation_cache_disabled(), engines.build_cache_disabled():
        for control in ("continuous", "digital"):
            say(f"compiling the {control} closed loop (persistent cache disabled) ...")
            t0 = time.perf_counter()
            traj = sim(control)
            first[control] = time.perf_counter() - t0
            result[f"{control}_engine"] = traj.meta["engine"]
            if control == "continuous":
                final_x = traj.x[-1]

    # --- steady-state runs ---------------------------------------------------------------
    timings = {}
    for control, cfg in (("continuous", cont), ("digital", digi)):
        say(f"timing {repeats} {control} runs of {cfg.n_steps} steps ...")
        med, times = _median_time(lambda: sim(control), repeats)
        kmed, _ = _median_time(lambda: kernel(cfg), repeats)
        sim(control, "xla")  # compile the baseline
        xmed, _ = _median_time(lambda: sim(control, "xla"), repeats)
        timings[control] = med
        result[f"{control}_run_s"] = med
        result[f"{control}_run_s_all"] = times
        result[f"{control}_steps_per_s"] = cfg.n_steps / med
        result[f"{control}_kernel_steps_per_s"] = cfg.n_steps / kmed
        result[f"{control}_xla_steps_per_s"] = cfg.n_steps / xmed
        result[f"{control}_speedup_vs_xla"] = xmed / med
        result[f"{control}_first_call_s"] = first[control]
    result["compile_s"] = max(first["continuous"] - timings["continuous"], 0.0)
    result["digital_compile_s"] = max(first["digital"] - timings["digital"], 0.0)

    # --- one controller evaluation from Python -------------------------------------------
    say(f"timing {controller_calls} controller calls from Python (vtolpc.compile_feedback) ...")
    from vtolpc.deploy.feedback import compile_feedback

    feedback = compile_feedback(ctl)
    rng = np.random.default_rng(0)
    args = [np.asarray(a, dtype=float) for a in sc.initial]
    feedback(*args)
    calls = []
    for _ in range(controller_calls):
        xs = (args[0] + 0.01 * rng.standard_normal(3), args[1], args[2], args[3])
        t0 = time.perf_counter_ns()
        feedback(*xs)  # returns NumPy values: the computation has finished
        calls.append(time.perf_counter_ns() - t0)
    # the same call through a plain jax.jit with array inputs and the full ControlOutput, for reference
    z = np.asarray(z0)
    ctl_jit = jax.jit(lambda x, v, R, w: ctl(State(x, v, R, w), z))
    jax.block_until_ready(ctl_jit(*args))
    plain = []
    for _ in range(min(controller_calls, 500)):
        t0 = time.perf_counter_ns()
        jax.block_until_ready(ctl_jit(*args))
        plain.append(time.perf_counter_ns() - t0)
    result["controller_call_plain_jit_us"] = statistics.median(plain) / 1e3
    result["controller_call_us"] = statistics.median(calls) / 1e3
    result["controller_call_us_p90"] = float(np.percentile(calls, 90)) / 1e3
    say("timing one call of the float64 C export (vtolpc export; clock_gettime in C) ...")
    result.update(export_call_row(ctl, sc.initial))

    # --- reference adaptive integration --------------------------------------------------
    if baseline:
        base = _scipy_baseline(ctl, plant, sc.initial, z0, t_final, say)
        if not base.get("skipped"):
            s = base["scipy_dop853_s"]
            base["speedup_vs_scipy"] = s / timings["continuous"]
            base["digital_speedup_vs_scipy"] = s / timings["digital"]
            base["final_x_difference_m"] = float(np.linalg.norm(np.asarray(base["final_x"]) - final_x))
            result["speedup_vs_scipy"] = base["speedup_vs_scipy"]
        result["baseline"] = base
    else:
        result["baseline"] = {"skipped": True, "note": "baseline disabled (--no-baseline)."}

    # --- batched simulator (vtolpc verify) --------------------------------------------------
    if batch_sizes:
        result.update(_batch_section(tuple(batch_sizes), batch_t_final, max(3, repeats), say))

    result["targets"] = _targets(result)
    say("done.")
    return _finite(result)


#: The batch rows, in groups timed in the same rounds (:func:`vtolpc.verify.throughput.interleaved_throughput`):
#: ``(baseline row, {row: workload})``; every ratio of the bench is within one group.
BATCH_GROUPS = (
    (
        "batch",
        {
            "batch": Workload(),
            "batch_float32": Workload(precision="float32"),
            "batch_xla": Workload(engine="xla"),
            "batch_tracking": Workload(TRACKING_SCENARIO),
            "batch_observer": Workload(OBSERVER_SCENARIO, perturbed=True),
            **{row: Workload(controller=name) for row, name in HYBRID_ROWS.items()},
        },
    ),
    (
        "batch_perturbed_xla",
        {
            "batch_perturbed": Workload(PERTURBED_SCENARIO, perturbed=True),
            "batch_perturbed_xla": Workload(PERTURBED_SCENARIO, engine="xla", perturbed=True),
        },
    ),
    (
        "batch_perturbed_float32_xla",
        {
            "batch_perturbed_float32": Workload(PERTURBED_SCENARIO, precision="float32", perturbed=True),
            "batch_perturbed_float32_xla": Workload(
                PERTURBED_SCENARIO, precision="float32", engine="xla", perturbed=True
            ),
        },
    ),
)


def _rows(per_n: dict) -> list[dict]:
    return [
        {
            "n": int(n),
            "vehicle_steps_per_s": r["steps_per_s"],
            "seconds": r["seconds"],
            "times": r["times"],
            "compile_s": r["compile_s"],
            "engine": r["engine"],
        }
        for n, r in per_n.items()
    ]


def _batch_section(batch_sizes: tuple, t_final: float, rounds: int, say) -> dict:
    """The ``batch*`` rows and their ratios (:func:`run_benchmark`), each group of
    :data:`BATCH_GROUPS` timed in ``rounds`` rounds."""
    from vtolpc.verify.run import default_workers

    workers = default_workers()
    out: dict = {"batch_workers": workers, "batch_rounds": rounds}
    ratios: dict = {}
    for baseline, works in BATCH_GROUPS:
        say(f"timing {', '.join(works)} for N = {list(batch_sizes)} in {rounds} rounds ({workers} worker threads) ...")
        res = interleaved_throughput(
            batch_sizes, works, baseline=baseline, t_final=t_final, repeats=rounds, workers=workers
        )
        out.update({row: _rows(res[row]) for row in works})
        ratios.update(res["ratios"])
    text = lambda per_n: {str(n): r for n, r in per_n.items()}  # noqa: E731
    for key in ("batch", "batch_float32"):
        big = [b["vehicle_steps_per_s"] for b in out[key] if b["n"] >= 1000]
        if big:
            out[f"{key}_vehicle_steps_per_s_at_1000"] = max(big)
    out["batch_float32_speedup"] = text(ratios["batch_float32"])
    # the default engine (native where it runs) against XLA's vmapped scan, in the same rounds
    out["batch_speedup_vs_xla"] = {str(n): 1.0 / r for n, r in ratios["batch_xla"].items()}
    for key in ("batch_perturbed", "batch_perturbed_float32"):
        out[f"{key}_speedup_vs_xla"] = text(ratios[key])
    out["batch_observer_vs_unperturbed"] = text(ratios["batch_observer"])
    out["batch_observer_fraction_of_unperturbed"] = ratios["batch_observer"][max(batch_sizes)]
    out["batch_tracking_vs_setpoint"] = text(ratios["batch_tracking"])
    out.update(hybrid_ratios(ratios))
    out["batch_isa"] = _batch_isa(batch_sizes, t_final, rounds, workers, say)
    return out


def _batch_isa(batch_sizes, t_final, rounds, workers, say) -> dict:
    """The native batch rows at the machine's own kernel width and, on an AVX-512 machine, at
    the AVX2 width, each precision's pair timed in the same rounds:
    ``{"isa", "lanes", "own": {"batch": [...], "batch_float32": [...]}, "avx2": {...},
    "ratio_vs_avx2": {"batch": {N: ratio}, "batch_float32": {N: ratio}}}`` (the ratio: the median
    over the rounds of the own width's vehicle-steps per second over the AVX2 width's)."""
    rec = toolchain_record()
    out: dict = {"isa": rec["isa"], "lanes": rec["lanes"]}
    if rec["isa"] != "avx512" or "avx2" not in machine_isas():
        out["note"] = f"the kernels are {rec['isa']}: no narrower width to compare with"
        return out
    out["own"], out["avx2"], out["ratio_vs_avx2"] = {}, {}, {}
    for key, precision in (("batch", "float64"), ("batch_float32", "float32")):
        say(f"timing the {precision} batch at the AVX-512 and the AVX2 width in {rounds} rounds ...")
        works = {"own": Workload(precision=precision), "avx2": Workload(precision=precision, isa="avx2")}
        res = interleaved_throughput(
            batch_sizes, works, baseline="avx2", t_final=t_final, repeats=rounds, workers=workers
        )
        out["own"][key], out["avx2"][key] = _rows(res["own"]), _rows(res["avx2"])
        out["ratio_vs_avx2"][key] = {str(n): r for n, r in res["ratios"]["own"].items()}
    return out


def _finite(obj):
    """Replace NaN/inf by None so that the result is strict JSON."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run_benchmark(progress=lambda m: print(m, file=sys.stderr)), indent=2))
