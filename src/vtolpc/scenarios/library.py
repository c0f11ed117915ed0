"""Named scenarios: the paper's simulations (Sec. VII).

A :class:`Scenario` bundles the initial state, the set point, the vehicle and the default
module composition. ``build_controller()`` returns the paper's composition (eq. 9, 12, 13 with
the paper's gains) unless other modules are given.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from vtolpc.control.attitude.paper import ChaturvediAttitude
from vtolpc.control.base import AbstractController
from vtolpc.control.composition import PositionController, reference_initial_state
from vtolpc.control.extraction.paper import FixedHeadingExtraction
from vtolpc.control.goals import AbstractGoal, FollowPath, TrackReference, as_goal
from vtolpc.control.pmpc.paper import NestedSaturation
from vtolpc.estimation import ComplementaryFilter, Observer, PositionKalmanFilter
from vtolpc.model.disturbances import MeasurementNoise, RandomDisturbance
from vtolpc.model.presets import crazyflie_mixer, crazyflie_vehicle
from vtolpc.model.sensors import Accelerometer, Gyroscope, Magnetometer, PositionSensor, Sensors
from vtolpc.model.target import Target
from vtolpc.model.vehicle import State, Vehicle
from vtolpc.references.minimum_snap import MinimumSnap
from vtolpc.references.orbits import Circle, Helix, Lemniscate
from vtolpc.sim.simulate import simulate
from vtolpc.sim.spec import Perturbations, Timing
from vtolpc.validation import check_seed

__all__ = [
    "Scenario",
    "SCENARIOS",
    "TRACKING_SCENARIOS",
    "get_scenario",
    "scenario_names",
    "UnknownScenario",
    "figure3_trajectories",
    "FIGURE3_CASES",
    "crazyflie_modules",
]


class UnknownScenario(KeyError):
    """Raised for a scenario name that is not registered; the message lists the known ones."""

    def __str__(self) -> str:  # KeyError quotes its argument; show the plain message
        return str(self.args[0])


@dataclasses.dataclass(frozen=True, eq=False)
class Scenario:
    """A closed-loop experiment: who flies, to what goal, how long, under what perturbations.

    Attributes
    ----------
    name, description : str
    initial : State
        Initial ``(x, v, R, w)``.
    goal : AbstractGoal
        What the vehicle is asked to do (:mod:`vtolpc.control.goals`): a set point
        (:class:`~vtolpc.HoldSetPoint`), a reference to track in time (:class:`~vtolpc.TrackReference`,
        law T1) or a closed path to follow at a speed (:class:`~vtolpc.FollowPath`).
    vehicle : Vehicle
        The simulated plant; the controller's nominal vehicle unless ``nominal`` is given.
    nominal : Vehicle or None
        The controller's nominal vehicle (``None``: same as ``vehicle``).
    timing : Timing
        Horizon, plant step and control mode (:class:`~vtolpc.Timing`).
    perturbations : Perturbations
        Disturbance, measurement noise or sensors and estimator, actuator, delay
        (:class:`~vtolpc.Perturbations`; none by default).
    seed : int
        The root of the random streams of a run of the scenario (0 by default).
    pmpc, attitude : modules or None
        Default position law and attitude stabiliser of :meth:`build_controller` (``None``: the paper's).
    """

    name: str
    description: str
    initial: State
    goal: AbstractGoal
    vehicle: Vehicle
    nominal: Vehicle | None = None
    timing: Timing = Timing()
    perturbations: Perturbations = Perturbations()
    seed: int = 0
    pmpc: Any = None
    attitude: Any = None

    def __post_init__(self):
        object.__setattr__(self, "goal", as_goal(self.goal, "Scenario"))
        if not isinstance(self.timing, Timing):
            raise TypeError(f"Scenario timing must be a Timing, got {type(self.timing).__name__}.")
        if not isinstance(self.perturbations, Perturbations):
            raise TypeError(f"Scenario perturbations must be Perturbations, got {type(self.perturbations).__name__}.")
        object.__setattr__(self, "seed", check_seed(self.seed))

    # ------------------------------------------------------------------ derived
    @property
    def target(self) -> Target:
        """The set point of the goal's start (the set point itself for a set-point goal)."""
        return self.goal.target

    @property
    def reference(self):
        """The reference tracked or the path followed (``None`` for a set point)."""
        return getattr(self.goal, "reference", getattr(self.goal, "path", None))

    @property
    def t_final(self) -> float:
        """The scenario's horizon (s), ``timing.t_final``."""
        return self.timing.t_final

    @property
    def perturbed(self) -> bool:
        return self.perturbations.perturbed

    def replace(self, **changes) -> Scenario:
        """This scenario with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ flying it
    def build_controller(self, pmpc=None, extraction=None, attitude=None) -> AbstractController:
        """The eq. (6) composition flying this scenario's goal; modules default to the scenario's,
        else the paper's (eq. 9, 12, 13)."""
        pmpc = self.pmpc if pmpc is None else pmpc
        attitude = self.attitude if attitude is None else attitude
        modules = (
            NestedSaturation() if pmpc is None else pmpc,
            FixedHeadingExtraction() if extraction is None else extraction,
            ChaturvediAttitude() if attitude is None else attitude,
        )
        return PositionController(*modules, self.nominal_vehicle, self.goal)

    @property
    def nominal_vehicle(self) -> Vehicle:
        """The controller's nominal vehicle: ``nominal``, else the plant."""
        return self.vehicle if self.nominal is None else self.nominal

    def simulate(self, controller: AbstractController | None = None, timing: Timing | None = None, **kwargs):
        """:func:`vtolpc.simulate` of this scenario: ``controller`` (default :meth:`build_controller`)
        from ``initial`` on the plant ``vehicle`` with the scenario's timing (or ``timing``), its
        perturbations and its seed; ``kwargs`` go to :func:`vtolpc.simulate` (``seed``, ``engine``,
        ``meta``, ``z0``, ...)."""
        controller = self.build_controller() if controller is None else controller
        kwargs.setdefault("seed", self.seed)
        timing = self.timing if timing is None else timing
        return simulate(controller, self.initial, timing, self.perturbations, plant=self.vehicle, **kwargs)

    def to_dict(self) -> dict:
        out = {
            "name": self.name,
            "description": self.description,
            "initial": {k: np.asarray(getattr(self.initial, k)).tolist() for k in ("x", "v", "R", "w")},
            "target": {
                "position": np.asarray(self.target.position).tolist(),
                "attitude": np.asarray(self.target.attitude).tolist(),
            },
            "vehicle": self.vehicle.to_dict(),
            "nominal": self.nominal_vehicle.to_dict(),
            "timing": self.timing.to_dict(),
            **({} if not self.goal.moving else {"reference": self.goal.describe()}),
        }
        if self.perturbed:
            out["perturbations"] = self.perturbations.describe()
        return out


# R* of case 1: columns [e2, -e1, e3], a heading of +90 degrees about e3.
_HEADING_90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def _paper_case1() -> Scenario:
    return Scenario(
        name="paper-case1",
        description="Paper Sec. VII case 1: upright start at x0 = (1, 1, 1) m, 90 deg heading change, no disturbance.",
        initial=State(np.ones(3), np.zeros(3), np.eye(3), np.zeros(3)),
        goal=Target(np.zeros(3), _HEADING_90),
        vehicle=Vehicle.paper(),
        timing=Timing(30.0),
    )


def _paper_case2() -> Scenario:
    return Scenario(
        name="paper-case2",
        description="Paper Sec. VII case 2: upside-down start R0 = diag(1, -1, -1) at x0 = (1, 1, 1) m, R* = I.",
        initial=State(np.ones(3), np.zeros(3), np.diag([1.0, -1.0, -1.0]), np.zeros(3)),
        goal=Target(np.zeros(3), np.eye(3)),
        vehicle=Vehicle.paper(),
        timing=Timing(45.0),
    )


def _mass_mismatch() -> Scenario:
    """Paper case 1 flown by a controller that believes the 2 kg vehicle weighs 1.8 kg.

    ``m / m_hat = 10/9``: the outer saturation must supply ``g (m/m_hat - 1) = 1.09 m/s^2`` at
    hover. The paper's static law (9) keeps a steady offset of about 3.1 m
    (:meth:`NestedSaturation.hover_equilibrium`); the integral laws (10), (11) remove it.
    """
    case1 = _paper_case1()
    return dataclasses.replace(
        case1,
        name="mass-mismatch",
        description=(
            "Paper case 1 with an unknown mass: plant m = 2 kg, controller's nominal m_hat = 1.8 kg. "
            "Eq. (9) keeps a ~3.1 m offset; integral action (10)/(11) removes it."
        ),
        nominal=Vehicle(1.8, case1.vehicle.inertia, case1.vehicle.gravity),
        timing=Timing(60.0),
    )


# Disturbed case 1: bounds of the paper's Sec. VII.
DISTURBED_FORCE_BOUND = 0.5  # N, |F| <= 0.5 (uniform in the ball)
DISTURBED_TORQUE_BOUND = 0.5  # N m, |M| <= 0.5 (uniform in the ball)
DISTURBED_ATTITUDE_BOUND = 0.5  # rad, per roll / pitch / yaw angle (uniform)
DISTURBED_GYRO_BOUND = 0.5  # rad/s, |n_w| <= 0.5 (uniform in the ball)
DISTURBED_GYRO_BIAS = 0.1  # rad/s on each axis
DISTURBED_RATE = 1000.0  # Hz: the controller's rate (continuous control: resampled at 1 kHz)


def _paper_case1_disturbed() -> Scenario:
    """Paper case 1 with the paper's disturbances.

    Random plant force (``|F| <= 0.5 N``) and torque (``|M| <= 0.5 N m``), uniform in the ball;
    measured attitude perturbed by random roll, pitch and yaw (each uniform in ``[-0.5, 0.5]``
    rad); gyro noise uniform in the ball ``|n_w| <= 0.5 rad/s`` plus a constant bias of
    ``0.1 rad/s`` on each axis. All are resampled at the controller's rate, which for the
    (default) continuous control is taken as 1 kHz: piecewise constant over 1 ms, from the seed.
    """
    case1 = _paper_case1()
    return dataclasses.replace(
        case1,
        name="paper-case1-disturbed",
        description=(
            "Paper Sec. VII case 1 under disturbances: random force <= 0.5 N and torque <= 0.5 N m, "
            "attitude noise <= 0.5 rad per angle, gyro noise <= 0.5 rad/s + 0.1 rad/s bias, at 1 kHz from the seed."
        ),
        perturbations=Perturbations(
            disturbance=RandomDisturbance(DISTURBED_FORCE_BOUND, DISTURBED_TORQUE_BOUND, rate=DISTURBED_RATE),
            measurement=MeasurementNoise(
                attitude_bound=DISTURBED_ATTITUDE_BOUND,
                gyro_bound=DISTURBED_GYRO_BOUND,
                gyro_bias=np.full(3, DISTURBED_GYRO_BIAS),
                rate=DISTURBED_RATE,
            ),
        ),
    )


# The disturbed case's sensor errors as sensors: the per-component standard deviation of the
# uniform gyro ball (radius / sqrt 5) and of the uniform attitude angles (bound / sqrt 3), at 1 kHz.
_SIGMA_GYRO = DISTURBED_GYRO_BOUND / np.sqrt(5.0)  # rad/s per sample
_SIGMA_ANGLE = DISTURBED_ATTITUDE_BOUND / np.sqrt(3.0)  # rad per sample


# The position-aided reference's walk on observer-mocap (m/s^2/sqrt(s)): fast enough for the tilt
# to follow the position sensor out of any initial attitude (docs/how-to/observers.md).
OBSERVER_MOCAP_WALK = 0.5


def observer_filters(position_std=5e-4, latency=0, accel_error_walk=None) -> Observer:
    """The filters of the observer scenarios: the complementary filter with start-up gains (3x,
    relaxing over 8 s) and the Kalman filter for a position sensor of ``position_std`` (m) and
    ``latency`` (its periods), with the position-aided reference when ``accel_error_walk`` is
    given. The gains were chosen on ``paper-case1-observer`` (docs/how-to/observers.md)."""
    return Observer(
        ComplementaryFilter(k_P=1.0, k_I=0.1, k_a=1.5, k_m=2.0, boost=3.0, boost_time=8.0),
        PositionKalmanFilter(
            accel_std=3.0, position_std=position_std, latency=latency, accel_error_walk=accel_error_walk
        ),
    )


def _paper_case1_observer() -> Scenario:
    """Paper case 1 disturbed, the controller flying on the filters' estimates.

    The plant disturbance is the disturbed case's; its measurement errors become sensors at 1 kHz
    with the same per-sample spread: gyro noise of standard deviation ``0.5/sqrt(5)`` rad/s and
    the 0.1 rad/s bias on each axis, accelerometer and magnetometer directions with the attitude
    noise's ``0.5/sqrt(3)`` rad, and a motion-capture position (0.5 mm, 100 Hz, no latency).
    """
    disturbed = _paper_case1_disturbed()
    root_rate = np.sqrt(DISTURBED_RATE)
    sensors = Sensors(
        Gyroscope(_SIGMA_GYRO / root_rate, bias=np.full(3, DISTURBED_GYRO_BIAS)),
        Accelerometer(disturbed.vehicle.gravity * _SIGMA_ANGLE / root_rate),
        Magnetometer(noise=_SIGMA_ANGLE, rate=DISTURBED_RATE),
        PositionSensor(5e-4, rate=100.0),
        imu_rate=DISTURBED_RATE,
    )
    return dataclasses.replace(
        disturbed,
        name="paper-case1-observer",
        description=(
            "Paper case 1 disturbed, flying on estimates: the disturbed case's sensor errors (0.1 rad/s gyro bias "
            "included) read by a complementary filter on SO(3) and a Kalman filter, mocap position at 100 Hz."
        ),
        perturbations=disturbed.perturbations.replace(measurement=None, sensors=sensors, estimator=observer_filters()),
    )


def _observer_mocap() -> Scenario:
    """Paper case 1 with an MPU-9250 IMU and motion capture: 0.5 mm at 100 Hz, 10 ms latency;
    the position-aided accelerometer reference (the estimate converges from any initial attitude,
    docs/how-to/observers.md)."""
    case1 = _paper_case1()
    mocap = PositionSensor.mocap()
    return dataclasses.replace(
        case1,
        name="observer-mocap",
        description="Paper case 1 on estimates: MPU-9250 IMU at 1 kHz, magnetometer at 100 Hz, motion capture 0.5 mm at 100 Hz with 10 ms latency.",
        perturbations=Perturbations(
            sensors=Sensors(position=mocap),
            estimator=observer_filters(float(mocap.noise), mocap.latency_periods, accel_error_walk=OBSERVER_MOCAP_WALK),
        ),
    )


def _observer_gps() -> Scenario:
    """Paper case 1 with an MPU-9250 IMU and a GPS-like position: 1.5 m at 10 Hz, 100 ms latency."""
    case1 = _paper_case1()
    gps = PositionSensor.gps()
    return dataclasses.replace(
        case1,
        name="observer-gps",
        description="Paper case 1 on estimates: MPU-9250 IMU at 1 kHz, magnetometer at 100 Hz, GPS-like position 1.5 m at 10 Hz with 100 ms latency.",
        timing=Timing(60.0),
        perturbations=Perturbations(
            sensors=Sensors(position=gps), estimator=observer_filters(float(gps.noise), gps.latency_periods)
        ),
    )


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "paper-case1": _paper_case1,
    "paper-case1-disturbed": _paper_case1_disturbed,
    "paper-case1-observer": _paper_case1_observer,
    "observer-mocap": _observer_mocap,
    "observer-gps": _observer_gps,
    "paper-case2": _paper_case2,
    "mass-mismatch": _mass_mismatch,
}


def scenario_names() -> list[str]:
    return list(SCENARIOS)


def get_scenario(name: str) -> Scenario:
    """The scenario registered as ``name``; :class:`UnknownScenario` lists the known names."""
    try:
        factory = SCENARIOS[name]
    except KeyError:
        raise UnknownScenario(f"unknown scenario {name!r}; known scenarios: {', '.join(SCENARIOS)}") from None
    return factory()


# --------------------------------------------------------------------------- comparison scenarios
# R* of a 180 degree heading reversal, written exactly (cos pi = -1, sin pi = 0).
_HEADING_180 = np.diag([-1.0, -1.0, 1.0])


def _far_setpoint() -> Scenario:
    return Scenario(
        name="far-setpoint",
        description="Hover at the origin, set point 50 m away horizontally, x* = (30, 40, 0) m, R* = I: saturation matters.",
        initial=State(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3)),
        goal=Target(np.array([30.0, 40.0, 0.0]), np.eye(3)),
        vehicle=Vehicle.paper(),
        timing=Timing(60.0),
    )


def _upside_down_spin() -> Scenario:
    return Scenario(
        name="upside-down-spin",
        description="Paper case 2 (upside-down R0 = diag(1, -1, -1) at x0 = (1, 1, 1) m, R* = I) spinning at 10 rad/s about b3.",
        initial=State(np.ones(3), np.zeros(3), np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 10.0])),
        goal=Target(np.zeros(3), np.eye(3)),
        vehicle=Vehicle.paper(),
        timing=Timing(45.0),
    )


def _setpoint_step() -> Scenario:
    return Scenario(
        name="setpoint-step",
        description="Set point step of (0.5, 0.5, 2.0) m from hover at the origin (e3 down: 2 m lower), R* = I.",
        initial=State(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3)),
        goal=Target(np.array([0.5, 0.5, 2.0]), np.eye(3)),
        vehicle=Vehicle.paper(),
        timing=Timing(30.0),
    )


def _heading_reversal() -> Scenario:
    """Hover at the set point with a 180 degree heading error, exactly.

    ``Rt = diag(-1, -1, 1)`` is an equilibrium of *every* smooth attitude stabiliser
    (a critical point of the Chaturvedi potential, a pi-rotation for Lee's ``e_R``): with no
    position error the composition never turns (the measure-zero set of "almost global"). The
    PX4 cascade's hemisphere choice is discontinuous there and does turn.
    """
    return Scenario(
        name="heading-reversal",
        description="Hover at x* = 0 with R* = Rz(180 deg) exactly: an equilibrium of every smooth AC law (it stays).",
        initial=State(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3)),
        goal=Target(np.zeros(3), _HEADING_180),
        vehicle=Vehicle.paper(),
        timing=Timing(20.0),
    )


SCENARIOS.update(
    {
        "far-setpoint": _far_setpoint,
        "upside-down-spin": _upside_down_spin,
        "setpoint-step": _setpoint_step,
        "heading-reversal": _heading_reversal,
    }
)


# --------------------------------------------------------------------------- tracking scenarios
# Six timed waypoints (s, m; e3 down: negative z is up) of the min-snap scenario, a loop back to the start.
MIN_SNAP_TIMES = np.array([0.0, 3.0, 6.0, 9.0, 12.0, 15.0])
MIN_SNAP_WAYPOINTS = np.array(
    [[0.0, 0.0, 0.0], [2.0, 0.0, -1.0], [2.0, 2.0, -1.5], [0.0, 2.0, -1.0], [-1.0, 1.0, -0.5], [0.0, 0.0, 0.0]]
)


def _tracking(
    name: str, description: str, reference, t_final: float, *, on_reference: bool, start=None, path_speed=None
) -> Scenario:
    """A scenario that tracks ``reference`` (or follows it as a path at ``path_speed``) with the
    paper's modules (law T1, eqs. 12, 13).

    ``on_reference``: start on the reference with its attitude and angular velocity
    (:func:`~vtolpc.control.tracking.reference_initial_state`); otherwise ``start`` (a
    :class:`State`), by default at rest at ``x*(0)``, upright (right for a reference that starts
    at rest).
    """
    goal = TrackReference(reference) if path_speed is None else FollowPath(reference, path_speed)
    at_rest = State(np.asarray(goal.target.position), np.zeros(3), np.eye(3), np.zeros(3))
    scenario = Scenario(name, description, at_rest, goal, Vehicle.paper(), timing=Timing(t_final))
    if on_reference:
        return scenario.replace(initial=reference_initial_state(scenario.build_controller()))
    return scenario if start is None else scenario.replace(initial=start)


def _circle() -> Scenario:
    return _tracking(
        "circle",
        "Track a horizontal circle of radius 2 m, period 8 s, heading 0, from its start state: law T1 with the paper's gains.",
        Circle(np.zeros(3), 2.0, 8.0),
        45.0,
        on_reference=True,
    )


def _lemniscate() -> Scenario:
    return _tracking(
        "lemniscate",
        "Track a horizontal figure eight (Gerono, 2 m by 1 m, period 12 s, heading 0) from its start state.",
        Lemniscate(np.zeros(3), 2.0, 12.0),
        45.0,
        on_reference=True,
    )


def _min_snap() -> Scenario:
    return _tracking(
        "min-snap",
        "Fly the minimum-snap path through six waypoints in 15 s (a loop, up to 1.5 m up) from hover at the first, then hold.",
        MinimumSnap(MIN_SNAP_TIMES, MIN_SNAP_WAYPOINTS),
        30.0,
        on_reference=False,
    )


def _helix_climb() -> Scenario:
    return _tracking(
        "helix-climb",
        "Climb a helix (radius 2 m, period 8 s, 0.5 m/s up) with b1 along the velocity, from its start state.",
        Helix(np.zeros(3), 2.0, 8.0, 0.5, heading="velocity"),
        30.0,
        on_reference=True,
    )


# The aggressive circle: r w^2 = 2 (2 pi / 4.2)^2 = 4.48 m/s^2 of the outer saturation's M = 5 (tilt 24.5 deg).
AGGRESSIVE_PERIOD = 4.2
# The path-circle's speed: the circle scenario's, 2 pi r / T = pi / 2 m/s; its start is 10 m off the path.
PATH_SPEED = np.pi / 2.0
PATH_START = np.array([12.0, 0.0, 0.0])


def _aggressive_circle() -> Scenario:
    return _tracking(
        "aggressive-circle",
        "Track a circle of radius 2 m in 4.2 s (4.5 m/s^2 of the law's 5 m/s^2, 24.5 deg tilt) from its start state.",
        Circle(np.zeros(3), 2.0, AGGRESSIVE_PERIOD),
        30.0,
        on_reference=True,
    )


def _circle_upside_down() -> Scenario:
    circle = Circle(np.zeros(3), 2.0, 8.0)
    start = State(
        np.asarray(circle.position(0.0)), np.asarray(circle.velocity(0.0)), np.diag([1.0, -1.0, -1.0]), np.zeros(3)
    )
    return _tracking(
        "circle-upside-down",
        "Track the circle (radius 2 m, period 8 s) from its start point and velocity, upside down.",
        circle,
        45.0,
        on_reference=False,
        start=start,
    )


def _path_circle() -> Scenario:
    return _tracking(
        "path-circle",
        "Follow the circle of radius 2 m as a path at pi/2 m/s, no time schedule, from rest 10 m off it, upright.",
        Circle(np.zeros(3), 2.0, 8.0),
        60.0,
        on_reference=False,
        start=State(PATH_START, np.zeros(3), np.eye(3), np.zeros(3)),
        path_speed=PATH_SPEED,
    )


TRACKING_SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "circle": _circle,
    "lemniscate": _lemniscate,
    "min-snap": _min_snap,
    "helix-climb": _helix_climb,
    "aggressive-circle": _aggressive_circle,
    "circle-upside-down": _circle_upside_down,
    "path-circle": _path_circle,
}
"""The scenarios that track a time-varying reference (``Scenario.reference`` set)."""

SCENARIOS.update(TRACKING_SCENARIOS)


# --------------------------------------------------------------------------- the Crazyflie
# The paper's position gains (eq. 9: K1 = 2, K2 = 0.4, K3 = 0.2) time-scaled by c = sqrt(7 / 0.4), so that
# c^2 K2 = 7 1/s^2, the firmware Lee controller's default Kpos_P; the saturation bounds (accelerations
# below g) are kept. The attitude law (13) with the paper's gains scaled by inertia alone (ratio 1.3e-5)
# is four times too slow and, with 0.18 damping, unstable behind a 30 ms rotor lag; its gains are set
# instead so that its linearisation at R = I (torque -2 K_R theta - K_w w) is the firmware's default
# Lee attitude loop (-KR theta - Kw w, KR = 0.007 N m, Kw = 0.00115 N m s).
_CF_POSITION_SCALE = float(np.sqrt(7.0 / 0.4))
_CF_ATTITUDE_K_R = 0.007 / 2.0
_CF_ATTITUDE_K_W = 0.00115


def crazyflie_modules() -> tuple[NestedSaturation, FixedHeadingExtraction, ChaturvediAttitude]:
    """The paper's modules (eq. 9, 12, 13) with gains scaled to the Crazyflie 2.1.

    Position law (9): ``K1 = 2 c``, ``K2 = 0.4 c^2``, ``K3 = 0.2 c`` with ``c = sqrt(7 / 0.4) = 4.18``,
    the paper's closed loop run ``c`` times faster (the saturation bounds are the paper's). Attitude
    law (13): ``K_R = 0.0035 N m``, ``K_w = 0.00115 N m s``, whose linearisation is the firmware's
    default Lee attitude loop. Returns ``(pmpc, extraction, attitude)``.
    """
    c = _CF_POSITION_SCALE
    pmpc = NestedSaturation(K1=2.0 * c, K2=0.4 * c * c, K3=0.2 * c)
    return pmpc, FixedHeadingExtraction(), ChaturvediAttitude(K_R=_CF_ATTITUDE_K_R, K_w=_CF_ATTITUDE_K_W)


def _crazyflie_hover() -> Scenario:
    pmpc, _, attitude = crazyflie_modules()
    return Scenario(
        name="crazyflie-hover",
        description=(
            "Crazyflie 2.1 (34 g, Foerster's inertia, rotor limits and a 30 ms rotor lag): return to a 1 m hover "
            "from 0.3 m away, the paper's modules with gains scaled to it."
        ),
        initial=State(np.array([0.3, -0.2, -0.8]), np.zeros(3), np.eye(3), np.zeros(3)),
        goal=Target(np.array([0.0, 0.0, -1.0])),
        vehicle=crazyflie_vehicle(),
        timing=Timing(5.0),
        perturbations=Perturbations(actuator=crazyflie_mixer()),
        pmpc=pmpc,
        attitude=attitude,
    )


SCENARIOS["crazyflie-hover"] = _crazyflie_hover


FIGURE3_CASES = (
    ("Case 1 (upright)", "paper-case1"),
    ("Case 1 (disturbed)", "paper-case1-disturbed"),
    ("Case 2 (upside-down)", "paper-case2"),
)
"""Column label and scenario of each column of Figure 3, in order."""


def figure3_trajectories(seed: int = 0, *, dt: float = 1e-3, meta=None) -> dict:
    """The three labelled runs of Figure 3 (continuous control, ``dt`` = 1 ms, each scenario's
    ``t_final``): case 1, case 1 disturbed (random streams from ``seed``) and case 2.

    ``meta`` (optional) is a callable ``(scenario, controller) -> dict`` giving each run's metadata.
    Returns a dict label -> Trajectory for :func:`vtolpc.write_figure3`.
    """
    out = {}
    for label, name in FIGURE3_CASES:
        sc = get_scenario(name)
        ctl = sc.build_controller()
        run_meta = None if meta is None else meta(sc, ctl)
        out[label] = sc.simulate(ctl, sc.timing.replace(dt=dt), seed=seed, meta=run_meta)
    return out
