"""The batch rows of ``vtolpc bench``: the batched simulator of ``vtolpc verify`` against XLA.

Every row flies :class:`vtolpc.verify.throughput.Workload` (digital control at 1 kHz,
``dt = 1 ms``, the full eq. (6) feedback every step) for batch sizes ``N``; the rows of each group
of :data:`BATCH_GROUPS` are timed in the same rounds, each round running every row of the group
once (:func:`vtolpc.verify.throughput.interleaved_throughput`), and every ratio is the median over
the rounds of the ratio within a round, so a slow stretch of a shared machine slows both sides.

``batch``, ``batch_float32``, ``batch_xla``
    float64 and float32 on the default engine (native where it can run; ``vtolpc verify
    --precision float32``), and float64 on XLA's vmapped scan (the baseline):
    ``batch_float32_speedup`` and ``batch_speedup_vs_xla`` per ``N``.
``batch_perturbed``, ``batch_perturbed_xla`` (and ``_float32``)
    :data:`PERTURBED_SCENARIO` (disturbances and sensor noise, random streams drawn in the loop),
    with ``batch_perturbed_speedup_vs_xla``.
``batch_hybrid``, ``batch_hybrid_quaternion``
    The ``batch`` workload with a hybrid attitude law (:data:`HYBRID_ROWS`) and its throughput
    over the smooth law's, ``batch_hybrid_ratio``: a hybrid law costs its jump map once per sample
    (the potentials or the lift at the attitude error) and a slightly dearer torque.
``batch_observer``
    :data:`OBSERVER_SCENARIO` (sensors and filters in the loop), ``batch_observer_vs_unperturbed``.
``batch_tracking``
    :data:`TRACKING_SCENARIO` (a moving reference: time in the controller state, the reference
    and its derivatives by AD in the loop), ``batch_tracking_vs_setpoint``.
``batch_isa``
    The kernels' ISA and lane width and, on an AVX-512 machine, the native rows again at the AVX2
    width with the ratios.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from vtolpc.engines.toolchain import machine_isas, toolchain_record
from vtolpc.verify.throughput import Workload, interleaved_throughput

__all__ = [
    "BATCH_GROUPS",
    "HYBRID_ROWS",
    "OBSERVER_SCENARIO",
    "PERTURBED_SCENARIO",
    "TRACKING_SCENARIO",
    "batch_rows",
    "hybrid_ratios",
]

#: The scenario of the perturbed rows (``batch_perturbed*``).
PERTURBED_SCENARIO = "paper-case1-disturbed"
#: The scenario of ``batch_observer``: the controller on the filters' estimates, no plant
#: disturbance (so the row measures what the sensors and the estimator cost).
OBSERVER_SCENARIO = "observer-mocap"
#: The scenario of ``batch_tracking``.
TRACKING_SCENARIO = "circle"
#: Bench row -> registered hybrid controller.
HYBRID_ROWS = {"batch_hybrid": "synergistic-ac", "batch_hybrid_quaternion": "hysteretic-ac"}

#: The rows in groups timed in the same rounds: ``(baseline row, {row: workload})``; every ratio
#: of the bench is within one group.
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


def hybrid_ratios(ratios: Mapping[str, Mapping[int, float]]) -> dict:
    """The hybrid rows' ratios to the smooth ``batch`` row.

    ``ratios[row][N]`` is the ratio of the row ``row`` (each of :data:`HYBRID_ROWS`) to the smooth
    law's row at batch size ``N``. Returns ``{row}_ratio: {"N": ratio}`` for each row and
    ``batch_hybrid_ratio_at_1000``, the smaller ratio of the two laws at the largest ``N >= 1000``
    (``None`` without such an ``N``).
    """
    out: dict = {}
    worst = []
    for row in HYBRID_ROWS:
        per_n = ratios[row]
        out[f"{row}_ratio"] = {str(n): r for n, r in per_n.items()}
        big = [n for n in per_n if n >= 1000]
        if big:
            worst.append(per_n[max(big)])
    out["batch_hybrid_ratio_at_1000"] = min(worst) if worst else None
    return out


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


def _by_n(per_n: Mapping) -> dict:
    return {str(n): r for n, r in per_n.items()}


def batch_rows(batch_sizes: tuple, t_final: float, rounds: int, say: Callable[[str], None]) -> dict:
    """The ``batch*`` rows and their ratios, each group of :data:`BATCH_GROUPS` timed in ``rounds`` rounds."""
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
    for key in ("batch", "batch_float32"):
        big = [b["vehicle_steps_per_s"] for b in out[key] if b["n"] >= 1000]
        if big:
            out[f"{key}_vehicle_steps_per_s_at_1000"] = max(big)
    out["batch_float32_speedup"] = _by_n(ratios["batch_float32"])
    # the default engine (native where it runs) against XLA's vmapped scan, in the same rounds
    out["batch_speedup_vs_xla"] = {str(n): 1.0 / r for n, r in ratios["batch_xla"].items()}
    for key in ("batch_perturbed", "batch_perturbed_float32"):
        out[f"{key}_speedup_vs_xla"] = _by_n(ratios[key])
    out["batch_observer_vs_unperturbed"] = _by_n(ratios["batch_observer"])
    out["batch_observer_fraction_of_unperturbed"] = ratios["batch_observer"][max(batch_sizes)]
    out["batch_tracking_vs_setpoint"] = _by_n(ratios["batch_tracking"])
    out.update(hybrid_ratios(ratios))
    out["batch_isa"] = _isa_rows(batch_sizes, t_final, rounds, workers, say)
    return out


def _isa_rows(batch_sizes, t_final, rounds, workers, say) -> dict:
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
        out["ratio_vs_avx2"][key] = _by_n(res["ratios"]["own"])
    return out
