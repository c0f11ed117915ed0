r"""The specification of a closed-loop run: its :class:`Timing` and its :class:`Perturbations`.

Every runner takes the same two values: :func:`vtolpc.simulate`, the batch
(:func:`vtolpc.sim.batch.batch_summaries`), ``verify``, ``compare``, ``tune`` and a
:class:`~vtolpc.scenarios.Scenario`. Each is validated once, when it is made, and a bad value
raises :class:`SpecError`, whose ``field`` names the offending field (so the command line names
its own option for it, ``--dt`` for ``dt``, without rewording the message).

:class:`Timing`
    The horizon ``t_final``, the plant step ``dt`` and the control mode: ``continuous`` (the
    feedback at every Runge-Kutta stage, the paper's setting) or ``digital`` (sampled at
    ``control_rate`` Hz and held); ``dt`` must divide the horizon and the control period.
:class:`Perturbations`
    What makes the run differ from the paper's ideal loop: a plant disturbance, measurement noise
    or sensors read by an estimator, an actuator (mixer, limits, rotor lag) and a one-sample
    measurement delay. None of them is on by default, and one that is off costs nothing in the
    compiled loop (:mod:`vtolpc.sim.loop`). :meth:`Perturbations.check` validates them against a
    :class:`Timing` (a delay needs digital control, the sensors' rates the plant step).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

from vtolpc.describe import describe_module
from vtolpc.estimation import AbstractEstimator, PassThrough
from vtolpc.model.actuators import QuadrotorMixer, ThrustTorqueLimits
from vtolpc.model.disturbances import AbstractDisturbance, MeasurementNoise
from vtolpc.model.sensors import SensorPeriods, Sensors
from vtolpc.validation import SpecError

__all__ = ["SpecError", "Timing", "Perturbations", "CONTROL_MODES", "DEFAULT_NOISE_RATE"]

CONTROL_MODES = ("continuous", "digital")
DEFAULT_NOISE_RATE = 1000.0  # Hz: measurement resampling under continuous control


def _positive_seconds(name: str, value: object) -> float:
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise SpecError(f"{name} must be a finite number of seconds > 0, got {value!r}.", name)
    return float(value)


@dataclasses.dataclass(frozen=True)
class Timing:
    """How a run steps in time.

    Parameters
    ----------
    t_final : float
        Horizon (s), a whole number of plant steps (and of control periods, digitally). Default 30.
    dt : float
        Plant step (s). Default 0.001.
    control : {"continuous", "digital"}
        The feedback evaluated at every Runge-Kutta stage, or sampled and held (zero-order hold)
        at ``control_rate``.
    control_rate : float, optional
        The controller's rate (Hz) for ``control="digital"``; ``dt`` must divide ``1/control_rate``.

    Raises
    ------
    SpecError
        A bad value; its ``field`` names it.
    """

    t_final: float = 30.0
    dt: float = 1e-3
    control: Literal["continuous", "digital"] = "continuous"
    control_rate: float | None = None

    def __post_init__(self) -> None:
        t_final = _positive_seconds("t_final", self.t_final)
        dt = _positive_seconds("dt", self.dt)
        n = round(t_final / dt)
        if n < 1 or abs(n * dt - t_final) > 1e-9 * max(1.0, t_final):
            raise SpecError(f"t_final = {t_final:g} s must be a whole number of steps dt = {dt:g} s.", "t_final")
        if self.control not in CONTROL_MODES:
            raise SpecError(f"control must be 'continuous' or 'digital', got {self.control!r}.", "control")
        rate = self.control_rate
        if self.control == "continuous":
            if rate is not None:
                raise SpecError("control_rate applies to control='digital' only.", "control_rate")
        else:
            if rate is None:
                raise SpecError("control='digital' needs control_rate (Hz), e.g. 1000.", "control_rate")
            if isinstance(rate, bool) or not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
                raise SpecError(f"control_rate must be a finite rate in Hz > 0, got {rate!r}.", "control_rate")
            period = 1.0 / rate
            sub = round(period / dt)
            if sub < 1 or abs(sub * dt - period) > 1e-9 * period:
                raise SpecError(
                    f"dt = {dt:g} s must divide the control period 1/{rate:g} Hz = {period:g} s "
                    f"(choose dt = {period:g}/k for an integer k).",
                    "dt",
                )
            if n % sub:
                raise SpecError(
                    f"t_final = {t_final:g} s must be a whole number of control periods ({period:g} s).", "t_final"
                )
            rate = float(rate)
        object.__setattr__(self, "t_final", t_final)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "control_rate", rate)

    @property
    def n_steps(self) -> int:
        """Plant steps in the horizon."""
        return int(round(self.t_final / self.dt))

    @property
    def substeps(self) -> int:
        """Plant steps per control period (1 under continuous control)."""
        if self.control_rate is None:
            return 1
        return int(round(1.0 / (self.control_rate * self.dt)))

    @property
    def digital(self) -> bool:
        return self.control == "digital"

    def replace(self, **changes: Any) -> Timing:
        """This timing with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """The fields and the step counts (``meta['simulation']`` of a run)."""
        return {**dataclasses.asdict(self), "n_steps": self.n_steps, "substeps": self.substeps}


@dataclasses.dataclass(frozen=True, eq=False)
class Perturbations:
    """What perturbs a run (see the module docstring); every field optional, none on by default.

    Parameters
    ----------
    disturbance : AbstractDisturbance, optional
        Force (inertial) and torque (body) added to the plant (:mod:`vtolpc.model.disturbances`).
    measurement : MeasurementNoise, optional
        The controller sees the measured state (its integral state runs on it); one whose bounds
        and bias are all zero is none (the unperturbed loop runs).
    sensors, estimator : Sensors and AbstractEstimator, optional
        The controller flies on the estimator's estimate from these sensors
        (:mod:`vtolpc.estimation`); the pass-through estimator is none. They exclude ``measurement``.
    actuator : QuadrotorMixer or ThrustTorqueLimits, optional
        Rotor mixing, limits and optional rotor lag, or a thrust and torque range that clips the command.
    delay : bool
        Digital control only: the controller uses the measurement of the previous sample.

    Raises
    ------
    SpecError
        A value of the wrong type, or a combination that cannot run; its ``field`` names it.
    """

    disturbance: AbstractDisturbance | None = None
    measurement: MeasurementNoise | None = None
    sensors: Sensors | None = None
    estimator: AbstractEstimator | None = None
    actuator: QuadrotorMixer | ThrustTorqueLimits | None = None
    delay: bool = False

    def __post_init__(self) -> None:
        kinds: tuple[tuple[str, Any, str], ...] = (
            ("disturbance", AbstractDisturbance, "an AbstractDisturbance"),
            ("measurement", MeasurementNoise, "a MeasurementNoise"),
            ("sensors", Sensors, "a Sensors suite"),
            ("estimator", AbstractEstimator, "an AbstractEstimator"),
            ("actuator", (QuadrotorMixer, ThrustTorqueLimits), "a QuadrotorMixer or ThrustTorqueLimits"),
        )
        for name, cls, what in kinds:
            value = getattr(self, name)
            if value is not None and not isinstance(value, cls):
                raise SpecError(f"{name} must be {what}, got {type(value).__name__}.", name)
        if not isinstance(self.delay, bool):
            raise SpecError(f"delay must be True or False, got {self.delay!r}.", "delay")
        if isinstance(self.measurement, MeasurementNoise) and self.measurement.is_zero:
            object.__setattr__(self, "measurement", None)  # the controller sees the true state
        if isinstance(self.estimator, PassThrough):
            object.__setattr__(self, "estimator", None)  # the same loop, bit for bit
        if self.estimator is not None:
            if self.sensors is None:
                raise SpecError(
                    "estimator needs sensors (vtolpc.model.sensors.Sensors) to read; pass sensors=Sensors().",
                    "sensors",
                )
            if self.measurement is not None:
                raise SpecError(
                    "measurement noise and an estimator exclude each other: the estimator reads the sensors; "
                    "put the errors in sensors (Gyroscope, Accelerometer, ...) instead.",
                    "measurement",
                )
        elif self.sensors is not None:
            object.__setattr__(self, "sensors", None)  # nothing reads them

    @property
    def perturbed(self) -> bool:
        """Whether any perturbation is on (then the loop carries random keys and applied inputs)."""
        return not (
            self.disturbance is None
            and self.measurement is None
            and self.actuator is None
            and self.estimator is None
            and not self.delay
        )

    @property
    def rotor_lag(self) -> bool:
        """Whether the actuator has a rotor lag (rotor states integrated with the plant)."""
        return self.actuator is not None and getattr(self.actuator, "time_constant", None) is not None

    @property
    def noise_rate(self) -> float:
        """The measurement's resampling rate under continuous control (Hz)."""
        rate = None if self.measurement is None else self.measurement.rate
        return DEFAULT_NOISE_RATE if rate is None else float(rate)

    def check(self, timing: Timing) -> SensorPeriods | None:
        """Validate against ``timing``; returns the sensors' periods (``None`` without an estimator)."""
        if self.delay and timing.control != "digital":
            raise SpecError("delay (one-sample measurement delay) applies to control='digital' only.", "delay")
        if self.estimator is None or self.sensors is None:  # an estimator always has sensors
            return None
        return self.sensors.periods(timing.dt, timing.t_final)

    def replace(self, **changes: Any) -> Perturbations:
        """These perturbations with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def describe(self) -> dict:
        """A JSON-serialisable description of the perturbations that are on."""
        out: dict[str, Any] = {
            name: describe_module(getattr(self, name)) for name in ("disturbance", "measurement", "actuator")
        }
        out["delay"] = bool(self.delay)
        if self.estimator is not None:
            out["sensors"] = describe_module(self.sensors)
            out["estimator"] = describe_module(self.estimator)
        return out
