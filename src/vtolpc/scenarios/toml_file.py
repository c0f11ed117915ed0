"""Scenario files (TOML): load a :class:`Scenario` (its timing, perturbations and seed included), and write examples.

:func:`load_scenario_file` validates the file with pydantic (strict types, unknown keys
rejected) and then with the library's own constructors; every error is a
:class:`ScenarioFileError` (a ``ValueError``) naming the file and the bad field as a dotted path,
e.g. ``vehicle.mass`` or ``disturbance[0].force_bound``. :func:`scenario_toml` writes a
documented example file for a built-in scenario; loading it gives the same scenario back.

Layout (every table except ``[scenario]``, ``[initial]``, ``[target]`` and ``[vehicle]`` optional)::

    [scenario]      name, description, t_final
    [initial]       x, v, R (3x3 rows), w
    [target]        position, attitude (3x3 rows, a pure heading)
    [vehicle]       mass, inertia (3x3 rows or diagonal 3-vector), gravity
    [nominal]       the controller's nominal vehicle (same keys as [vehicle])
    [controller]    law, saturation, saturation_bound, gains = {..}; [controller.attitude] K_R, K_w, a, form
    [simulation]    dt, control, control_rate, seed, delay
    [[disturbance]] type = "random" | "constant" | "step" | "gust" and that type's keys (several add up)
    [measurement]   attitude_bound, gyro_bound, gyro_bias, position_bound, velocity_bound, rate, gyro_shape
    [actuator]      c, d, rotor_min, rotor_max, time_constant
    [sensors]       imu_rate; [sensors.gyro] noise_density, bias, bias_walk; [sensors.accel] noise_density,
                    bias; [sensors.mag] field, noise, rate; [sensors.position] noise, rate, latency
    [estimator]     type = "observer" | "pass-through"; [estimator.attitude] k_P, k_I, k_a, k_m, boost,
                    boost_time, mag_heading_only; [estimator.position] accel_std, position_std, P0, gravity, latency,
                    accel_error_walk
    [reference]     kind and its parameters, start, path_speed (:mod:`vtolpc.scenarios.reference_table`)

User-function disturbances (:class:`FunctionDisturbance`) cannot be written in a file.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from vtolpc.control import ChaturvediAttitude, NestedSaturation, TanhSaturation, build_pmpc, build_saturation
from vtolpc.estimation import ComplementaryFilter, Observer, PassThrough, PositionKalmanFilter
from vtolpc.geometry.rotations import check_rotation
from vtolpc.model.actuators import QuadrotorMixer
from vtolpc.model.disturbances import (
    ConstantDisturbance,
    MeasurementNoise,
    RandomDisturbance,
    SinusoidalGust,
    StepDisturbance,
    Sum,
)
from vtolpc.model.sensors import (
    MPU9250_ACCEL_DENSITY,
    MPU9250_GYRO_DENSITY,
    Accelerometer,
    Gyroscope,
    Magnetometer,
    PositionSensor,
    Sensors,
)
from vtolpc.model.target import Target
from vtolpc.model.vehicle import State, Vehicle
from vtolpc.scenarios.library import Scenario, get_scenario
from vtolpc.scenarios.reference_table import ReferenceTable, with_reference
from vtolpc.scenarios.settings import ScenarioFileError
from vtolpc.sim.spec import Perturbations, Timing
from vtolpc.validation import SEED_BOUND

__all__ = ["load_scenario_file", "scenario_toml", "ScenarioFileError", "parse_scenario_toml"]


NonNeg = Annotated[float, Field(ge=0)]
Pos = Annotated[float, Field(gt=0)]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Mat3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class _ScenarioMeta(_Model):
    name: str
    description: str = ""
    t_final: Pos = 30.0


class _Initial(_Model):
    x: Vec3
    v: Vec3 = [0.0, 0.0, 0.0]
    R: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    w: Vec3 = [0.0, 0.0, 0.0]


class _Target(_Model):
    position: Vec3 = [0.0, 0.0, 0.0]
    attitude: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


class _Vehicle(_Model):
    mass: Pos
    inertia: Mat3 | Vec3
    gravity: Pos = 9.81


class _Attitude(_Model):
    K_R: Pos | Vec3 | Mat3 = 200.0
    K_w: Pos | Vec3 | Mat3 = 8.0
    a: Vec3 = [0.9, 1.0, 1.1]
    form: Literal["gradient", "printed"] = "gradient"


class _Controller(_Model):
    law: Literal["nested-saturation", "nested-integral", "pid-antiwindup"] = "nested-saturation"
    saturation: Literal["tanh", "linear-zone"] = "tanh"
    saturation_bound: Pos | Vec3 = 5.0
    gains: dict[str, float | Vec3 | bool] = {}
    attitude: _Attitude | None = None


class _Simulation(_Model):
    dt: Pos = 1e-3
    control: Literal["continuous", "digital"] = "continuous"
    control_rate: Pos | None = None
    seed: Annotated[int, Field(ge=0, lt=SEED_BOUND)] = 0
    delay: bool = False


class _Random(_Model):
    type: Literal["random"]
    force_bound: NonNeg = 0.0
    torque_bound: NonNeg = 0.0
    rate: Pos = 1000.0
    shape: Literal["ball", "box"] = "ball"


class _Constant(_Model):
    type: Literal["constant"]
    force: Vec3 = [0.0, 0.0, 0.0]
    torque: Vec3 = [0.0, 0.0, 0.0]


class _Step(_Model):
    type: Literal["step"]
    time: NonNeg
    force: Vec3 = [0.0, 0.0, 0.0]
    torque: Vec3 = [0.0, 0.0, 0.0]


class _Gust(_Model):
    type: Literal["gust"]
    amplitude: NonNeg
    frequency: NonNeg
    phase: float = 0.0
    direction: Vec3 = [1.0, 0.0, 0.0]
    torque_amplitude: NonNeg = 0.0
    torque_axis: Vec3 = [0.0, 0.0, 1.0]


_Disturbance = Annotated[_Random | _Constant | _Step | _Gust, Field(discriminator="type")]


class _Measurement(_Model):
    attitude_bound: NonNeg | Annotated[list[NonNeg], Field(min_length=3, max_length=3)] = 0.0
    gyro_bound: NonNeg = 0.0
    gyro_bias: Vec3 = [0.0, 0.0, 0.0]
    position_bound: NonNeg = 0.0
    velocity_bound: NonNeg = 0.0
    rate: Pos | None = None
    gyro_shape: Literal["ball", "box"] = "ball"


class _Actuator(_Model):
    c: Pos = 50.0
    d: Pos = 0.25
    rotor_min: float = -math.inf
    rotor_max: float = math.inf
    time_constant: Pos | None = None


class _Gyro(_Model):
    noise_density: NonNeg = MPU9250_GYRO_DENSITY
    bias: Vec3 = [0.0, 0.0, 0.0]
    bias_walk: NonNeg = 0.0


class _Accel(_Model):
    noise_density: NonNeg = MPU9250_ACCEL_DENSITY
    bias: Vec3 = [0.0, 0.0, 0.0]


class _Mag(_Model):
    field: Vec3 = [0.5, 0.0, math.sqrt(3.0) / 2.0]
    noise: NonNeg = 0.01
    rate: Pos = 100.0


class _Position(_Model):
    noise: NonNeg = 5e-4
    rate: Pos = 100.0
    latency: NonNeg = 0.0


class _Sensors(_Model):
    imu_rate: Pos = 1000.0
    gyro: _Gyro = _Gyro()
    accel: _Accel = _Accel()
    mag: _Mag = _Mag()
    position: _Position = _Position()


class _AttitudeFilter(_Model):
    k_P: Pos = 1.0
    k_I: NonNeg = 0.3
    k_a: Pos = 1.0
    k_m: Pos = 1.0
    boost: Annotated[float, Field(ge=1)] = 1.0
    boost_time: Pos = 1.0
    mag_heading_only: bool = False


class _PositionFilter(_Model):
    accel_std: Pos = 0.5
    position_std: Pos = 5e-4
    P0: (
        Annotated[list[Annotated[list[float], Field(min_length=2, max_length=3)]], Field(min_length=2, max_length=3)]
        | None
    ) = None
    gravity: Pos = 9.81
    latency: Annotated[int, Field(ge=0)] = 0
    accel_error_walk: NonNeg | None = None


class _Estimator(_Model):
    type: Literal["observer", "pass-through"] = "observer"
    attitude: _AttitudeFilter = _AttitudeFilter()
    position: _PositionFilter = _PositionFilter()


class _File(_Model):
    scenario: _ScenarioMeta
    initial: _Initial
    target: _Target = _Target()
    vehicle: _Vehicle
    nominal: _Vehicle | None = None
    controller: _Controller | None = None
    simulation: _Simulation = _Simulation()
    disturbance: list[_Disturbance] = []
    measurement: _Measurement | None = None
    actuator: _Actuator | None = None
    sensors: _Sensors | None = None
    estimator: _Estimator | None = None
    reference: ReferenceTable | None = None


def _loc(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("random", "constant", "step", "gust") and out.startswith("disturbance"):
            continue  # the discriminator's branch name
        elif part.startswith(("list[", "union[", "function-")) or part in ("float", "int", "bool", "str"):
            continue  # pydantic's union branch labels
        else:
            out += ("." if out else "") + str(part)
    return out or "(file)"


def _pydantic_message(err: ValidationError) -> str:
    seen, parts = set(), []
    for e in err.errors():
        where = _loc(e["loc"])
        if e["type"] == "extra_forbidden":
            msg = f"unknown key {where!r}"
        elif e["type"] == "missing":
            msg = f"missing required key {where!r}"
        else:
            msg = f"field {where!r}: {e['msg']} (got {e.get('input')!r})"
        if where not in seen:
            seen.add(where)
            parts.append(msg)
    return "; ".join(parts)


def _build(field: str, fn, *args, **kwargs):
    try:
        return fn(*args, **kwargs)
    except (ValueError, TypeError) as exc:
        raise ScenarioFileError(f"field {field!r}: {exc}") from None


def _vehicle(field: str, veh: _Vehicle) -> Vehicle:
    return _build(field, Vehicle, veh.mass, veh.inertia, veh.gravity)


def _rotation(field: str, R) -> np.ndarray:
    return _build(field, check_rotation, np.asarray(R, dtype=float), field, 1e-9)


def _controller_modules(ctl: _Controller | None, nominal: Vehicle):
    if ctl is None:
        return None, None
    sat = _build("controller.saturation_bound", build_saturation, ctl.saturation, bound=ctl.saturation_bound)
    pmpc = _build("controller.gains", build_pmpc, ctl.law, sat, **ctl.gains)
    try:
        pmpc.check_vehicle(nominal)
    except ValueError as exc:
        raise ScenarioFileError(f"field 'controller.saturation_bound': {exc}") from None
    att = None
    if ctl.attitude is not None:
        a = ctl.attitude
        att = _build("controller.attitude", ChaturvediAttitude, a.K_R, a.K_w, a.a, a.form)
    return pmpc, att


def _disturbance(items: list) -> object:
    built = []
    for i, d in enumerate(items):
        field = f"disturbance[{i}]"
        if d.type == "random":
            built.append(_build(field, RandomDisturbance, d.force_bound, d.torque_bound, d.rate, d.shape))
        elif d.type == "constant":
            built.append(_build(field, ConstantDisturbance, d.force, d.torque))
        elif d.type == "step":
            built.append(_build(field, StepDisturbance, d.time, d.force, d.torque))
        else:
            built.append(
                _build(
                    field,
                    SinusoidalGust,
                    d.amplitude,
                    d.frequency,
                    d.phase,
                    d.direction,
                    d.torque_amplitude,
                    d.torque_axis,
                )
            )
    if not built:
        return None
    return built[0] if len(built) == 1 else Sum(*built)


def parse_scenario_toml(text: str, source: str = "<string>", base_dir: Path | None = None) -> Scenario:
    """:func:`load_scenario_file` for TOML text (``source`` names it in error messages; a
    ``[reference]`` csv path is relative to ``base_dir``, default the current directory)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioFileError(f"{source}: not valid TOML: {exc}") from None
    try:
        f = _File.model_validate(raw)
    except ValidationError as exc:
        raise ScenarioFileError(f"{source}: {_pydantic_message(exc)}") from None
    try:
        return _assemble(f, base_dir)
    except ScenarioFileError as exc:
        raise ScenarioFileError(f"{source}: {exc}") from None


def _assemble(f: _File, base_dir: Path | None = None) -> Scenario:
    R0 = _rotation("initial.R", f.initial.R)
    initial = State(np.asarray(f.initial.x, float), np.asarray(f.initial.v, float), R0, np.asarray(f.initial.w, float))
    _rotation("target.attitude", f.target.attitude)
    target = _build("target.attitude", Target, f.target.position, np.asarray(f.target.attitude, float))
    vehicle = _vehicle("vehicle", f.vehicle)
    nominal = None if f.nominal is None else _vehicle("nominal", f.nominal)
    pmpc, attitude = _controller_modules(f.controller, nominal or vehicle)
    meas = None
    if f.measurement is not None:
        m = f.measurement
        meas = _build(
            "measurement",
            MeasurementNoise,
            m.attitude_bound,
            m.gyro_bound,
            m.gyro_bias,
            m.position_bound,
            m.velocity_bound,
            m.rate,
            m.gyro_shape,
        )
    act = None
    if f.actuator is not None:
        a = f.actuator
        act = _build("actuator", QuadrotorMixer, a.c, a.d, a.rotor_min, a.rotor_max, a.time_constant)
    s = f.simulation
    if s.control == "digital" and s.control_rate is None:
        raise ScenarioFileError("field 'simulation.control_rate': control = 'digital' needs control_rate (Hz).")
    if s.control == "continuous" and s.control_rate is not None:
        raise ScenarioFileError("field 'simulation.control_rate': applies to control = 'digital' only.")
    if s.delay and s.control != "digital":
        raise ScenarioFileError("field 'simulation.delay': the measurement delay applies to control = 'digital' only.")
    timing = _build("simulation", Timing, f.scenario.t_final, s.dt, s.control, s.control_rate)
    sensors, estimator = _sensors(f.sensors), _estimator(f.estimator)
    if (sensors is None) != (estimator is None):
        raise ScenarioFileError("fields 'sensors' and 'estimator': give both tables (the estimator reads the sensors).")
    perturbations = _build(
        "perturbations",
        Perturbations,
        disturbance=_disturbance(f.disturbance),
        measurement=meas,
        sensors=sensors,
        estimator=estimator,
        actuator=act,
        delay=s.delay,
    )
    scenario = Scenario(
        name=f.scenario.name,
        description=f.scenario.description,
        initial=initial,
        goal=target,
        vehicle=vehicle,
        nominal=nominal,
        timing=timing,
        perturbations=perturbations,
        seed=s.seed,
        pmpc=pmpc,
        attitude=attitude,
    )
    if f.reference is not None:
        try:  # its messages name the field (reference, reference.start)
            scenario = with_reference(scenario, f.reference, base_dir)
        except ValueError as exc:
            raise ScenarioFileError(str(exc)) from None
    return scenario


def _sensors(t: _Sensors | None):
    if t is None:
        return None
    g, a, m, p = t.gyro, t.accel, t.mag, t.position
    return Sensors(
        _build("sensors.gyro", Gyroscope, g.noise_density, g.bias, g.bias_walk),
        _build("sensors.accel", Accelerometer, a.noise_density, a.bias),
        _build("sensors.mag", Magnetometer, m.field, m.noise, m.rate),
        _build("sensors.position", PositionSensor, p.noise, p.rate, p.latency),
        t.imu_rate,
    )


def _estimator(t: _Estimator | None):
    if t is None:
        return None
    if t.type == "pass-through":
        return PassThrough()
    a, p = t.attitude, t.position
    att = _build(
        "estimator.attitude", ComplementaryFilter, a.k_P, a.k_I, a.k_a, a.k_m, a.boost, a.boost_time, a.mag_heading_only
    )
    pos = _build(
        "estimator.position",
        PositionKalmanFilter,
        p.accel_std,
        p.position_std,
        p.P0,
        p.gravity,
        p.latency,
        p.accel_error_walk,
    )
    return Observer(att, pos)


def _observer_tables(sc: Scenario) -> list[str]:
    """The ``[sensors]`` and ``[estimator]`` tables of a scenario that flies on estimates."""
    s = sc.perturbations.sensors
    if sc.perturbations.estimator is None or s is None:
        return []
    out = [
        _table("sensors", [("imu_rate", s.imu_rate, "Hz, the estimator's rate")], "Sensors the estimator reads."),
        _table(
            "sensors.gyro",
            [
                ("noise_density", s.gyro.noise_density, "rad/s/sqrt(Hz)"),
                ("bias", s.gyro.bias, "rad/s, constant"),
                ("bias_walk", s.gyro.bias_walk, "rad/s^2/sqrt(Hz)"),
            ],
        ),
        _table(
            "sensors.accel",
            [("noise_density", s.accel.noise_density, "m/s^2/sqrt(Hz)"), ("bias", s.accel.bias, "m/s^2")],
        ),
        _table(
            "sensors.mag",
            [
                ("field", s.mag.field, "inertial unit field, not parallel to e3"),
                ("noise", s.mag.noise, "per sample, units of the field"),
                ("rate", s.mag.rate, "Hz"),
            ],
        ),
        _table(
            "sensors.position",
            [
                ("noise", s.position.noise, "m per sample"),
                ("rate", s.position.rate, "Hz"),
                ("latency", s.position.latency, "s, whole periods"),
            ],
        ),
    ]
    e = sc.perturbations.estimator
    if isinstance(e, PassThrough):
        return out + [_table("estimator", [("type", "pass-through", "the controller sees the state")])]
    a, p = e.attitude, e.position
    out.append(_table("estimator", [("type", "observer", "complementary filter + Kalman filter")], "The estimator."))
    out.append(
        _table(
            "estimator.attitude",
            [
                ("k_P", a.k_P, "1/s"),
                ("k_I", a.k_I, "bias gain, 0 = off"),
                ("k_a", a.k_a, "accelerometer weight"),
                ("k_m", a.k_m, "magnetometer weight"),
                ("boost", a.boost, "start-up gain factor >= 1"),
                ("boost_time", a.boost_time, "s"),
                ("mag_heading_only", a.mag_heading_only, ""),
            ],
        )
    )
    out.append(
        _table(
            "estimator.position",
            [
                ("accel_std", p.accel_std, "m/s^2 per IMU period"),
                ("position_std", p.position_std, "m"),
                ("P0", np.asarray(p.P0), "initial covariance of (x_i, v_i[, beta_i]), SPD"),
                ("gravity", p.gravity, "m/s^2"),
                ("latency", p.latency, "position sensor periods"),
            ]
            + (
                []
                if p.accel_error_walk is None
                else [("accel_error_walk", p.accel_error_walk, "m/s^2/sqrt(s), the position-aided tilt state")]
            ),
        )
    )
    return out


def load_scenario_file(path) -> Scenario:
    """Read a TOML scenario file: the :class:`Scenario`, with its timing, perturbations and seed.

    Raises
    ------
    ScenarioFileError
        The file cannot be read, is not TOML, has an unknown key, a value of the wrong type or
        out of range (negative bound, ``M3 >= g``, ``R0`` not a rotation, ...); the message names
        the file and the field.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioFileError(f"{path}: cannot read the scenario file: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ScenarioFileError(f"{path}: not a UTF-8 text file.") from None
    return parse_scenario_toml(text, str(path), path.parent)


# ----------------------------------------------------------------------------- writing
def _fmt(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    a = np.asarray(value)
    if a.ndim == 0:
        x = float(a)
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x)
    return "[" + ", ".join(_fmt(v) for v in a) + "]"


def _table(name: str, rows: list, comment: str | None = None) -> str:
    lines = [f"# {c}" for c in (comment.splitlines() if comment else [])] + [f"[{name}]"]
    for key, val, note in rows:
        lines.append(f"{key} = {_fmt(val)}" + (f"  # {note}" if note else ""))
    return "\n".join(lines) + "\n"


def _vehicle_rows(v: Vehicle) -> list:
    return [
        ("mass", v.mass, "kg, > 0"),
        ("inertia", v.inertia, "kg m^2, symmetric positive definite (rows; or a diagonal 3-vector)"),
        ("gravity", v.gravity, "m/s^2, > 0 (gravity is +g e3, e3 down)"),
    ]


def _disturbance_tables(d) -> list[str]:
    if d is None:
        return []
    terms = d.terms if isinstance(d, Sum) else (d,)
    out = []
    for t in terms:
        if isinstance(t, RandomDisturbance):
            rows = [
                ("type", "random", "bounded random force/torque, resampled at `rate` and held"),
                ("force_bound", t.force_bound, "N, |F| <= bound (inertial frame)"),
                ("torque_bound", t.torque_bound, "N m, |M| <= bound (body frame)"),
                ("rate", t.rate, "Hz"),
                ("shape", t.shape, "'ball' (norm bound) or 'box' (per component)"),
            ]
        elif isinstance(t, ConstantDisturbance):
            rows = [("type", "constant", None), ("force", t.force, "N, inertial"), ("torque", t.torque, "N m, body")]
        elif isinstance(t, StepDisturbance):
            rows = [
                ("type", "step", None),
                ("time", t.time, "s"),
                ("force", t.force, "N, inertial"),
                ("torque", t.torque, "N m, body"),
            ]
        elif isinstance(t, SinusoidalGust):
            rows = [
                ("type", "gust", "F = amplitude sin(2 pi frequency t + phase) direction"),
                ("amplitude", t.amplitude, "N"),
                ("frequency", t.frequency, "Hz"),
                ("phase", t.phase, "rad"),
                ("direction", t.direction, "inertial"),
                ("torque_amplitude", t.torque_amplitude, "N m"),
                ("torque_axis", t.torque_axis, "body"),
            ]
        else:
            raise ValueError(f"a {type(t).__name__} cannot be written to a scenario file.")
        out.append(_table("[disturbance]", rows))
    return out


def _controller_tables(pmpc, attitude) -> list[str]:
    """The ``[controller]`` tables of a scenario's own modules (``[]`` for the default ones): eq. (9)
    with the tanh saturation and eq. (13); other modules cannot be written to a file."""
    if pmpc is None and attitude is None:
        return []
    if pmpc is not None and not (type(pmpc) is NestedSaturation and type(pmpc.saturation) is TanhSaturation):
        raise ValueError(
            "scenario_toml writes a scenario's own position law only for eq. (9) with the tanh saturation, "
            f"got {type(pmpc).__name__}."
        )
    if attitude is not None and type(attitude) is not ChaturvediAttitude:
        raise ValueError(
            f"scenario_toml writes a scenario's own attitude law only for eq. (13), got {type(attitude).__name__}."
        )
    law = NestedSaturation() if pmpc is None else pmpc
    tables = [
        _table(
            "controller",
            [
                ("law", "nested-saturation", "eq. (9)"),
                ("saturation", "tanh", "sigma = M tanh(s / M)"),
                ("saturation_bound", law.saturation.bound, "M_i; M3 < g (Def. 4.1)"),
            ],
            "The controller's own modules (eq. 9 and 13), e.g. gains found by `vtolpc tune`.",
        ),
        _table(
            "controller.gains",
            [
                ("K1", law.K1, "diagonal, > 0"),
                ("K2", law.K2, "diagonal, > 0"),
                ("K3", law.K3, "diagonal, > 0"),
                ("lam", law.lam, "> 0"),
            ],
        ),
    ]
    if attitude is not None:
        tables.append(
            _table(
                "controller.attitude",
                [
                    ("K_R", attitude.K_R, "symmetric positive definite"),
                    ("K_w", attitude.K_w, "symmetric positive definite"),
                    ("a", attitude.a, "distinct, > 0"),
                    ("form", attitude.form, "'gradient' or 'printed'"),
                ],
            )
        )
    return tables


def scenario_toml(name_or_scenario) -> str:
    """A documented TOML file for a scenario (a built-in name or a :class:`Scenario`).

    :func:`load_scenario_file` of the text gives the same scenario back.
    """
    sc = get_scenario(name_or_scenario) if isinstance(name_or_scenario, str) else name_or_scenario
    st, pert = sc.timing, sc.perturbations
    parts = [
        f"# vtolpc scenario file for {sc.name!r}. Load with vtolpc.load_scenario_file(path).\n"
        "# Frames: inertial e3 points DOWN (gravity +g e3); R maps body to inertial (columns b1, b2, b3).\n"
        "# Unknown keys are rejected.\n",
        _table(
            "scenario",
            [("name", sc.name, None), ("description", sc.description, None), ("t_final", sc.t_final, "s, > 0")],
        ),
        _table(
            "initial",
            [
                ("x", sc.initial.x, "m"),
                ("v", sc.initial.v, "m/s"),
                ("R", sc.initial.R, "rotation matrix, rows"),
                ("w", sc.initial.w, "rad/s, body frame"),
            ],
            "Initial state (x, v, R, w).",
        ),
        _table(
            "target",
            [
                ("position", sc.target.position, "x*, m"),
                ("attitude", sc.target.attitude, "R*, a pure heading (R* e3 = e3)"),
            ],
            "Set point.",
        ),
        _table("vehicle", _vehicle_rows(sc.vehicle), "The simulated plant."),
    ]
    if sc.nominal is not None:
        parts.append(
            _table("nominal", _vehicle_rows(sc.nominal), "The controller's nominal vehicle (unknown-mass studies).")
        )
    controller = _controller_tables(sc.pmpc, sc.attitude)
    if sc.reference is not None:
        raise ValueError(
            f"scenario_toml writes set-point scenarios only; {sc.name!r} tracks a time-varying reference, "
            "which a scenario file cannot express: fly it by name (vtolpc simulate NAME)."
        )
    if controller:
        parts += controller
    else:
        parts.append(
            "# Optional controller modules (default: the paper's eq. 9, 12, 13). Example:\n"
            '# [controller]\n# law = "nested-saturation"  # or "nested-integral", "pid-antiwindup"\n'
            '# saturation = "tanh"         # or "linear-zone"\n# saturation_bound = 5.0      # M_i; M3 < g\n'
            "# gains = { K1 = 2.0, K2 = 0.4, K3 = 0.2, lam = 0.4 }\n"
            "# [controller.attitude]\n# K_R = 200.0\n# K_w = 8.0\n# a = [0.9, 1.0, 1.1]\n"
        )
    parts.append(
        _table(
            "simulation",
            [
                ("dt", st.dt, "plant step, s"),
                ("control", st.control, "'continuous' or 'digital'"),
                *([("control_rate", st.control_rate, "Hz (digital only)")] if st.control_rate is not None else []),
                ("seed", sc.seed, "root of every random stream"),
                ("delay", pert.delay, "one-sample measurement delay (digital only)"),
            ],
            "Simulation settings: the scenario's timing, seed and measurement delay.",
        )
    )
    parts += _disturbance_tables(pert.disturbance)
    if pert.measurement is not None:
        m = pert.measurement
        rows = [
            ("attitude_bound", m.attitude_bound, "rad, random roll/pitch/yaw bounds (uniform)"),
            ("gyro_bound", m.gyro_bound, "rad/s"),
            ("gyro_bias", m.gyro_bias, "rad/s, constant"),
            ("position_bound", m.position_bound, "m"),
            ("velocity_bound", m.velocity_bound, "m/s"),
            *(
                [("rate", m.rate, "Hz, resampling under continuous control (default 1000)")]
                if m.rate is not None
                else []
            ),
            ("gyro_shape", m.gyro_shape, "'ball' or 'box'"),
        ]
        parts.append(_table("measurement", rows, "What the controller measures."))
    if pert.actuator is not None:
        a = pert.actuator
        rows = [
            ("c", a.c, "thrust per unit rotor reaction torque"),
            ("d", a.d, "arm length, m"),
            ("rotor_min", a.rotor_min, "N m"),
            ("rotor_max", a.rotor_max, "N m"),
            *([("time_constant", a.time_constant, "s, first-order rotor lag")] if a.time_constant is not None else []),
        ]
        parts.append(_table("actuator", rows, "Quadrotor mixer (paper Sec. III)."))
    parts += _observer_tables(sc)
    return "\n".join(parts)
