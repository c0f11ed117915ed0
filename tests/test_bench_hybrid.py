"""The ``batch_hybrid`` bench rows: ratios to the smooth law's row, the worst law at the largest N."""

from __future__ import annotations

from vtolpc.cli.benchmark import TARGETS
from vtolpc.cli.benchmark_hybrid import HYBRID_ROWS, hybrid_rows


def test_ratios_are_per_batch_size_and_the_target_takes_the_worse_law():
    smooth = [{"n": 100, "vehicle_steps_per_s": 2.0e6}, {"n": 1000, "vehicle_steps_per_s": 4.0e6}]
    speed = {"synergistic-ac": 0.5, "hysteretic-ac": 0.9}  # fractions of the smooth law's throughput
    asked = []

    def measure(name):
        asked.append(name)
        return [{"n": b["n"], "vehicle_steps_per_s": speed[name] * b["vehicle_steps_per_s"]} for b in smooth]

    out = hybrid_rows(smooth, measure)
    assert sorted(asked) == sorted(HYBRID_ROWS.values())
    assert out["batch_hybrid_ratio"] == {"100": 0.5, "1000": 0.5}
    assert out["batch_hybrid_quaternion_ratio"] == {"100": 0.9, "1000": 0.9}
    assert out["batch_hybrid_ratio_at_1000"] == 0.5
    assert TARGETS["batch_hybrid_ratio_at_1000"] == (">=", 0.8)


def test_no_large_batch_gives_no_target_value():
    smooth = [{"n": 10, "vehicle_steps_per_s": 1.0}]
    out = hybrid_rows(smooth, lambda name: [{"n": 10, "vehicle_steps_per_s": 1.0}])
    assert out["batch_hybrid_ratio_at_1000"] is None
