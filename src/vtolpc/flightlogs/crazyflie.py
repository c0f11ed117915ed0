r"""The Crazyflie SD-card log format: a decoder (with its CRC check) and an encoder.

The format, as the Crazyflie's ``usddeck`` writes it (all little-endian):

* byte 0: the magic number ``0xBC``; then ``uint16`` version (1 or 2) and ``uint16`` number of
  event types;
* each event type: ``uint16`` id, a NUL-terminated name, ``uint16`` number of variables, then each
  variable as a NUL-terminated ``name(T)`` whose ``T`` is a Python :mod:`struct` code
  (``f`` float32, ``h`` int16, ``i`` int32, ...);
* records up to the last 4 bytes: ``uint16`` event id, a timestamp (``uint32`` milliseconds in
  version 1, ``uint64`` microseconds in version 2), then the event's variables packed in order;
* the last 4 bytes: the CRC-32 (zlib's) of everything before them, ``uint32``.

:func:`decode` parses bytes into :class:`CrazyflieRecording` (raw units, the firmware's frame);
:func:`encode` writes one back (the round trip is exact). :func:`read_crazyflie` reads a file.
"""

from __future__ import annotations

import struct
import warnings
import zlib
from pathlib import Path
from typing import NamedTuple

import numpy as np

from vtolpc.flightlogs.errors import FlightLogError, FlightLogWarning
from vtolpc.flightlogs.frames import rotation_from_rpy_z_up, vector_from_z_up
from vtolpc.flightlogs.log import FlightLog

__all__ = [
    "MAGIC",
    "THRUST_NAMES",
    "CrazyflieEvent",
    "CrazyflieRecording",
    "decode",
    "encode",
    "read_crazyflie",
    "flight_log",
    "load_crazyflie",
]

MAGIC = 0xBC
_TIMESTAMP = {1: ("I", 1e-3), 2: ("Q", 1e-6)}  # version -> (struct code, seconds per tick)


class CrazyflieEvent(NamedTuple):
    """The records of one event type.

    Attributes
    ----------
    event_id : int
    name : str
    variables : tuple of str
        Variable names without the type suffix (``"ctrlLee.thrustSI"``).
    types : str
        One :mod:`struct` code per variable.
    ticks : (n,) int
        Raw timestamps (ms in version 1, us in version 2).
    values : dict
        Variable name -> (n,) array in its logged type.
    """

    event_id: int
    name: str
    variables: tuple
    types: str
    ticks: np.ndarray
    values: dict


class CrazyflieRecording(NamedTuple):
    """A decoded file: its version and its event types (in file order), by name."""

    version: int
    events: dict

    def seconds(self, event: CrazyflieEvent) -> np.ndarray:
        """The event's timestamps in seconds."""
        return event.ticks.astype(float) * _TIMESTAMP[self.version][1]


class _Reader:
    def __init__(self, data: bytes, where: str, end: int):
        self.data, self.where, self.end, self.pos = data, where, end, 0

    def unpack(self, fmt: str, what: str):
        size = struct.calcsize("<" + fmt)
        if self.pos + size > self.end:
            raise FlightLogError(
                f"{self.where}: truncated: {what} at byte {self.pos} needs {size} bytes but the "
                f"header and records end at byte {self.end}; the file is cut short (copy it again from the SD card)."
            )
        out = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += size
        return out

    def string(self, what: str) -> str:
        stop = self.data.find(b"\0", self.pos, self.end)
        if stop < 0:
            raise FlightLogError(f"{self.where}: truncated: {what} at byte {self.pos} has no terminating NUL byte.")
        text = self.data[self.pos : stop].decode("ascii", errors="replace")
        self.pos = stop + 1
        return text


def _variable(spec: str, where: str, offset: int) -> tuple[str, str]:
    if len(spec) < 4 or spec[-3] != "(" or spec[-1] != ")":
        raise FlightLogError(f"{where}: variable {spec!r} at byte {offset} is not of the form 'name(T)'.")
    code = spec[-2]
    try:
        struct.calcsize("<" + code)
    except struct.error:
        raise FlightLogError(
            f"{where}: variable {spec!r} at byte {offset} has type code {code!r}, not a struct type code."
        ) from None
    return spec[:-3], code


def _check_crc(data: bytes, where: str) -> None:
    if len(data) < 4:
        raise FlightLogError(f"{where}: truncated: {len(data)} bytes, not even the 4-byte CRC.")
    stored = struct.unpack_from("<I", data, len(data) - 4)[0]
    computed = zlib.crc32(data[:-4]) & 0xFFFFFFFF
    if stored != computed:
        warnings.warn(
            f"{where}: CRC mismatch: CRC-32 of bytes 0..{len(data) - 5} is 0x{computed:08x} but bytes "
            f"{len(data) - 4}..{len(data) - 1} hold 0x{stored:08x}; the file is damaged or cut short, "
            "its values may be wrong.",
            FlightLogWarning,
            stacklevel=3,
        )


def decode(data: bytes, where: str = "<bytes>") -> CrazyflieRecording:
    """Decode a Crazyflie log.

    Parameters
    ----------
    data : bytes
        The whole file.
    where : str
        How to name the file in messages.

    Raises
    ------
    FlightLogError
        Wrong magic number, unknown version, a truncated header or record, an unknown event id,
        an event type without records. A CRC mismatch is a :class:`FlightLogWarning` only.
    """
    if len(data) < 1 or data[0] != MAGIC:
        got = "an empty file" if not data else f"0x{data[0]:02x}"
        raise FlightLogError(f"{where}: not a Crazyflie log: byte 0 is {got}, the magic number is 0x{MAGIC:02x}.")
    _check_crc(data, where)
    r = _Reader(data, where, len(data) - 4)
    r.pos = 1
    version, n_types = r.unpack("HH", "the version and event count")
    if version not in _TIMESTAMP:
        raise FlightLogError(
            f"{where}: unknown log version {version} (bytes 1-2); this decoder reads versions 1 and 2."
        )
    layouts = {}
    for _ in range(n_types):
        (event_id,) = r.unpack("H", "an event id")
        name = r.string("an event name")
        (n_vars,) = r.unpack("H", f"the variable count of event {name!r}")
        specs = []
        for _ in range(n_vars):
            offset = r.pos
            specs.append(_variable(r.string(f"a variable name of event {name!r}"), where, offset))
        names = tuple(s[0] for s in specs)
        types = "".join(s[1] for s in specs)
        layouts[event_id] = (name, names, types, struct.Struct("<" + types))
    stamp_code = _TIMESTAMP[version][0]
    rows: dict[int, list] = {k: [] for k in layouts}
    stamps: dict[int, list] = {k: [] for k in layouts}
    while r.pos < r.end:
        offset = r.pos
        (event_id,) = r.unpack("H", "a record's event id")
        if event_id not in layouts:
            raise FlightLogError(
                f"{where}: the record at byte {offset} has event id {event_id}, which the header does not define "
                f"(known: {sorted(layouts)})."
            )
        name, _, _, body = layouts[event_id]
        (tick,) = r.unpack(stamp_code, f"the timestamp of a {name!r} record")
        stamps[event_id].append(tick)
        if r.pos + body.size > r.end:
            r.unpack(f"{body.size}s", f"the {name!r} record that starts at byte {offset}")
        rows[event_id].append(body.unpack_from(data, r.pos))
        r.pos += body.size
    events = {}
    for event_id, (name, names, types, _) in layouts.items():
        if not rows[event_id]:
            raise FlightLogError(f"{where}: event type {name!r} (id {event_id}) has no records: nothing was logged.")
        table = list(zip(*rows[event_id]))
        values = {n: np.asarray(col, dtype=np.dtype(t)) for n, t, col in zip(names, types, table)}
        events[name] = CrazyflieEvent(event_id, name, names, types, np.asarray(stamps[event_id]), values)
    return CrazyflieRecording(version, events)


def encode(recording: CrazyflieRecording) -> bytes:
    """The bytes of ``recording`` in the format :func:`decode` reads, CRC included; records of
    several event types are written in time order (ties: header order)."""
    version = recording.version
    if version not in _TIMESTAMP:
        raise ValueError(f"encode: version must be 1 or 2, got {version!r}.")
    out = bytearray(struct.pack("<BHH", MAGIC, version, len(recording.events)))
    records = []
    for order, ev in enumerate(recording.events.values()):
        out += struct.pack("<H", ev.event_id) + ev.name.encode("ascii") + b"\0"
        out += struct.pack("<H", len(ev.variables))
        for name, code in zip(ev.variables, ev.types):
            out += f"{name}({code})".encode("ascii") + b"\0"
        body = struct.Struct("<H" + _TIMESTAMP[version][0] + ev.types)
        cols = [ev.values[n] for n in ev.variables]
        for k, tick in enumerate(ev.ticks):
            records.append((int(tick), order, body.pack(ev.event_id, int(tick), *(c[k].item() for c in cols))))
    for _, _, rec in sorted(records, key=lambda r: (r[0], r[1])):
        out += rec
    return bytes(out) + struct.pack("<I", zlib.crc32(bytes(out)) & 0xFFFFFFFF)


def read_crazyflie(path) -> CrazyflieRecording:
    """:func:`decode` the file ``path`` (its name is used in messages)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FlightLogError(f"{path}: cannot be read: {exc.strerror or exc}.") from None
    return decode(data, str(path))


# ----------------------------------------------------------------------------- to a FlightLog
EVENT = "fixedFrequency"
THRUST_NAMES = ("ctrlLee.thrustSI", "ctrlLee.thrustSi")
"""The commanded thrust's two spellings: ``thrustSi`` in older firmware, ``thrustSI`` in newer."""

_MM = 1e-3  # stateEstimateZ and ctrltargetZ are int16 millimetres (and mm/s)


def _triple(values: dict, prefix: str, names, missing: list) -> np.ndarray | None:
    keys = [f"{prefix}{c}" for c in names]
    absent = [k for k in keys if k not in values]
    if absent:
        missing.extend(absent)
        return None
    return np.stack([values[k].astype(float) for k in keys], axis=-1)


def flight_log(recording: CrazyflieRecording, name: str = "<log>"):
    """The :class:`~vtolpc.flightlogs.log.FlightLog` of a decoded Crazyflie recording.

    Reads the event ``fixedFrequency``: ``stateEstimateZ.x/y/z``, ``.vx/vy/vz`` (mm, mm/s) as the
    state with ``ctrlLee.rpyx/y/z`` (ZYX angles) and ``ctrlLee.omegax/y/z``; ``ctrltargetZ`` as
    the set point (its yaw is the controller's desired yaw ``ctrlLee.rpydz``); ``ctrlLee.thrustSI``
    (or ``thrustSi``), ``ctrlLee.torquex/y/z``, ``ctrlLee.rpydx/y/z`` and ``ctrlLee.omegarx/y/z`` as
    the commands; ``locSrv.x/y/z`` as the motion-capture position (the position the motion-capture
    system sent; its quaternion is not sent in these logs, and a sample that is exactly zero,
    before the first position arrived, is NaN). Converted to e3 down by (F1) of :mod:`vtolpc.flightlogs.frames`. The samples before the
    logger's start-up stall are dropped (:func:`startup_samples`); time starts after it.
    """
    if EVENT not in recording.events:
        raise FlightLogError(
            f"{name}: no {EVENT!r} event in the log (it has {', '.join(recording.events) or 'none'}); "
            "log the controller's variables at a fixed frequency."
        )
    ev = recording.events[EVENT]
    vals = ev.values
    miss: dict[str, list] = {g: [] for g in ("state", "setpoint", "commands", "mocap")}
    pos = _triple(vals, "stateEstimateZ.", "xyz", miss["state"])
    vel = _triple(vals, "stateEstimateZ.", ("vx", "vy", "vz"), miss["state"])
    rpy = _triple(vals, "ctrlLee.rpy", "xyz", miss["state"])
    omega = _triple(vals, "ctrlLee.omega", "xyz", miss["state"])
    if pos is None or vel is None or rpy is None or omega is None:
        raise FlightLogError(
            f"{name}: the log lacks the state variables {', '.join(miss['state'])}; every command needs them."
        )
    sp_x = _triple(vals, "ctrltargetZ.", "xyz", miss["setpoint"])
    sp_v = _triple(vals, "ctrltargetZ.", ("vx", "vy", "vz"), miss["setpoint"])
    rpy_d = _triple(vals, "ctrlLee.rpyd", "xyz", miss["commands"])
    torque = _triple(vals, "ctrlLee.torque", "xyz", miss["commands"])
    omega_r = _triple(vals, "ctrlLee.omegar", "xyz", miss["commands"])
    thrust_key = next((k for k in THRUST_NAMES if k in vals), None)
    if thrust_key is None:
        miss["commands"].append(" or ".join(THRUST_NAMES))
    mocap = _triple(vals, "locSrv.", "xyz", miss["mocap"])
    if mocap is not None:  # a sample before the first pose arrived is exactly zero: no pose
        mocap[np.all(mocap == 0.0, axis=-1)] = np.nan
    t = recording.seconds(ev)
    log = FlightLog(
        name=name,
        source="crazyflie",
        t=t - t[0],
        x=vector_from_z_up(pos * _MM),
        v=vector_from_z_up(vel * _MM),
        R=rotation_from_rpy_z_up(rpy),
        w=vector_from_z_up(omega),
        x_sp=None if sp_x is None else vector_from_z_up(sp_x * _MM),
        v_sp=None if sp_v is None else vector_from_z_up(sp_v * _MM),
        yaw_sp=None if rpy_d is None else -rpy_d[:, 2],
        thrust=None if thrust_key is None else vals[thrust_key].astype(float),
        torque=None if torque is None else vector_from_z_up(torque),
        R_cmd=None if rpy_d is None else rotation_from_rpy_z_up(rpy_d),
        w_cmd=None if omega_r is None else vector_from_z_up(omega_r),
        mocap_x=None if mocap is None else vector_from_z_up(mocap),
        missing={g: tuple(v) for g, v in miss.items() if v},
        start_time=float(t[0]),
    )
    return log.window(startup_samples(log.t), len(log))


STARTUP_GAP = 10.0  # a gap of more than 10 median sample periods ...
STARTUP_SAMPLES = 16  # ... after one of the first 16 samples is the SD card's start-up stall


def startup_samples(t) -> int:
    """How many samples precede the start-up stall of the SD-card logger (0 if none).

    The deck writes a few samples, stalls for 0.05 to 1.5 s while it opens the file, then logs
    at its rate: a gap of more than :data:`STARTUP_GAP` median periods after one of the first
    :data:`STARTUP_SAMPLES` samples. The samples before it are dropped (a controller replayed
    across the stall would integrate its errors over the missing second)."""
    d = np.diff(np.asarray(t, dtype=float))
    head = d[:STARTUP_SAMPLES]
    big = np.nonzero(head > STARTUP_GAP * np.median(d))[0]
    return int(big[-1]) + 1 if big.size else 0


def load_crazyflie(path) -> FlightLog:
    """:func:`read_crazyflie` then :func:`flight_log`: a Crazyflie file as a :class:`FlightLog`."""
    return flight_log(read_crazyflie(path), Path(path).name)
