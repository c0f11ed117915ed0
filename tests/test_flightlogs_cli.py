"""``vtolpc replay`` / ``refly`` on the shipped flight logs: the table it writes, and bad input as one line."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from _cli_support import assert_one_line_error, cache_dir, invoke  # noqa: F401  (cache_dir: an autouse fixture)

DATA = Path(__file__).parent / "data" / "flightlogs"
LOG204 = DATA / "crazyflie-lee" / "logs" / "log204"
LOG145 = DATA / "crazyflie-lee" / "logs" / "log145"
INFO145 = DATA / "crazyflie-lee" / "info" / "info145.yaml"
ULOG = DATA / "px4-ulog" / "sample_log_small_trimmed.ulg"


@pytest.mark.slow
def test_replay_writes_the_firmware_comparison(tmp_path):
    """log145 (the older ``thrustSi`` spelling; a logged thrust 30 % below the info file's weight,
    the position integral gathered before the log): the replayed thrust in the table within 0.6 %
    of the mean logged thrust RMS (measured 0.38 %; 0.27 % of hover, 30.6 % with the integrals
    from zero)."""
    res = invoke("replay", LOG145, "--info", INFO145, "--out-dir", tmp_path, "--no-plot")
    assert res.exit_code == 0, res.output
    assert "fitted mass" in res.stdout
    rows = list(csv.DictReader((tmp_path / "log145-lee-firmware-replay.csv").open()))
    thrust = np.array([float(r["thrust"]) for r in rows])
    logged = np.array([float(r["thrust_logged"]) for r in rows])
    assert np.sqrt(np.mean((thrust - logged) ** 2)) / (np.mean(logged)) < 0.006


@pytest.mark.parametrize(
    "args, words",
    [
        (("replay", LOG204), ("--info INFO.yaml",)),
        (("replay", LOG204, "--controller", "nope"), ("--controller 'nope'", "lee-firmware")),
        (("replay", ULOG, "--controller", "paper"), ("vehicle_local_position_setpoint.x",)),
        (("refly", Path(__file__), "--controller", "paper"), ("not a flight log",)),
        (("replay", Path("/nonexistent/log")), ("cannot be read",)),
        (("replay", LOG204, "--mass", "-1", "--controller", "paper"), ("--mass",)),
    ],
)
def test_bad_input_is_one_line(args, words):
    assert_one_line_error(invoke(*args), 2, *words)


def test_crc_mismatch_is_a_warning_naming_the_bytes(tmp_path):
    data = bytearray(LOG204.read_bytes())
    data[-1] ^= 0x01  # the stored CRC itself
    bad = tmp_path / "log204"
    bad.write_bytes(bytes(data))
    res = invoke("replay", bad)  # read with a warning, then refused: lee-firmware needs --info
    assert res.exit_code == 2
    warning, error = res.stderr.strip().splitlines()
    assert warning.startswith("vtolpc: warning:") and "CRC mismatch" in warning
    assert f"bytes {len(data) - 4}..{len(data) - 1}" in warning
    assert error.startswith("vtolpc: error:")
