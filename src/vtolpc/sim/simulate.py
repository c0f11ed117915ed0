"""Closed-loop simulation of the rigid body (paper eq. 1-2) under a composed controller.

Two control modes:

``continuous``
    The feedback is evaluated at every Runge-Kutta stage: a true fourth-order integration of
    the continuous closed loop (the paper's setting). The integral state ``z`` is part of the
    integrated state.
``digital``
    The feedback is sampled at ``control_rate`` Hz and held (zero-order hold) while the plant
    is integrated with ``dt``, which must divide the sample period. The integral state is
    updated at the sample instants, ``z_{k+1} = z_k + T_s phi_k`` (forward Euler, as an embedded
    controller does).

Perturbations (GitHub issue 4; :mod:`vtolpc.model.disturbances`, :mod:`vtolpc.model.actuators`)
-------------------------------------------------------------------------
``simulate(..., disturbance=, measurement=, actuator=, delay=, seed=)`` runs a second compiled
loop, :func:`_run_perturbed`; without them the original loop :func:`_run` runs unchanged.

* Plant disturbances add a force (inertial) and a torque (body) at every RK stage; their
  piecewise-constant parts (random samples, steps) are evaluated once per plant step at its start
  time, so the four stages of a step see the same value.
* Measurement noise: the controller (and so its integral state) sees the measured state. Under
  digital control it is resampled at every control sample; under continuous control "the
  controller's rate" is ``measurement.rate`` (default 1 kHz): the sample holding at each plant
  step's start time is used by all stages of that step (piecewise constant).
* ``delay=True`` (digital only): the controller at sample ``k`` uses the measurement of sample
  ``k - 1`` (at ``k = 0`` its own).
* The actuator maps the commanded ``(u, tau)`` through the quadrotor mixer with rotor limits, or
  through first-order rotor lag, whose rotor torques then join the integrated state.
* Randomness: ``key = PRNGKey(seed)``; the disturbance uses ``fold_in(key, 0)`` and the
  measurement ``fold_in(key, 1)`` (then one stream per source and per sample index), so a run is a
  deterministic function of the seed, bit-identical when repeated.

The plant step is the fourth-order Lie-group Runge-Kutta method of :mod:`vtolpc.sim.integrate`, so the
attitude stays on SO(3). Runs are compiled once per (controller structure, step count, mode)
and reused; gains, vehicle and initial state are traced arguments, so changing them does not
recompile.

Engines
-------
The unperturbed step (:func:`_unperturbed_step`) runs either in XLA (:func:`_run`, a
``lax.scan``) or compiled to C++ by :mod:`vtolpc.engines.native` (:func:`_run_native`, the same step's
jaxpr, with its logs written at every iteration; gains, vehicle and ``dt`` are read by the
kernel at run time, so they do not rebuild it either). ``engine="auto"`` takes the native one
where it can run; ``Trajectory.meta["engine"]`` records which ran.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.model.actuators import QuadrotorMixer
from vtolpc.control.composition import AbstractController, ControlOutput
from vtolpc.model.disturbances import AbstractDisturbance, MeasurementNoise, describe_perturbation, sample_index
from vtolpc.sim.integrate import rkmk4_step
from vtolpc.sim.trajectory import Trajectory
from vtolpc.model.vehicle import State, Vehicle, check_state, rigid_body_rates

__all__ = ["simulate", "SimulationDiverged", "DivergenceBounds", "SimulationConfig"]



class SimulationDiverged(RuntimeError):
    """The closed loop left the bounded region (or produced NaN); carries the time and state."""

    def __init__(self, message, time, state, trajectory=None):
        super().__init__(message)
        self.time = time
        self.state = state
        self.trajectory = trajectory


@dataclasses.dataclass(frozen=True)
class DivergenceBounds:
    """A run is declared divergent when a state is not finite or leaves these bounds."""

    position: float = 1e5  # m
    velocity: float = 1e4  # m/s
    angular_velocity: float = 1e4  # rad/s


@dataclasses.dataclass(frozen=True)
class SimulationConfig:
    """Validated time-stepping settings (see :func:`simulate`)."""

    t_final: float
    dt: float
    control: str
    control_rate: float | None
    n_steps: int
    substeps: int

    @classmethod
    def make(cls, t_final, dt, control, control_rate):
        for name, val in (("t_final", t_final), ("dt", dt)):
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be a finite number of seconds > 0, got {val!r}.")
        n = round(t_final / dt)
        if n < 1 or abs(n * dt - t_final) > 1e-9 * max(1.0, t_final):
            raise ValueError(f"t_final = {t_final:g} s must be a whole number of steps dt = {dt:g} s.")
        if control == "continuous":
            if control_rate is not None:
                raise ValueError("control_rate applies to control='digital' only.")
            return cls(float(t_final), float(dt), control, None, int(n), 1)
        if control != "digital":
            raise ValueError(f"control must be 'continuous' or 'digital', got {control!r}.")
        if control_rate is None:
            raise ValueError("control='digital' needs control_rate (Hz), e.g. 1000.")
        if not (isinstance(control_rate, (int, float)) and math.isfinite(control_rate) and control_rate > 0):
            raise ValueError(f"control_rate must be a finite rate in Hz > 0, got {control_rate!r}.")
        period = 1.0 / control_rate
        sub = round(period / dt)
        if sub < 1 or abs(sub * dt - period) > 1e-9 * period:
            raise ValueError(
                f"dt = {dt:g} s must divide the control period 1/{control_rate:g} Hz = {period:g} s "
                f"(choose dt = {period:g}/k for an integer k)."
            )
        if n % sub:
            raise ValueError(f"t_final = {t_final:g} s must be a whole number of control periods ({period:g} s).")
        return cls(float(t_final), float(dt), control, float(control_rate), int(n), int(sub))


def _closed_loop_field(controller: AbstractController, plant: Vehicle):
    """Vector field of the continuous closed loop on ``(R, (x, v, w, z))``."""

    def field(R, y):
        x, v, w, z = y
        out = controller(State(x, v, R, w), z)
        x_dot, v_dot, w_dot = rigid_body_rates(plant, State(x, v, R, w), out.thrust, out.torque)
        return w, (x_dot, v_dot, w_dot, out.z_dot), out

    return field


def _held_input_field(plant: Vehicle, thrust, torque):
    """Vector field of the plant alone under a held input; ``z`` is constant between samples."""

    def field(R, y):
        x, v, w, z = y
        x_dot, v_dot, w_dot = rigid_body_rates(plant, State(x, v, R, w), thrust, torque)
        return w, (x_dot, v_dot, w_dot, jnp.zeros_like(z)), None

    return field


def _log(R, y, out: ControlOutput):
    x, v, w, z = y
    return dict(x=x, v=v, R=R, w=w, z=z, out=out)


# XLA's CPU runtime runs a loop body's kernels one after another on the calling thread only
# while every buffer the body touches is small (about 512 bytes); a body that writes into the
# trajectory arrays is handed to a thread pool instead, which for a body of a few hundred tiny
# kernels costs more than the arithmetic. So the steps run in blocks: an inner loop of a few steps
# logs into small per-block buffers, and the outer loop packs each block into one flat row.
_SMALL_BUFFER_BYTES = 512


def _block_length(n: int, bytes_per_step: int) -> int:
    limit = max(1, _SMALL_BUFFER_BYTES // max(bytes_per_step, 1))
    return max(k for k in range(1, min(limit, n) + 1) if n % k == 0)


def _scan_logged(step, carry, n: int):
    """``lax.scan(step, carry, None, length=n)`` with the per-step logs kept off the hot loop."""
    log_shape = jax.eval_shape(lambda c: step(c, None)[1], carry)
    leaves, treedef = jax.tree_util.tree_flatten(log_shape)
    per_step = max(leaf.size * leaf.dtype.itemsize for leaf in leaves)
    k = _block_length(n, per_step)

    def block(c, _):
        c, logs = jax.lax.scan(step, c, None, length=k)
        return c, jnp.concatenate([a.reshape(-1) for a in jax.tree_util.tree_leaves(logs)])

    carry, flat = jax.lax.scan(block, carry, None, length=n // k)
    out, offset = [], 0
    for leaf in leaves:
        size = k * leaf.size
        a = flat[:, offset : offset + size].reshape((n // k, k) + leaf.shape)
        out.append(a.reshape((n,) + leaf.shape))
        offset += size
    return carry, jax.tree_util.tree_unflatten(treedef, out)


def _iterations(n_steps, substeps, control):
    """Loop iterations for ``n_steps`` plant steps: one per plant step (continuous) or per control
    period of ``substeps`` plant steps (digital)."""
    return n_steps if control == "continuous" else n_steps // substeps


def _unperturbed_step(controller, plant, dt, *, substeps, control):
    """One iteration of the unperturbed loop, ``(R, y) -> ((R, y), logs)``: a plant step under
    continuous control, or a control period of ``substeps`` plant steps (logs with a leading
    ``substeps`` axis) under digital control. Run by :func:`_run` (XLA) and :func:`_run_native`."""
    if control == "continuous":
        field = _closed_loop_field(controller, plant)

        def step(carry):
            R, y = carry
            R1, y1, out = rkmk4_step(field, R, y, dt)
            return (R1, y1), _log(R, y, out)

        return step
    period = dt * substeps

    def sample(carry):
        R, y = carry
        x, v, w, z = y
        out = controller(State(x, v, R, w), z)
        field = _held_input_field(plant, out.thrust, out.torque)

        def sub(c, _):
            Rs, ys = c
            R1, y1, _ = rkmk4_step(field, Rs, ys, dt)
            return (R1, y1), _log(Rs, ys, out)

        (R1, y1), logs = jax.lax.scan(sub, (R, y), None, length=substeps)
        x1, v1, w1, _ = y1
        return (R1, (x1, v1, w1, z + period * out.z_dot)), logs

    return sample


def _with_final(controller, carry, logs, n_steps):
    """The logs as ``n_steps + 1`` samples: the digital blocks flattened, the final state appended
    with the controller evaluated there."""
    R_end, y_end = carry
    x, v, w, z = y_end
    final = _log(R_end, y_end, controller(State(x, v, R_end, w), z))
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a.reshape((n_steps,) + b.shape), b[None]], axis=0), logs, final)


@functools.partial(jax.jit, static_argnames=("n_steps", "substeps", "control"))
def _run(controller, plant, state0, z0, dt, *, n_steps, substeps, control):
    step = _unperturbed_step(controller, plant, dt, substeps=substeps, control=control)
    n_iter = _iterations(n_steps, substeps, control)
    carry, logs = _scan_logged(lambda c, _: step(c), (state0.R, (state0.x, state0.v, state0.w, z0)), n_iter)
    return _with_final(controller, carry, logs, n_steps)


_finish_native = jax.jit(_with_final, static_argnames=("n_steps",))


def _run_native(controller, plant, state0, z0, dt, *, n_steps, substeps, control):
    """:func:`_run` on the native engine (:mod:`vtolpc.engines.native`): the same step, compiled to C++
    with its logs written at every iteration; the final sample in JAX."""
    from vtolpc.engines.native import NativeLoop, cached_loop, structure_key

    carry0 = (np.asarray(state0.R, float), tuple(np.asarray(a, float) for a in (state0.x, state0.v, state0.w, z0)))
    n_iter = _iterations(n_steps, substeps, control)
    params = (controller, plant, np.float64(dt))  # read at run time: a new gain or dt does not recompile
    key = ("simulate", structure_key(params, np.float64), substeps, control, np.shape(z0))

    def body(p, carry):
        return _unperturbed_step(p[0], p[1], p[2], substeps=substeps, control=control)(carry)

    loop = cached_loop(key, None, lambda: NativeLoop(body, carry0, np.float64, logged=True, params=params))
    batched = jax.tree_util.tree_map(lambda a: a[None], carry0)
    carry, logs = loop(batched, n_iter, params=params)
    carry, logs = jax.tree_util.tree_map(lambda a: a[0], (carry, logs))
    return _finish_native(controller, carry, logs, n_steps)


# ----------------------------------------------------------------------------- perturbed runs
_DEFAULT_NOISE_RATE = 1000.0  # Hz: measurement resampling under continuous control


def _zero_perturbation():
    return jnp.zeros(3), jnp.zeros(3)


def perturbed_program(
    controller, plant, dt, disturbance, measurement, actuator, key, *, n_steps, substeps, control, delay, noise_rate
):
    """The perturbed closed loop (disturbances, measurement noise, actuator model, delay) as
    ``(init, step, n_iter, final)``, shared by :func:`_run_perturbed` (which logs every step) and
    the batched simulator of ``vtolpc verify`` (which folds them into running summaries).

    * ``init(state0, z0, rotor0) -> carry``;
    * ``step(carry, None) -> (carry, log)``: one plant step (continuous) or one control period of
      ``substeps`` plant steps (digital; every leaf of ``log`` then has a leading ``substeps``
      axis); ``log`` holds the state at each plant step's start (``x, v, R, w, z, r``), the
      controller output ``out`` in force there, the applied ``u, tau`` and the disturbance ``F, M``;
    * ``n_iter``: the number of ``step`` calls for ``n_steps`` plant steps;
    * ``final(carry) -> log`` at ``t = n_steps dt`` (the controller re-evaluated there).

    The Euclidean state is ``y = (x, v, w, z, r, t)``: ``r`` the rotor torques (shape (0,)
    without rotor lag) and ``t`` the time (``t' = 1``, so every RK stage knows its time; it is reset
    to ``k dt`` at the start of step ``k``).
    """
    dist_key = jax.random.fold_in(key, 0)
    meas_key = jax.random.fold_in(key, 1)
    lag = actuator is not None and actuator.time_constant is not None

    def measure(state, index):
        if measurement is None:
            return state
        return measurement.apply(state, measurement.sample(index, meas_key))

    def held_disturbance(t):
        return () if disturbance is None else disturbance.hold(t, dist_key)

    def disturb(t, state, held):
        return _zero_perturbation() if disturbance is None else disturbance(t, state, held)

    def actuate(thrust, torque, r):
        """Applied ``(u, tau)`` and ``r'`` for a command and the rotor state."""
        if actuator is None:
            return thrust, torque, jnp.zeros_like(r)
        if not lag:
            u, tau = actuator(thrust, torque)
            return u, tau, jnp.zeros_like(r)
        u, tau = actuator.wrench(r)
        return u, tau, (actuator.allocate(thrust, torque) - r) * (1.0 / actuator.time_constant)

    def plant_rates(state, thrust, torque, t, held):
        force, dtorque = disturb(t, state, held)
        x_dot, v_dot, w_dot = rigid_body_rates(plant, state, thrust, torque + dtorque)
        return (x_dot, v_dot + force * (1.0 / plant.mass), w_dot), (force, dtorque)

    def log(R, y, out, applied, dist):
        x, v, w, z, r, _ = y
        return dict(x=x, v=v, R=R, w=w, z=z, out=out, u=applied[0], tau=applied[1], r=r, F=dist[0], M=dist[1])

    def initial_y(state0, z0, rotor0):
        return (state0.x, state0.v, state0.w, z0, rotor0, jnp.zeros((), state0.x.dtype))

    def final_log(R, y, out):
        x, v, w, z, r, _ = y
        u, tau, _ = actuate(out.thrust, out.torque, r)
        t_end = n_steps * dt
        s = State(x, v, R, w)
        return log(R, y, out, (u, tau), disturb(t_end, s, held_disturbance(t_end)))

    if control == "continuous":

        def init(state0, z0, rotor0):
            return (state0.R, initial_y(state0, z0, rotor0), jnp.zeros((), jnp.int32))

        def step(carry, _):
            R, y, k = carry
            t_k = k * dt  # float64: the same noise and gust samples whatever the state's dtype
            y = y[:5] + (t_k.astype(y[5].dtype),)
            held = held_disturbance(t_k)
            index = sample_index(t_k, noise_rate)

            def field(Rs, ys):
                x, v, w, z, r, t = ys
                s = State(x, v, Rs, w)
                out = controller(measure(s, index), z)
                u, tau, r_dot = actuate(out.thrust, out.torque, r)
                (x_dot, v_dot, w_dot), dist = plant_rates(s, u, tau, t, held)
                return w, (x_dot, v_dot, w_dot, out.z_dot, r_dot, jnp.ones((), t.dtype)), (out, (u, tau), dist)

            R1, y1, (out, applied, dist) = rkmk4_step(field, R, y, dt)
            return (R1, y1, k + 1), log(R, y, out, applied, dist)

        def final(carry):
            R, y, _ = carry
            x, v, w, z, _, _ = y
            out = controller(measure(State(x, v, R, w), sample_index(n_steps * dt, noise_rate)), z)
            return final_log(R, y, out)

        return init, step, n_steps, final

    period = dt * substeps

    def init(state0, z0, rotor0):
        return (state0.R, initial_y(state0, z0, rotor0), jnp.zeros((), jnp.int32), measure(state0, 0))

    def step(carry, _):
        R, y, j, prev = carry
        x, v, w, z, r, _ = y
        now = measure(State(x, v, R, w), j)
        out = controller(prev if delay else now, z)

        def sub(c, i):
            Rs, ys = c
            t0 = (j * substeps + i) * dt  # float64, as above
            ys = ys[:5] + (t0.astype(ys[5].dtype),)
            held = held_disturbance(t0)

            def field(Rf, yf):
                xf, vf, wf, zf, rf, tf = yf
                s = State(xf, vf, Rf, wf)
                u, tau, r_dot = actuate(out.thrust, out.torque, rf)
                (x_dot, v_dot, w_dot), dist = plant_rates(s, u, tau, tf, held)
                return wf, (x_dot, v_dot, w_dot, jnp.zeros_like(zf), r_dot, jnp.ones((), tf.dtype)), ((u, tau), dist)

            R1, y1, (applied, dist) = rkmk4_step(field, Rs, ys, dt)
            return (R1, y1), log(Rs, ys, out, applied, dist)

        (R1, y1), logs = jax.lax.scan(sub, (R, y), jnp.arange(substeps, dtype=jnp.int32))
        x1, v1, w1, _, r1, t1 = y1
        return (R1, (x1, v1, w1, z + period * out.z_dot, r1, t1), j + 1, now), logs

    def final(carry):
        R, y, j, prev = carry
        x, v, w, z, _, _ = y
        now = measure(State(x, v, R, w), j)
        return final_log(R, y, controller(prev if delay else now, z))

    return init, step, _iterations(n_steps, substeps, control), final


@functools.partial(jax.jit, static_argnames=("n_steps", "substeps", "control", "delay", "noise_rate"))
def _run_perturbed(
    controller, plant, state0, z0, dt, disturbance, measurement, actuator, key, rotor0,
    *, n_steps, substeps, control, delay, noise_rate,
):
    """:func:`_run` with plant disturbances, measurement noise, actuator model and delay
    (:func:`perturbed_program`), logging every plant step."""
    init, step, n_iter, final = perturbed_program(
        controller, plant, dt, disturbance, measurement, actuator, key,
        n_steps=n_steps, substeps=substeps, control=control, delay=delay, noise_rate=noise_rate,
    )
    carry, logs = _scan_logged(step, init(state0, z0, rotor0), n_iter)
    if control != "continuous":
        logs = jax.tree_util.tree_map(lambda a: a.reshape((n_steps,) + a.shape[2:]), logs)
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b[None]], axis=0), logs, final(carry))


def simulate(
    controller: AbstractController,
    initial: State,
    *,
    plant: Vehicle | None = None,
    t_final: float = 30.0,
    dt: float = 1e-3,
    control: Literal["continuous", "digital"] = "continuous",
    control_rate: float | None = None,
    z0=None,
    bounds: DivergenceBounds = DivergenceBounds(),
    meta: dict | None = None,
    disturbance: AbstractDisturbance | None = None,
    measurement: MeasurementNoise | None = None,
    actuator: QuadrotorMixer | None = None,
    delay: bool = False,
    seed: int = 0,
    rotor0=None,
    engine: str = "auto",
) -> Trajectory:
    """Simulate the closed loop of the paper's eq. (1)-(2) under ``controller``.

    Parameters
    ----------
    controller : AbstractController
        The feedback, usually a :class:`PositionController` (eq. 6); it uses its own nominal vehicle.
    initial : State
        Initial ``(x, v, R, w)``; validated (finite, ``R`` a rotation).
    plant : Vehicle, optional
        The simulated vehicle; defaults to the controller's nominal one.
    t_final, dt : float
        Duration and plant step (s); ``t_final`` must be a whole number of steps.
    control : {"continuous", "digital"}
        See the module docstring.
    control_rate : float, optional
        Controller rate in Hz for ``control="digital"``; ``dt`` must divide ``1/control_rate``.
    z0 : array, optional
        Initial internal state (default: ``controller.initial_integral_state_at(initial)``, which
        lets a controller start its filters or held heading from the initial state).
    bounds : DivergenceBounds
        A run leaving these bounds (or producing NaN) raises :class:`SimulationDiverged`.
    meta : dict, optional
        Extra JSON-serialisable description stored in the trajectory.
    disturbance : AbstractDisturbance, optional
        Force (inertial) and torque (body) added to the plant (:mod:`vtolpc.model.disturbances`).
    measurement : MeasurementNoise, optional
        The controller sees the measured state (its integral state runs on it). Noise is
        resampled at every control sample (digital) or at ``measurement.rate`` Hz, default
        1000 Hz, piecewise constant and indexed from each plant step's start (continuous).
    actuator : QuadrotorMixer, optional
        Rotor mixing, limits (priority: thrust, roll/pitch, then yaw) and optional rotor lag.
        ``Trajectory.u, tau`` are then the *applied* inputs and the controller's commands are in
        ``diagnostics["thrust_command"], ["torque_command"]``.
    delay : bool
        ``control="digital"`` only: the controller uses the measurement of the previous sample.
    seed : int
        Root of every random stream (``jax.random.PRNGKey(seed)``; disturbance ``fold_in(key, 0)``,
        measurement ``fold_in(key, 1)``); the same seed gives a bit-identical trajectory.
    rotor0 : (4,), optional
        Initial rotor torques with rotor lag (default: the clipped hover at ``plant.mass * g``).
    engine : ``"auto"`` (default), ``"native"`` or ``"xla"``
        What runs the unperturbed loop: XLA's ``lax.scan``, or the same step compiled to C++ by
        :mod:`vtolpc.engines.native` (many times faster; a C++ compiler is needed; the gains are read at
        run time, so a new gain does not recompile); ``"auto"``: native where it can run, else XLA.
        Perturbed runs always use XLA. ``Trajectory.meta["engine"]`` says which ran (and
        ``meta["engine_note"]`` why ``"auto"`` fell back).

    With none of ``disturbance, measurement, actuator, delay`` (a measurement model whose bounds
    and bias are all zero counts as none) the unperturbed simulator runs: the same compiled code
    as before these options existed. A zero disturbance or an unlimited mixer without lag gives a
    trajectory bit-identical to the unperturbed run on ``engine="xla"`` (adding an exact zero
    changes no floating-point value; the native engine's agrees with it to rounding).

    Returns
    -------
    Trajectory
        ``N = t_final/dt + 1`` samples from ``t = 0`` to ``t_final``.

    Raises
    ------
    ValueError
        Bad settings or initial state.
    SimulationDiverged
        The state became non-finite or left ``bounds``; the error names the time and state.
    """
    if not isinstance(controller, AbstractController):
        raise TypeError(
            f"controller must be a PositionController (or another AbstractController), got {type(controller).__name__}."
        )
    if engine not in ("auto", "native", "xla"):
        raise ValueError(f"engine must be 'auto', 'native' or 'xla', got {engine!r}.")
    cfg = SimulationConfig.make(t_final, dt, control, control_rate)
    initial = check_state(State(*initial), "initial state")
    plant = controller.vehicle if plant is None else plant
    if not isinstance(plant, Vehicle):
        raise TypeError(f"plant must be a Vehicle, got {type(plant).__name__}.")
    z0 = controller.initial_integral_state_at(initial) if z0 is None else jnp.asarray(z0, dtype=float)
    if z0.shape != (controller.integral_dim,):
        raise ValueError(f"z0 must have shape ({controller.integral_dim},), got {z0.shape}.")
    if isinstance(measurement, MeasurementNoise) and measurement.is_zero:
        measurement = None  # all bounds and the bias zero: the controller sees the true state
    perturbed = not (disturbance is None and measurement is None and actuator is None and not delay)
    extra = {}
    if not perturbed:
        from vtolpc.engines import run_engine

        steps = dict(n_steps=cfg.n_steps, substeps=cfg.substeps, control=cfg.control)
        logs, ran = run_engine(
            engine,
            lambda: _run_native(controller, plant, initial, z0, cfg.dt, **steps),
            lambda: _run(controller, plant, initial, z0, cfg.dt, **steps),
        )
        logs = jax.device_get(logs)
        out = logs.pop("out")
        u, tau = np.asarray(out.thrust), np.asarray(out.torque)
    else:
        from vtolpc.engines import perturbed_engine

        ran = perturbed_engine(engine)
        key, rotor0, noise_rate = _check_perturbations(
            cfg, plant, disturbance, measurement, actuator, delay, seed, rotor0
        )
        logs = _run_perturbed(
            controller, plant, initial, z0, cfg.dt, disturbance, measurement, actuator, key, rotor0,
            n_steps=cfg.n_steps, substeps=cfg.substeps, control=cfg.control, delay=bool(delay), noise_rate=noise_rate,
        )
        logs = jax.device_get(logs)
        out = logs.pop("out")
        u, tau = np.asarray(logs.pop("u")), np.asarray(logs.pop("tau"))
        extra = {
            "thrust_command": np.asarray(out.thrust),
            "torque_command": np.asarray(out.torque),
            "disturbance_force": np.asarray(logs.pop("F")),
            "disturbance_torque": np.asarray(logs.pop("M")),
        }
        r = np.asarray(logs.pop("r"))
        if r.shape[1]:
            extra["rotor_torques"] = r
        meta = {
            **(meta or {}),
            "perturbations": {
                "seed": int(seed),
                "delay": bool(delay),
                "measurement_rate": None if measurement is None else (cfg.control_rate if cfg.control == "digital" else noise_rate),
                "disturbance": describe_perturbation(disturbance),
                "measurement": describe_perturbation(measurement),
                "actuator": describe_perturbation(actuator),
            },
        }
    t = np.arange(cfg.n_steps + 1) * cfg.dt
    traj = Trajectory(
        t=t,
        x=logs["x"],
        v=logs["v"],
        R=logs["R"],
        w=logs["w"],
        z=logs["z"],
        u=u,
        tau=tau,
        diagnostics={**{k: np.asarray(getattr(out, k)) for k in ("Td", "Rr", "wr", "wr_dot", "Rt", "wt", "tau_d")}, **extra},
        meta={
            **(meta or {}),
            **ran.as_dict(),
            "simulation": dataclasses.asdict(cfg),
            "plant": plant.to_dict(),
            "target": {
                "position": np.asarray(controller.target.position).tolist(),
                "attitude": np.asarray(controller.target.attitude).tolist(),
            },
        },
    )
    _check_divergence(traj, bounds)
    return traj


def _check_perturbations(cfg, plant, disturbance, measurement, actuator, delay, seed, rotor0):
    """Validate the perturbation arguments; returns the root key, the initial rotors and the noise rate."""
    if disturbance is not None and not isinstance(disturbance, AbstractDisturbance):
        raise TypeError(f"disturbance must be an AbstractDisturbance, got {type(disturbance).__name__}.")
    if measurement is not None and not isinstance(measurement, MeasurementNoise):
        raise TypeError(f"measurement must be a MeasurementNoise, got {type(measurement).__name__}.")
    if actuator is not None and not isinstance(actuator, QuadrotorMixer):
        raise TypeError(f"actuator must be a QuadrotorMixer, got {type(actuator).__name__}.")
    if delay and cfg.control != "digital":
        raise ValueError("delay (one-sample measurement delay) applies to control='digital' only.")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**32:
        raise ValueError(f"seed must be an integer in [0, 2**32), got {seed!r}.")
    key = jax.random.PRNGKey(int(seed))
    lag = actuator is not None and actuator.time_constant is not None
    if not lag:
        if rotor0 is not None:
            raise ValueError("rotor0 applies only with an actuator that has a time_constant (rotor lag).")
        rotor0 = jnp.zeros((0,))
    elif rotor0 is None:
        rotor0 = actuator.hover_rotors(plant.mass * plant.gravity)
    else:
        rotor0 = jnp.asarray(rotor0, dtype=float)
        if rotor0.shape != (4,) or not bool(jnp.all(jnp.isfinite(rotor0))):
            raise ValueError(f"rotor0 must be 4 finite rotor torques, got {np.asarray(rotor0).tolist()}.")
    rate = _DEFAULT_NOISE_RATE if measurement is None or measurement.rate is None else measurement.rate
    return key, rotor0, float(rate)


def _check_divergence(traj: Trajectory, bounds: DivergenceBounds) -> None:
    finite = (
        np.all(np.isfinite(traj.x), axis=1)
        & np.all(np.isfinite(traj.v), axis=1)
        & np.all(np.isfinite(traj.w), axis=1)
        & np.all(np.isfinite(traj.R.reshape(len(traj), 9)), axis=1)
        & np.all(np.isfinite(traj.u[:, None]), axis=1)
    )
    with np.errstate(invalid="ignore"):
        inside = (
            (np.linalg.norm(traj.x, axis=1) <= bounds.position)
            & (np.linalg.norm(traj.v, axis=1) <= bounds.velocity)
            & (np.linalg.norm(traj.w, axis=1) <= bounds.angular_velocity)
        )
    bad = ~(finite & inside)
    if not bad.any():
        return
    k = int(np.argmax(bad))
    j = max(k - 1, 0)
    what = "a non-finite value (NaN/inf)" if not finite[k] else "the divergence bounds"
    raise SimulationDiverged(
        f"simulation diverged at t = {traj.t[k]:.6g} s ({what}); last good state at t = {traj.t[j]:.6g} s: "
        f"x = {np.round(traj.x[j], 4).tolist()}, v = {np.round(traj.v[j], 4).tolist()}, "
        f"w = {np.round(traj.w[j], 4).tolist()}, thrust = {traj.u[j]:.4g}",
        time=float(traj.t[k]),
        state=State(traj.x[j], traj.v[j], traj.R[j], traj.w[j]),
        trajectory=traj,
    )
