"""``vtolpc saddles``: its help, and bad input refused before anything is simulated.

The Monte Carlo itself (:func:`vtolpc.verify.saddles.saddle_escape`) is measured, not tested here:
its sampler is checked against the geodesic distance it promises.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _cli_support import assert_one_line_error, cache_dir, invoke  # noqa: F401  (fixture)
from vtolpc.verify.saddles import SADDLES, near_saddle_attitudes


def test_help():
    result = invoke("saddles", "--help")
    assert result.exit_code == 0 and "Usage" in result.stdout


@pytest.mark.parametrize(
    "args, words",
    [
        (["--samples", "0"], ["--samples", "positive"]),
        (["--radius-deg", "-1"], ["--radius-deg", "> 0"]),
        (["--radius-deg", "175"], ["--radius-deg 175", "--leave-deg"]),
        (["--t-escape", "0.0005"], ["--t-escape", "1 ms"]),
        (["--controller", "nope"], ["unknown controller 'nope'"]),
        (["no-such-scenario"], ["unknown scenario"]),
        (["--engine", "gpu"], ["--engine"]),
        (["--seed", "-3"], ["--seed"]),
    ],
)
def test_bad_input_is_one_line(args, words, tmp_path):
    assert_one_line_error(invoke("saddles", *args, "--out", tmp_path / "s"), 2, *words)


@settings(max_examples=10)
@given(st.integers(0, 2**31 - 1), st.sampled_from(list(SADDLES)), st.floats(0.1, 5.0))
def test_near_saddle_attitudes_lie_in_the_ball(seed, saddle, radius):
    center = SADDLES[saddle]
    R = near_saddle_attitudes(center, 16, radius, np.random.default_rng(seed))
    rel = np.swapaxes(R, -1, -2) @ center
    angle = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert np.all(angle <= radius + 1e-9)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
