"""Real flights: Crazyflie SD-card logs and PX4 ULog files read into one :class:`FlightLog`, replayed
through any controller (open loop, on the logged states) and re-flown in simulation.

See ``docs/how-to/flight-logs.md``: the formats, the frame conversion (e3 down), the firmware's Lee
controller and the measured agreement on six real Crazyflie flights.
"""

from vtolpc.flightlogs.crazyflie import decode, encode, load_crazyflie, read_crazyflie
from vtolpc.flightlogs.errors import FlightLogError, FlightLogWarning
from vtolpc.flightlogs.info import LeeGains, lee_gains
from vtolpc.flightlogs.load import load_flight_log
from vtolpc.flightlogs.log import FlightLog
from vtolpc.flightlogs.px4 import load_px4

__all__ = [
    "FlightLog",
    "FlightLogError",
    "FlightLogWarning",
    "LeeGains",
    "decode",
    "encode",
    "lee_gains",
    "load_crazyflie",
    "load_flight_log",
    "load_px4",
    "read_crazyflie",
]
