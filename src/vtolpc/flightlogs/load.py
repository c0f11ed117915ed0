"""Open a flight log of either format, chosen by its first bytes."""

from __future__ import annotations

from pathlib import Path

from vtolpc.flightlogs.crazyflie import MAGIC, load_crazyflie
from vtolpc.flightlogs.errors import FlightLogError
from vtolpc.flightlogs.log import FlightLog
from vtolpc.flightlogs.px4 import load_px4

__all__ = ["load_flight_log", "ULOG_MAGIC"]

ULOG_MAGIC = b"ULog"


def load_flight_log(path) -> FlightLog:
    """The :class:`FlightLog` of a Crazyflie SD-card log (first byte ``0xBC``) or a PX4 ULog file
    (first bytes ``ULog``)."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            head = fh.read(4)
    except OSError as exc:
        raise FlightLogError(f"{path}: cannot be read: {exc.strerror or exc}.") from None
    if head[:1] == bytes([MAGIC]):
        return load_crazyflie(path)
    if head == ULOG_MAGIC:
        return load_px4(path)
    got = head.hex() or "nothing (an empty file)"
    raise FlightLogError(
        f"{path}: not a flight log: it starts with {got}, not the Crazyflie magic number 0x{MAGIC:02x} "
        f"nor the PX4 ULog header {ULOG_MAGIC.hex()} ('ULog')."
    )
