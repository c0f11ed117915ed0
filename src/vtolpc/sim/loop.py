r"""The closed loop of the paper's eq. (1)-(2) under a composed feedback (eq. 6): one definition,
run by :func:`vtolpc.simulate` and by the batch (:func:`vtolpc.sim.batch.batch_summaries`), on
either engine.

:func:`closed_loop` returns a :class:`Program` ``(init, body, finish, n_iter)``: ``init`` builds
the :class:`Carry` of one run, ``body(carry) -> (carry, logs)`` advances it by one loop iteration,
``finish(carry)`` closes it. What the run keeps (every sample, or running summaries) is the
*recorder*'s business (:mod:`vtolpc.sim.recorders`); divergence and freezing follow the one rule
of :mod:`vtolpc.sim.divergence`.

Control modes
-------------
``continuous``
    The feedback is evaluated at every Runge-Kutta stage: a true fourth-order integration of the
    continuous closed loop (the paper's setting); the integral state ``z`` is integrated with the
    plant. One iteration is one plant step.
``digital``
    The feedback is sampled once per control period ``T_s = substeps dt`` and held (zero-order
    hold) over ``substeps`` plant steps; the integral state is updated at the samples,
    ``z_{j+1} = z_j + T_s \dot z_j`` (forward Euler, as an embedded controller does). One
    iteration is one control period.

The plant step is the RKMK4 method of :mod:`vtolpc.sim.integrate` (the attitude stays on SO(3)).

Hybrid controllers
------------------
A controller with a logic state (``controller.hybrid``, e.g. a composition with a hybrid AC law)
keeps it in ``z.logic`` (and its jump count in ``z.jumps``), which do not flow;
``controller.jump(measured state, z)`` is applied at the start of every plant step (continuous;
its four RK stages then flow with the logic held) or at every sample (digital), before the
feedback there. Jumps are thus deterministic functions of the carry and the same on both
engines; a controller without a logic state traces no jump at all.

The controller's state
----------------------
``z`` is a :class:`~vtolpc.control.state.ControllerState`; the loop integrates its flowing parts
(``z.feedback`` and ``z.goal``, at the rates ``ControlOutput.z_dot``) with the plant, and reads
no part of it by position.

Perturbations
-------------
Each is optional, and one that is absent costs nothing: it adds no operation, no random key and
no carry entry (the unperturbed loop is the plain closed loop above).

* A plant disturbance adds a force (inertial) and a torque (body) at every RK stage; its
  piecewise-constant parts (random samples, steps) are held once per plant step at the step's
  start time ``k dt`` (float64), so the four stages of a step see the same value.
* Measurement noise: the controller (and so its integral state) sees the measured state,
  resampled at every control sample (digital) or at ``noise_rate`` Hz, the sample holding at each
  plant step's start being used by all its stages (continuous).
* ``delay`` (digital only): the controller at sample ``j`` uses the measurement of sample ``j - 1``
  (at ``j = 0`` its own); the carry holds it (``Carry.held``).
* The actuator maps the command ``(u, tau)`` through the quadrotor mixer with rotor limits, or
  through first-order rotor lag, whose rotor torques ``r`` are then integrated with the plant.
* Randomness: ``key``; the disturbance uses ``fold_in(key, 0)``, the measurement
  ``fold_in(key, 1)``, the sensors ``fold_in(key, 2)`` (then one stream per source and sample
  index): a run is a deterministic function of its key.

Observers in the loop
---------------------
With ``sensors`` and an ``estimator`` (:mod:`vtolpc.estimation`), the controller sees the
estimate, not the state: after every plant step that ends at an IMU sample instant the sensors
are read (:meth:`vtolpc.model.sensors.Sensors.read`, the accelerometer with the thrust and force
of that step) and the estimator is updated over the IMU period; the estimator's and the sensors'
states are ``Carry.estimator``. The estimate changes only at those instants, so the feedback is
sampled at each plant step and held over it (under ``continuous`` control too: the loop then runs
as ``digital`` with one plant step per sample, the integral state by forward Euler).

Engines
-------
The program is written once for both engines: XLA runs ``body`` in a ``lax.scan`` (``vmap`` over a
batch), the native engine (:mod:`vtolpc.engines`) traces the same ``body`` with the
:class:`LoopParams` as run-time parameters (a new gain, plant or ``dt`` does not rebuild it).
Every argument that varies between runs is in :class:`LoopParams` or the :class:`Carry`; what
shapes the trace (mode, step counts, delay, noise rate) is in :class:`LoopShape`, which
:meth:`LoopShape.of` derives from the run's :class:`~vtolpc.sim.spec.Timing` and
:class:`~vtolpc.sim.spec.Perturbations`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, DTypeLike, Float, Int, PRNGKeyArray, PyTree

from vtolpc.control.base import AbstractController, ControlOutput
from vtolpc.control.state import ControllerState
from vtolpc.estimation import AbstractEstimator
from vtolpc.geometry.linalg import E3_EXACT, tmatvec
from vtolpc.geometry.types import Matrix3, Scalar, ScalarLike, Vector3
from vtolpc.model.actuators import QuadrotorMixer, ThrustTorqueLimits
from vtolpc.model.disturbances import AbstractDisturbance, MeasurementNoise, sample_index
from vtolpc.model.sensors import SensorPeriods, Sensors
from vtolpc.model.vehicle import State, Vehicle, rigid_body_rates
from vtolpc.sim.divergence import bad_cause, health
from vtolpc.sim.integrate import rkmk4_step
from vtolpc.sim.spec import DEFAULT_NOISE_RATE, Perturbations, Timing

__all__ = ["Carry", "LoopParams", "LoopShape", "Program", "Recorder", "closed_loop"]

Empty = tuple[()]
"""An absent entry of the carry: the empty pytree ``()``, no leaves, no cost."""


class Carry(NamedTuple):
    """The state of one run between loop iterations.

    An entry that a run does not use is the empty pytree ``()``: it has no leaves, so it costs
    nothing in XLA or in the native kernel.

    Attributes
    ----------
    R, x, v, w : the plant state at plant step ``k`` (eq. 1-2).
    z : ControllerState, the controller's internal state (by named part).
    r : (4,) rotor torques under rotor lag, else ``()``.
    k : int32, the plant step of this state (``t_k = k dt``).
    held : the measurement of the previous control sample under ``delay``, else ``()``.
    keys : ``(disturbance key, measurement key)`` (``()`` for an absent source), ``()`` unperturbed.
    bad_step, bad_cause : int32, the first bad step (``-1``: none) and why
        (:data:`~vtolpc.sim.divergence.NON_FINITE` or ``OUT_OF_BOUNDS``), see
        :mod:`vtolpc.sim.divergence`.
    summary : the recorder's running state (``()`` for the logging recorder).
    estimator : ``(sensors' state, estimator's state)`` with an estimator, else ``()`` (the
        controller sees the measurement).
    """

    R: Float[Array, "3 3"]
    x: Float[Array, " 3"]
    v: Float[Array, " 3"]
    w: Float[Array, " 3"]
    z: ControllerState
    r: Float[Array, " 4"] | Empty
    k: Int[Array, ""]
    held: State | Empty
    keys: tuple | Empty
    bad_step: Int[Array, ""]
    bad_cause: Int[Array, ""]
    summary: dict | Empty
    estimator: tuple | Empty = ()


class LoopParams(NamedTuple):
    """What a run reads at run time (traced; the native engine's parameters).

    Attributes
    ----------
    controller : the feedback. plant : the simulated vehicle. dt : the plant step (s).
    bounds : ``(b_x, b_v, b_w)`` of the :class:`~vtolpc.sim.divergence.DivergenceBounds`.
    disturbance, measurement, actuator, sensors, estimator : the perturbations that are on
        (:class:`~vtolpc.sim.spec.Perturbations`; ``None`` when off).
    """

    controller: AbstractController
    plant: Vehicle
    dt: Any  # a float, or a float array read at run time by the native engine
    bounds: Any  # (b_x, b_v, b_w)
    disturbance: AbstractDisturbance | None = None
    measurement: MeasurementNoise | None = None
    actuator: QuadrotorMixer | ThrustTorqueLimits | None = None
    sensors: Sensors | None = None
    estimator: AbstractEstimator | None = None

    @classmethod
    def of(
        cls,
        controller: AbstractController,
        plant: Vehicle,
        dt: ScalarLike,
        bounds: tuple[ScalarLike, ScalarLike, ScalarLike],
        perturbations: Perturbations,
    ) -> LoopParams:
        """The parameters of a run with these perturbations (the estimator's sensors only with it)."""
        p = perturbations
        return cls(controller, plant, dt, bounds, p.disturbance, p.measurement, p.actuator, p.sensors, p.estimator)


@dataclasses.dataclass(frozen=True)
class LoopShape:
    """What shapes the trace of a run (static: a new value compiles a new loop)."""

    control: str
    substeps: int
    n_steps: int
    delay: bool = False
    noise_rate: float = DEFAULT_NOISE_RATE
    sensor_periods: SensorPeriods | None = None  # with an estimator

    @classmethod
    def of(cls, timing: Timing, perturbations: Perturbations) -> LoopShape:
        """The shape of a run of ``timing`` with ``perturbations`` (validated together here:
        :meth:`Perturbations.check`). An unperturbed run's shape has no delay and the default
        noise rate, whatever the perturbations' defaults."""
        periods = perturbations.check(timing)
        if not perturbations.perturbed:
            return cls(timing.control, timing.substeps, timing.n_steps)
        return cls(
            timing.control,
            timing.substeps,
            timing.n_steps,
            perturbations.delay,
            perturbations.noise_rate,
            periods,
        )

    @property
    def body_key(self) -> tuple:
        """What shapes ``body`` (not ``n_steps``, which sets only the iteration count and the final
        time): the key of a compiled native loop, so a new duration does not rebuild it."""
        key = (self.control, self.substeps, self.delay, self.noise_rate)
        return key if self.sensor_periods is None else key + (tuple(self.sensor_periods),)

    @property
    def n_iter(self) -> int:
        """Loop iterations for ``n_steps`` plant steps: one per plant step (continuous) or per
        control period of ``substeps`` plant steps (digital)."""
        return self.n_steps if self.control == "continuous" else self.n_steps // self.substeps


class Program(NamedTuple):
    """One run as ``init(state0, z0, rotor0=(), key=None, estimate0=None) -> Carry``, ``body(carry) -> (carry,
    logs)``, ``finish(carry)`` (the recorder's result) and ``n_iter`` calls of ``body``."""

    init: Any
    body: Any
    finish: Any
    n_iter: int


class Recorder(Protocol):
    """What a run keeps (:mod:`vtolpc.sim.recorders`): ``start(dtype)`` its initial running state,
    ``sample(summary, k, active, record) -> (summary, log)`` at every plant step's start and
    ``finish(summary, k, active, record, carry)`` at the final time."""

    def start(self, dtype: DTypeLike) -> PyTree: ...

    def sample(
        self, summary: PyTree, k: Int[Array, ""], active: Bool[Array, ""], record: dict
    ) -> tuple[PyTree, PyTree]: ...

    def finish(
        self, summary: PyTree, k: Int[Array, ""], active: Bool[Array, ""], record: dict, carry: Carry
    ) -> PyTree: ...


RotorState = Float[Array, " 4"] | Empty
"""The rotor torques under rotor lag, else ``()``."""
Applied = tuple[Scalar, Vector3] | None
"""The applied ``(u, tau)`` through an actuator, ``None`` without one (the command is applied)."""
Wrench = tuple[Vector3, Vector3] | None
"""A disturbance's ``(F, M)``, ``None`` without one."""


def _freeze(keep: Bool[Array, ""], new: PyTree, old: PyTree) -> PyTree:
    return jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), new, old)


def closed_loop(p: LoopParams, recorder: Recorder, shape: LoopShape) -> Program:
    """The closed loop of ``p`` recorded by ``recorder`` (see the module docstring).

    ``recorder`` has ``start(dtype)`` (its initial running state), ``sample(summary, k, active,
    record) -> (summary, log)`` (called with the record of every plant step's start: the state
    ``x, v, R, w, z``, the controller output ``out`` in force, and when the perturbation is on
    the applied ``u, tau``, the rotors ``r``, the disturbance ``F, M``) and ``finish(summary, k,
    active, record, carry)`` (with the record at ``t = n_steps dt``, the controller re-evaluated
    there). ``active`` is false once the run has gone bad.
    """
    controller, plant, dt = p.controller, p.plant, p.dt
    disturbance, measurement, actuator = p.disturbance, p.measurement, p.actuator
    lag = actuator is not None and actuator.time_constant is not None
    substeps = shape.substeps
    # with an estimator the three are given together (Perturbations checks it)
    sensors: Any = p.sensors
    estimator: Any = p.estimator
    periods: Any = shape.sensor_periods
    observing = estimator is not None
    perturbed = observing or not (disturbance is None and measurement is None and actuator is None and not shape.delay)
    digital = observing or shape.control == "digital"
    hybrid = controller.hybrid  # a logic state with jumps (else no jump is traced)

    def measure(state: State, index: Int[ArrayLike, ""] | None, keys: tuple) -> State:
        if measurement is None:
            return state
        return measurement.apply(state, measurement.sample(index, keys[1]))

    def hold(t: ScalarLike | None, keys: tuple) -> PyTree:
        return () if disturbance is None else disturbance.hold(t, keys[0])

    def actuate(thrust: Scalar, torque: Vector3, r: RotorState) -> tuple[Scalar, Vector3, RotorState]:
        """Applied ``(u, tau)`` and ``r'`` for a command and the rotor state."""
        if actuator is None:
            return thrust, torque, ()
        if not lag:
            u, tau = actuator(thrust, torque)
            return u, tau, ()
        u, tau = actuator.wrench(r)
        # lag: the actuator has a time constant (mypy cannot narrow it through `lag`)
        return u, tau, (actuator.allocate(thrust, torque) - r) * (1.0 / actuator.time_constant)  # type: ignore[operator]

    def disturb(t: ScalarLike | None, state: State, held: PyTree) -> Wrench:
        """The disturbance ``(F, M)`` at time ``t``, ``None`` without one."""
        return None if disturbance is None else disturbance(t, state, held)

    def rates(state: State, thrust: Scalar, torque: Vector3, dist: Wrench) -> tuple[Vector3, Vector3, Vector3]:
        """``(x', v', w')`` under the applied input and the disturbance ``dist``."""
        if dist is None:
            return rigid_body_rates(plant, state, thrust, torque)
        force, dtorque = dist
        x_dot, v_dot, w_dot = rigid_body_rates(plant, state, thrust, torque + dtorque)
        return x_dot, v_dot + force * (1.0 / plant.mass), w_dot

    # The Euclidean part of the integrated state: (x, v, w, the controller state's flowing parts),
    # then r under rotor lag, then the stage time t (t' = 1, reset to k dt at each step) when a
    # disturbance needs it. The logic and jump count of z are held over the step.
    def pack(c: Carry, t0: Scalar | None) -> PyTree:
        y = (c.x, c.v, c.w, c.z.flow())
        y = y + ((c.r,) if lag else ())
        # t0 is None only without a disturbance, when it is not read
        return y + ((t0.astype(c.x.dtype),) if disturbance is not None else ())  # type: ignore[union-attr]

    def unpack(
        y: PyTree, z: ControllerState
    ) -> tuple[Vector3, Vector3, Vector3, ControllerState, RotorState, Scalar | None]:
        x, v, w, flow = y[:4]
        r = y[4] if lag else ()
        t = y[-1] if disturbance is not None else None
        return x, v, w, z.with_flow(flow), r, t

    def derivative(
        x_dot: Vector3, v_dot: Vector3, w_dot: Vector3, z_dot: ControllerState, r_dot: RotorState, t: Scalar | None
    ) -> PyTree:
        d = (x_dot, v_dot, w_dot, z_dot.flow()) + ((r_dot,) if lag else ())
        # t is None only without a disturbance, when it is not read
        return d + ((jnp.ones((), t.dtype),) if disturbance is not None else ())  # type: ignore[union-attr]

    def record(c: Carry, out: ControlOutput, applied: Applied, dist: Wrench) -> dict:
        """The recorder's record of the step start ``c``; ``applied`` is ``None`` without an actuator
        (the command is applied), ``dist`` ``None`` without a disturbance."""
        rec = dict(x=c.x, v=c.v, R=c.R, w=c.w, z=c.z, out=out)
        if observing:
            est = estimator.estimate(c.estimator[1])
            rec.update(x_hat=est.x, v_hat=est.v, R_hat=est.R, w_hat=est.w, gyro_bias=sensors.true_bias(c.estimator[0]))
            if hasattr(estimator, "bias"):
                rec["gyro_bias_hat"] = estimator.bias(c.estimator[1])
        if perturbed:
            u, tau = (out.thrust, out.torque) if applied is None else applied
            rec.update(u=u, tau=tau)
        if lag:
            rec["r"] = c.r
        if dist is not None:
            rec.update(F=dist[0], M=dist[1])
        return rec

    def advance(
        c: Carry, R1: Matrix3, y1: PyTree, rec: dict, z1: ControllerState | None = None
    ) -> tuple[Carry, PyTree]:
        """Record the step's start ``c`` (``rec``), then move to ``(R1, y1)`` (with ``z1`` for
        ``z`` if given) unless that state is bad (the rule of :mod:`vtolpc.sim.divergence`)."""
        x1, v1, w1, z_int, r1, _ = unpack(y1, c.z)
        z1 = z_int if z1 is None else z1
        active = c.bad_step < 0
        summary, log = recorder.sample(c.summary, c.k, active, rec)
        finite, inside = health(R1, x1, v1, w1, z1, r1, p.bounds)
        k1 = c.k + 1
        newly = active & ~(finite & inside)
        keep = active & finite & inside
        R, x, v, w, z, r = _freeze(keep, (R1, x1, v1, w1, z1, r1), (c.R, c.x, c.v, c.w, c.z, c.r))
        c = c._replace(
            R=R,
            x=x,
            v=v,
            w=w,
            z=z,
            r=r,
            k=k1,
            summary=summary,
            bad_step=jnp.where(newly, k1, c.bad_step),
            bad_cause=jnp.where(newly, bad_cause(finite), c.bad_cause),
        )
        return c, log

    def observe(c: Carry, rec: dict) -> Carry:
        """Read the sensors at the step ``c.k`` just reached and update the estimator, if ``c.k``
        is an IMU sample instant (the step's thrust and force ``rec`` give the specific force)."""
        sens, est = c.estimator
        force = -rec["u"] * E3_EXACT
        if "F" in rec:
            force = force + tmatvec(c.R, rec["F"])
        truth = State(c.x, c.v, c.R, c.w)
        sens1, meas = sensors.read(sens, c.k, truth, force * (1.0 / plant.mass), dt, c.keys[2], periods)
        new = (sens1, estimator.update(est, meas, dt * periods.imu))
        if periods.imu > 1:
            new = _freeze(c.k % periods.imu == 0, new, c.estimator)
        return c._replace(estimator=new)

    def init(
        state0: State,
        z0: ControllerState,
        rotor0: RotorState = (),
        key: PRNGKeyArray | None = None,
        estimate0: State | None = None,
    ) -> Carry:
        keys: tuple = ()
        if perturbed:
            keys = (
                jax.random.fold_in(key, 0) if disturbance is not None else (),
                jax.random.fold_in(key, 1) if measurement is not None else (),
            )
            if observing:
                keys = keys + (jax.random.fold_in(key, 2),)
        first = state0 if estimate0 is None else estimate0  # the estimator's initial estimate
        finite, inside = health(state0.R, state0.x, state0.v, state0.w, z0, rotor0, p.bounds)
        ok = finite & inside
        return Carry(
            R=state0.R,
            x=state0.x,
            v=state0.v,
            w=state0.w,
            z=z0,
            r=rotor0 if lag else (),
            k=jnp.zeros((), jnp.int32),
            held=(first if observing else measure(state0, 0, keys)) if shape.delay else (),
            keys=keys,
            bad_step=jnp.where(ok, -1, 0).astype(jnp.int32),
            bad_cause=jnp.where(ok, 0, bad_cause(finite)).astype(jnp.int32),
            summary=recorder.start(state0.x.dtype),
            estimator=((sensors.start(state0, periods), estimator.init(first)) if observing else ()),
        )

    def sampled(c: Carry) -> tuple[State, State]:
        """Digital control: what the controller sees at this sample (the previous sample's under
        ``delay``) and what is measured now: the estimate with an estimator, else the measurement."""
        if observing:
            now = estimator.estimate(c.estimator[1])
        else:
            now = measure(State(c.x, c.v, c.R, c.w), c.k // substeps, c.keys)
        return (c.held if shape.delay else now), now  # type: ignore[return-value]  # under delay c.held is a State

    def feedback(c: Carry, t: ScalarLike | None) -> tuple[ControlOutput, State | None]:
        """The controller output at the state of ``c`` (time ``t``, measured as the mode says)."""
        if not digital:
            index = sample_index(t, shape.noise_rate) if measurement is not None else None
            return controller(measure(State(c.x, c.v, c.R, c.w), index, c.keys), c.z), None
        seen, now = sampled(c)
        return controller(seen, c.z), now

    def finish(c: Carry) -> PyTree:
        t_end = c.k * dt if perturbed else None
        out, _ = feedback(c, t_end)
        u, tau, _ = actuate(out.thrust, out.torque, c.r)
        dist = disturb(t_end, State(c.x, c.v, c.R, c.w), hold(t_end, c.keys))
        applied = None if actuator is None else (u, tau)
        return recorder.finish(c.summary, c.k, c.bad_step < 0, record(c, out, applied, dist), c)

    if not digital:

        def body(c: Carry) -> tuple[Carry, PyTree]:
            t_k = c.k * dt if perturbed else None  # float64: the same noise and gust samples whatever the state's dtype
            held = hold(t_k, c.keys)
            noise_index = sample_index(t_k, shape.noise_rate) if measurement is not None else None
            if hybrid:  # the jump map at the step's start, from the measurement its stages see
                c = c._replace(z=controller.jump(measure(State(c.x, c.v, c.R, c.w), noise_index, c.keys), c.z))

            def field(Rs: Matrix3, ys: PyTree) -> tuple[Vector3, PyTree, tuple[ControlOutput, Applied, Wrench]]:
                x, v, w, z, r, t = unpack(ys, c.z)
                s = State(x, v, Rs, w)
                out = controller(measure(s, noise_index, c.keys), z)
                u, tau, r_dot = actuate(out.thrust, out.torque, r)
                dist = disturb(t, s, held)
                x_dot, v_dot, w_dot = rates(s, u, tau, dist)
                applied = None if actuator is None else (u, tau)
                return w, derivative(x_dot, v_dot, w_dot, out.z_dot, r_dot, t), (out, applied, dist)

            R1, y1, (out, applied, dist) = rkmk4_step(field, c.R, pack(c, t_k), dt)
            return advance(c, R1, y1, record(c, out, applied, dist))

        return Program(init, body, finish, shape.n_iter)

    period = dt * substeps

    def body(c: Carry) -> tuple[Carry, PyTree]:  # type: ignore[no-redef]  # the digital loop's body, the continuous one above
        if hybrid:  # the jump map at the sample, from the measurement the controller sees
            c = c._replace(z=controller.jump(sampled(c)[0], c.z))
        out, now = feedback(c, None)
        z_next = c.z.advanced(period, out.z_dot)
        held_rate = jax.tree_util.tree_map(jnp.zeros_like, out.z_dot)  # z moves at the samples only

        def sub(cs: Carry, _: None) -> tuple[Carry, PyTree]:
            t0 = cs.k * dt if perturbed else None  # float64, as above
            held = hold(t0, cs.keys)

            def field(Rf: Matrix3, yf: PyTree) -> tuple[Vector3, PyTree, tuple[Applied, Wrench]]:
                x, v, w, _, r, t = unpack(yf, cs.z)
                s = State(x, v, Rf, w)
                u, tau, r_dot = actuate(out.thrust, out.torque, r)
                dist = disturb(t, s, held)
                x_dot, v_dot, w_dot = rates(s, u, tau, dist)
                applied = None if actuator is None else (u, tau)
                return w, derivative(x_dot, v_dot, w_dot, held_rate, r_dot, t), (applied, dist)

            R1, y1, (applied, dist) = rkmk4_step(field, cs.R, pack(cs, t0), dt)
            # the integral state moves at the sample instants: with the last plant step of the period
            # (the sub-step's index is the step count modulo the period: a scan without inputs, which
            # the native engine turns into a C loop however long the period)
            if substeps == 1:
                z1 = z_next
            else:
                last = cs.k % substeps == substeps - 1
                z1 = jax.tree_util.tree_map(lambda a, b: jnp.where(last, a, b), z_next, unpack(y1, cs.z)[3])
            rec = record(cs, out, applied, dist)
            cs, log = advance(cs, R1, y1, rec, z1)
            return (observe(cs, rec) if observing else cs), log

        c, logs = jax.lax.scan(sub, c, None, length=substeps)
        # the digital feedback returns the measurement (`now` is a State)
        return (c._replace(held=now) if shape.delay else c), logs  # type: ignore[arg-type]

    return Program(init, body, finish, shape.n_iter)
