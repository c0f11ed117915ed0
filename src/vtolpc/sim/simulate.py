"""Closed-loop simulation of the rigid body (paper eq. 1-2) under a composed controller, logging
every plant step.

:func:`simulate` runs the one closed loop of :mod:`vtolpc.sim.loop` (control modes, perturbations,
randomness: see there) with the logging observer (:class:`vtolpc.sim.observers.Log`); divergence
follows the rule of :mod:`vtolpc.sim.divergence`. Runs are compiled once per (controller
structure, step count, mode, perturbation structure) and reused; gains, vehicle, bounds and
initial state are traced arguments, so changing them does not recompile.

Engines
-------
The loop runs either in XLA (:func:`_run_xla`, a ``lax.scan``) or compiled to C++ by
:mod:`vtolpc.engines` (:func:`_run_native`, the same ``body``, with its logs written at every
iteration; gains, vehicle, perturbation modules, ``dt`` and bounds are read by the kernel at run
time, so they do not rebuild it either; the random keys are part of the carry and the native
engine draws JAX's streams bit for bit, :mod:`vtolpc.engines.random`). ``engine="auto"`` takes
the native one where it can run. ``Trajectory.meta["engine"]`` records which ran.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.composition import AbstractController
from vtolpc.engines import cached_loop, run_engine, structure_key
from vtolpc.engines.warm import warm_call, warm_loop
from vtolpc.estimation import AbstractEstimator
from vtolpc.model.actuators import QuadrotorMixer, ThrustTorqueLimits
from vtolpc.model.disturbances import AbstractDisturbance, MeasurementNoise, describe_perturbation
from vtolpc.model.sensors import Sensors
from vtolpc.model.vehicle import State, Vehicle, check_state
from vtolpc.sim.config import SimulationConfig
from vtolpc.sim.divergence import DivergenceBounds, SimulationDiverged, diverged_error
from vtolpc.sim.estimators import check_estimation
from vtolpc.sim.loop import LoopParams, LoopShape, closed_loop
from vtolpc.sim.observers import Log
from vtolpc.sim.perturbations import active_measurement, check_perturbations, is_perturbed
from vtolpc.sim.trajectory import Trajectory

__all__ = ["simulate", "SimulationDiverged", "DivergenceBounds", "SimulationConfig"]

_DIAGNOSTICS = ("Td", "Rr", "wr", "wr_dot", "Rt", "wt", "tau_d")
# an estimator's records and the diagnostics they become
_ESTIMATES = (
    ("x_hat", "estimate_x"),
    ("v_hat", "estimate_v"),
    ("R_hat", "estimate_R"),
    ("w_hat", "estimate_w"),
    ("gyro_bias", "gyro_bias"),
    ("gyro_bias_hat", "gyro_bias_estimate"),
)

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


def _with_final(params, shape, carry, logs):
    """The logs as ``n_steps + 1`` samples (the digital blocks flattened, the final record
    appended) and the divergence record ``(bad_step, bad_cause)``."""
    final = closed_loop(params, Log(), shape).finish(carry)
    n = shape.n_steps
    logs = jax.tree_util.tree_map(
        lambda a, b: jnp.concatenate([a.reshape((n,) + b.shape), b[None]], axis=0), logs, final
    )
    return logs, (carry.bad_step, carry.bad_cause)


@functools.partial(jax.jit, static_argnames=("shape",))
def _run_xla(params, state0, z0, rotor0, key, estimate0=None, *, shape):
    program = closed_loop(params, Log(), shape)
    carry0 = program.init(state0, z0, rotor0, key, estimate0)
    carry, logs = _scan_logged(lambda c, _: program.body(c), carry0, program.n_iter)
    return _with_final(params, shape, carry, logs)


def _run_native(params, state0, z0, rotor0, key, estimate0=None, *, shape):
    """:func:`_run_xla` on the native engine: the same ``body``, compiled to C++ with its logs
    written at every iteration; ``init`` and the final sample in JAX (the final sample's
    executable kept with the loop, so that a warm process neither traces nor compiles it,
    :mod:`vtolpc.engines.warm`)."""
    carry0 = jax.device_get(_init_native(params, state0, z0, rotor0, key, estimate0, shape=shape))
    # read at run time: a new gain, dt, bound or perturbation does not recompile
    runtime = params._replace(dt=np.float64(params.dt), bounds=np.asarray(params.bounds, np.float64))
    key = ("simulate", structure_key(runtime, np.float64), shape.body_key, np.shape(z0))

    def body(p, carry):
        return closed_loop(p, Log(), shape).body(carry)

    loop = cached_loop(key, None, lambda: warm_loop(body, carry0, np.float64, key=key, params=runtime, logged=True))
    batched = jax.tree_util.tree_map(lambda a: a[None], carry0)
    carry, logs = loop(batched, shape.n_iter, params=runtime)
    carry, logs = jax.tree_util.tree_map(lambda a: a[0], (carry, logs))
    # the final sample and the logs in one program, as before (XLA's fusion of the two sets its
    # rounding), over flat leaves: an executable of plain arguments can be kept on disk
    args, treedef = jax.tree_util.tree_flatten((params, carry, logs))
    avals = ",".join(str(jax.typeof(a)) for a in args)
    name = "final-" + hashlib.sha256(f"{shape}|{avals}".encode()).hexdigest()[:16]

    def final(*leaves):
        p, c, logged = treedef.unflatten(leaves)
        return _with_final(p, shape, c, logged)

    return warm_call(loop, name, lambda: jax.jit(final).lower(*args).compile(), args)


@functools.partial(jax.jit, static_argnames=("shape",))
def _init_native(params, state0, z0, rotor0, key, estimate0=None, *, shape):
    return closed_loop(params, Log(), shape).init(state0, z0, rotor0, key, estimate0)


def _run(controller, plant, state0, z0, dt, bounds=DivergenceBounds(), *, n_steps, substeps, control):
    """The unperturbed logged run on XLA (what :func:`simulate` runs; the benchmark times it)."""
    params = LoopParams(controller, plant, dt, bounds.as_tuple())
    return _run_xla(params, state0, z0, (), None, shape=LoopShape(control, substeps, n_steps))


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
    actuator: QuadrotorMixer | ThrustTorqueLimits | None = None,
    delay: bool = False,
    seed: int = 0,
    rotor0=None,
    engine: str = "auto",
    sensors: Sensors | None = None,
    estimator: AbstractEstimator | None = None,
    estimate0: State | None = None,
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
        A run whose state leaves these bounds (or becomes non-finite) raises
        :class:`SimulationDiverged` (the rule of :mod:`vtolpc.sim.divergence`).
    meta : dict, optional
        Extra JSON-serialisable description stored in the trajectory.
    disturbance : AbstractDisturbance, optional
        Force (inertial) and torque (body) added to the plant (:mod:`vtolpc.model.disturbances`).
    measurement : MeasurementNoise, optional
        The controller sees the measured state (its integral state runs on it). Noise is
        resampled at every control sample (digital) or at ``measurement.rate`` Hz, default
        1000 Hz, piecewise constant and indexed from each plant step's start (continuous).
    actuator : QuadrotorMixer or ThrustTorqueLimits, optional
        Rotor mixing, limits (priority: thrust, roll/pitch, then yaw) and optional rotor lag, or
        a thrust and torque range that clips the command.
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
        What runs the loop, perturbed or not: XLA's ``lax.scan``, or the same step compiled to C++
        by :mod:`vtolpc.engines.native` (many times faster; a C++ compiler is needed; the gains are
        read at run time, so a new gain does not recompile; the random streams are XLA's, bit for
        bit); ``"auto"``: native where it can run, else XLA. ``Trajectory.meta["engine"]`` says
        which ran (and ``meta["engine_note"]`` why ``"auto"`` fell back).
    sensors : Sensors, optional
        The IMU, magnetometer and position sensor an ``estimator`` reads (:mod:`vtolpc.model.sensors`;
        their streams are ``fold_in(key, 2)``).
    estimator : AbstractEstimator, optional
        The controller flies on its estimate (:mod:`vtolpc.estimation`; the loop's "Observers in
        the loop"); :class:`~vtolpc.estimation.PassThrough` is the same as none. The estimates
        are in ``diagnostics["estimate_x"], ["estimate_v"], ["estimate_R"], ["estimate_w"]``, the
        gyro's true bias in ``["gyro_bias"]`` and its estimate in ``["gyro_bias_estimate"]``.
    estimate0 : State, optional
        The estimator's initial estimate (default: the true initial state).

    With none of ``disturbance, measurement, actuator, delay`` (a measurement model whose bounds
    and bias are all zero counts as none) the loop has no perturbation code at all (no random
    key, no rotor state; :mod:`vtolpc.sim.loop`). A zero disturbance or an unlimited mixer without lag gives a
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
        The state became non-finite or left ``bounds`` at ``t_k``; the error names ``t_k`` and the
        last good state, and carries the trajectory (frozen at that state from ``t_k`` on).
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
    measurement = active_measurement(measurement)
    sensors, estimator, periods, estimate0 = check_estimation(cfg, sensors, estimator, measurement, estimate0)
    perturbed = estimator is not None or is_perturbed(disturbance, measurement, actuator, delay)
    params = LoopParams(controller, plant, cfg.dt, bounds.as_tuple(), disturbance, measurement, actuator)
    if estimator is not None:
        params = params._replace(sensors=sensors, estimator=estimator)
    if perturbed:
        key, rotor0, noise_rate = check_perturbations(
            cfg, plant, disturbance, measurement, actuator, delay, seed, rotor0
        )
        shape = LoopShape(cfg.control, cfg.substeps, cfg.n_steps, bool(delay), noise_rate, periods)
    else:
        key, rotor0, shape = None, (), LoopShape(cfg.control, cfg.substeps, cfg.n_steps)
    (logs, bad), ran = run_engine(
        engine,
        lambda: _run_native(params, initial, z0, rotor0, key, estimate0, shape=shape),
        lambda: _run_xla(params, initial, z0, rotor0, key, estimate0, shape=shape),
    )
    if perturbed:
        meta = {
            **(meta or {}),
            "perturbations": {
                "seed": int(seed),
                "delay": bool(delay),
                "measurement_rate": None
                if measurement is None
                else (cfg.control_rate if cfg.control == "digital" else noise_rate),
                "disturbance": describe_perturbation(disturbance),
                "measurement": describe_perturbation(measurement),
                "actuator": describe_perturbation(actuator),
                **(
                    {}
                    if estimator is None
                    else {"sensors": describe_perturbation(sensors), "estimator": describe_perturbation(estimator)}
                ),
            },
        }
    logs, (bad_step, bad_cause) = jax.device_get((logs, bad))
    traj = _trajectory(cfg, logs, perturbed)
    reference = controller.describe_reference()
    traj = dataclasses.replace(
        traj,
        diagnostics={**traj.diagnostics, **controller.reference_samples(traj.t, traj.z)},
        meta={
            **(meta or {}),
            **ran.as_dict(),
            "simulation": dataclasses.asdict(cfg),
            "plant": plant.to_dict(),
            "target": {
                "position": np.asarray(controller.target.position).tolist(),
                "attitude": np.asarray(controller.target.attitude).tolist(),
            },
            **({} if reference is None else {"reference": reference}),
        },
    )
    if bad_step >= 0:
        raise diverged_error(traj, bad_step, bad_cause)
    return traj


def _trajectory(cfg: SimulationConfig, logs: dict, perturbed: bool) -> Trajectory:
    """The :class:`Trajectory` of the logged records (``meta`` left empty). A perturbed run's
    ``u, tau`` are the applied inputs, its commands and disturbance go to the diagnostics."""
    out = logs.pop("out")
    n = cfg.n_steps + 1
    extra = {}
    if perturbed:
        extra = {
            "thrust_command": np.asarray(out.thrust),
            "torque_command": np.asarray(out.torque),
            "disturbance_force": np.asarray(logs.get("F", np.zeros((n, 3)))),
            "disturbance_torque": np.asarray(logs.get("M", np.zeros((n, 3)))),
        }
        if "r" in logs:
            extra["rotor_torques"] = np.asarray(logs["r"])
        for log, name in _ESTIMATES:
            if log in logs:
                extra[name] = np.asarray(logs[log])
    return Trajectory(
        t=np.arange(n) * cfg.dt,
        x=logs["x"],
        v=logs["v"],
        R=logs["R"],
        w=logs["w"],
        z=logs["z"],
        u=np.asarray(logs["u"] if perturbed else out.thrust),
        tau=np.asarray(logs["tau"] if perturbed else out.torque),
        diagnostics={**{k: np.asarray(getattr(out, k)) for k in _DIAGNOSTICS}, **extra},
    )
