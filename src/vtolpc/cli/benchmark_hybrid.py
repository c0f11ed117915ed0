"""The ``batch_hybrid`` rows of ``vtolpc bench``: the batched simulator with a hybrid AC law.

The same workload as the ``batch`` row (:class:`vtolpc.verify.throughput.Workload`: digital
control at 1 kHz, ``dt = 1 ms``, on the default engine) with the paper's modules but the attitude
stabiliser replaced by a hybrid law (registered controllers ``synergistic-ac`` and
``hysteretic-ac``), timed in the same rounds as the smooth law's row, and the ratio of its
vehicle-steps per second to the smooth law's (the median of the ratios within each round). A
hybrid law costs its jump map once per sample (the potentials or the lift at the attitude error)
and a slightly dearer torque.
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["HYBRID_ROWS", "hybrid_ratios"]

#: Bench row -> registered hybrid controller.
HYBRID_ROWS = {"batch_hybrid": "synergistic-ac", "batch_hybrid_quaternion": "hysteretic-ac"}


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
