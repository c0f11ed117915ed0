"""The rows of ``vtolpc bench`` (:mod:`vtolpc.bench`): the hybrid rows' ratios to the smooth law's
row (the worst law at the largest N) and the targets' verdicts. The schema of a whole run is
``test_cli.py``'s."""

from __future__ import annotations

from vtolpc.bench.batch import HYBRID_ROWS, hybrid_ratios
from vtolpc.bench.run import TARGETS, targets


def test_ratios_are_per_batch_size_and_the_target_takes_the_worse_law_at_the_largest_batch():
    ratios = {
        "batch_hybrid": {100: 0.5, 1000: 0.7, 10000: 0.85},
        "batch_hybrid_quaternion": {100: 0.9, 1000: 0.9, 10000: 0.81},
    }
    assert set(ratios) == set(HYBRID_ROWS)
    out = hybrid_ratios(ratios)
    assert out["batch_hybrid_ratio"] == {"100": 0.5, "1000": 0.7, "10000": 0.85}
    assert out["batch_hybrid_quaternion_ratio"] == {"100": 0.9, "1000": 0.9, "10000": 0.81}
    assert out["batch_hybrid_ratio_at_1000"] == 0.81  # N = 10,000 decides, not the worse N = 1,000
    assert TARGETS["batch_hybrid_ratio_at_1000"] == (">=", 0.8)


def test_no_large_batch_gives_no_target_value():
    out = hybrid_ratios({row: {10: 1.0} for row in HYBRID_ROWS})
    assert out["batch_hybrid_ratio_at_1000"] is None


def test_targets_say_met_missed_or_not_measured():
    t = targets({"continuous_steps_per_s": 2e5, "digital_steps_per_s": 1e5, "compile_s": 1.0})
    assert t["continuous_steps_per_s"] == {"target": ">= 100000", "value": 2e5, "met": True}
    assert t["digital_steps_per_s"]["met"] is False
    assert t["compile_s"]["met"] is True and t["controller_call_us"]["met"] is None
    assert set(t) == set(TARGETS)
