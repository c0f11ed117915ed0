"""Analyses of closed-loop runs: metrics, position laws side by side, controller comparisons.

Settling time and peak tilt of a run; the paper's sample position laws (Sec. VI-A, eqs. 9-11)
flown on one scenario next to their hover analysis (whether a law holds hover under a mass error,
and with what offset); and every registered controller (compositions by eq. (6) and baselines)
flown on every scenario, tabulated.
"""

from __future__ import annotations

from vtolpc.analysis.comparison import (
    METRIC_COLUMNS,
    ComparisonResult,
    build_comparison_controller,
    compare,
    comparison_metrics,
    comparison_perturbations,
    comparison_table,
    write_comparison,
)
from vtolpc.analysis.laws import (
    compare_position_laws,
    position_law_metrics,
    simulate_position_laws,
)
from vtolpc.analysis.metrics import (
    peak_tilt_deg,
    settling_time,
    tilt_deg,
)

__all__ = [
    "settling_time",
    "tilt_deg",
    "peak_tilt_deg",
    "simulate_position_laws",
    "position_law_metrics",
    "compare_position_laws",
    "build_comparison_controller",
    "comparison_metrics",
    "comparison_perturbations",
    "compare",
    "ComparisonResult",
    "write_comparison",
    "comparison_table",
    "METRIC_COLUMNS",
]
