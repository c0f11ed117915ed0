"""The ``batch_hybrid`` rows of ``vtolpc bench``: the batched simulator with a hybrid AC law.

The same measurement as the ``batch`` row (:func:`vtolpc.verify.run.batch_throughput`: digital
control at 1 kHz, ``dt = 1 ms``, on the default engine) with the paper's modules but the attitude
stabiliser replaced by a hybrid law (registered controllers ``synergistic-ac`` and
``hysteretic-ac``), and the ratio of its vehicle-steps per second to the smooth law's, measured in
the same run. A hybrid law costs its jump map once per sample (the reference without its
derivatives, the potentials or the lift) and a slightly dearer torque.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["HYBRID_ROWS", "hybrid_rows"]

#: Bench row -> registered hybrid controller.
HYBRID_ROWS = {"batch_hybrid": "synergistic-ac", "batch_hybrid_quaternion": "hysteretic-ac"}


def hybrid_rows(smooth: list[dict], measure: Callable[[str], list[dict]]) -> dict:
    """The hybrid rows and their ratios to the smooth ``batch`` row ``smooth``.

    ``measure(name)`` returns the rows (``{"n", "vehicle_steps_per_s", ...}`` per batch size) of the
    registered controller ``name``. Returns ``{row: rows}``, ``{row}_ratio: {N: ratio}`` and
    ``batch_hybrid_ratio_at_1000``, the smaller ratio of the two laws at the largest ``N >= 1000``
    (``None`` without such an ``N``).
    """
    base = {b["n"]: b["vehicle_steps_per_s"] for b in smooth}
    out: dict = {}
    worst = []
    for row, name in HYBRID_ROWS.items():
        rows = measure(name)
        ratios = {b["n"]: b["vehicle_steps_per_s"] / base[b["n"]] for b in rows if b["n"] in base}
        out[row] = rows
        out[f"{row}_ratio"] = {str(n): r for n, r in ratios.items()}
        big = [n for n in ratios if n >= 1000]
        if big:
            worst.append(ratios[max(big)])
    out["batch_hybrid_ratio_at_1000"] = min(worst) if worst else None
    return out
