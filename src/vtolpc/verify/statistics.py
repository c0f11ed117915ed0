"""The statistics of a Monte Carlo verification: the Wilson score interval of a fraction and
the exact McNemar test of a paired comparison."""

from __future__ import annotations

import math

__all__ = ["wilson_interval", "mcnemar_p"]


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> list:
    """Wilson score interval ``[low, high]`` for ``k`` successes in ``n`` trials (95 % by default)."""
    if n <= 0:
        return [0.0, 1.0]
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return [max(0.0, centre - half), min(1.0, centre + half)]


def mcnemar_p(only_a: int, only_b: int) -> float:
    """Exact two-sided McNemar p-value for the discordant pairs (binomial test of only_a vs only_b)."""
    m = only_a + only_b
    if m == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(m, i) for i in range(k + 1)) / 2.0**m
    return min(1.0, 2.0 * tail)
