"""Closed-loop simulation of the rigid body (paper eq. 1-2) under a composed controller, logging
every plant step.

:func:`simulate` runs the one closed loop of :mod:`vtolpc.sim.loop` (control modes, perturbations,
randomness: see there) with the logging recorder (:class:`vtolpc.sim.recorders.Log`); divergence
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
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, PRNGKeyArray, PyTree

from vtolpc.control.base import AbstractController
from vtolpc.control.state import ControllerState
from vtolpc.engines import cached_loop, check_engine, run_engine, structure_key
from vtolpc.engines.warm import warm_call, warm_loop
from vtolpc.model.actuators import QuadrotorMixer
from vtolpc.model.vehicle import State, Vehicle, check_state
from vtolpc.sim.divergence import DivergenceBounds, SimulationDiverged, diverged_error
from vtolpc.sim.loop import Carry, LoopParams, LoopShape, RotorState, closed_loop
from vtolpc.sim.recorders import Log
from vtolpc.sim.spec import Perturbations, SpecError, Timing
from vtolpc.sim.trajectory import Trajectory
from vtolpc.validation import check_seed

__all__ = ["simulate", "SimulationDiverged", "DivergenceBounds", "check_controller_state", "initial_rotors"]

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

_Logged = tuple[dict, tuple[Int[Array, ""], Int[Array, ""]]]
"""A logged run: the records of its ``n_steps + 1`` samples and ``(bad_step, bad_cause)``."""


def _block_length(n: int, bytes_per_step: int) -> int:
    limit = max(1, _SMALL_BUFFER_BYTES // max(bytes_per_step, 1))
    return max(k for k in range(1, min(limit, n) + 1) if n % k == 0)


def _scan_logged(step: Callable[[Carry, None], tuple[Carry, PyTree]], carry: Carry, n: int) -> tuple[Carry, PyTree]:
    """``lax.scan(step, carry, None, length=n)`` with the per-step logs kept off the hot loop."""
    log_shape = jax.eval_shape(lambda c: step(c, None)[1], carry)
    leaves, treedef = jax.tree_util.tree_flatten(log_shape)
    per_step = max(leaf.size * leaf.dtype.itemsize for leaf in leaves)
    k = _block_length(n, per_step)

    def block(c: Carry, _: None) -> tuple[Carry, Float[Array, " m"]]:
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


def _with_final(params: LoopParams, shape: LoopShape, carry: Carry, logs: PyTree) -> _Logged:
    """The logs as ``n_steps + 1`` samples (the digital blocks flattened, the final record
    appended) and the divergence record ``(bad_step, bad_cause)``."""
    final = closed_loop(params, Log(), shape).finish(carry)
    n = shape.n_steps
    logs = jax.tree_util.tree_map(
        lambda a, b: jnp.concatenate([a.reshape((n,) + b.shape), b[None]], axis=0), logs, final
    )
    return logs, (carry.bad_step, carry.bad_cause)


@functools.partial(jax.jit, static_argnames=("shape",))
def _run_xla(
    params: LoopParams,
    state0: State,
    z0: ControllerState,
    rotor0: RotorState,
    key: PRNGKeyArray | None,
    estimate0: State | None = None,
    *,
    shape: LoopShape,
) -> _Logged:
    program = closed_loop(params, Log(), shape)
    carry0 = program.init(state0, z0, rotor0, key, estimate0)
    carry, logs = _scan_logged(lambda c, _: program.body(c), carry0, program.n_iter)
    return _with_final(params, shape, carry, logs)


def _run_native(
    params: LoopParams,
    state0: State,
    z0: ControllerState,
    rotor0: RotorState,
    key: PRNGKeyArray | None,
    estimate0: State | None = None,
    *,
    shape: LoopShape,
) -> _Logged:
    """:func:`_run_xla` on the native engine: the same ``body``, compiled to C++ with its logs
    written at every iteration; ``init`` and the final sample in JAX (the final sample's
    executable kept with the loop, so that a warm process neither traces nor compiles it,
    :mod:`vtolpc.engines.warm`)."""
    carry0 = jax.device_get(_init_native(params, state0, z0, rotor0, key, estimate0, shape=shape))
    # read at run time: a new gain, dt, bound or perturbation does not recompile
    runtime = params._replace(dt=np.float64(params.dt), bounds=np.asarray(params.bounds, np.float64))
    key = ("simulate", structure_key(runtime, np.float64), shape.body_key, _state_shapes(z0))

    def body(p: LoopParams, carry: Carry) -> tuple[Carry, PyTree]:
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

    def final(*leaves: Any) -> _Logged:
        p, c, logged = treedef.unflatten(leaves)
        return _with_final(p, shape, c, logged)

    return warm_call(loop, name, lambda: jax.jit(final).lower(*args).compile(), args)


@functools.partial(jax.jit, static_argnames=("shape",))
def _init_native(
    params: LoopParams,
    state0: State,
    z0: ControllerState,
    rotor0: RotorState,
    key: PRNGKeyArray | None,
    estimate0: State | None = None,
    *,
    shape: LoopShape,
) -> Carry:
    return closed_loop(params, Log(), shape).init(state0, z0, rotor0, key, estimate0)


def _state_shapes(z: ControllerState) -> tuple:
    """The structure and leaf shapes of a controller state (part of a compiled loop's key)."""
    leaves, treedef = jax.tree_util.tree_flatten(z)
    return (str(treedef), tuple(np.shape(a) for a in leaves))


def _run(
    controller: AbstractController,
    plant: Vehicle,
    state0: State,
    z0: ControllerState,
    timing: Timing,
    bounds: DivergenceBounds = DivergenceBounds(),
) -> _Logged:
    """The unperturbed logged run on XLA (what :func:`simulate` runs; the benchmark times it)."""
    params = LoopParams(controller, plant, timing.dt, bounds.as_tuple())
    return _run_xla(params, state0, z0, (), None, shape=LoopShape.of(timing, Perturbations()))


def check_controller_state(
    controller: AbstractController, z0: object, state: State, name: str = "z0"
) -> ControllerState:
    """``z0`` if it is a :class:`ControllerState` of the controller's structure (the parts of
    ``controller.initial_state(state)`` with their shapes), as float arrays; else :class:`SpecError`."""
    like = controller.initial_state(state)
    if not isinstance(z0, ControllerState):
        raise SpecError(
            f"{name} must be a ControllerState (controller.initial_state(...) gives one), got {type(z0).__name__}.",
            name,
        )
    want = {k: np.shape(v) for k, v in like.named().items()}
    got = {k: np.shape(v) for k, v in z0.named().items()}
    if want != got:
        raise SpecError(f"{name} must have the parts {want} of the controller's state, got {got}.", name)
    return jax.tree_util.tree_map(lambda a, b: jnp.asarray(a, jnp.result_type(b)), z0, like)


def initial_rotors(perturbations: Perturbations, plant: Vehicle, rotor0: Float[ArrayLike, " 4"] | None) -> RotorState:
    """The rotors' initial torques under rotor lag (default: the clipped hover at ``plant.mass * g``),
    ``()`` without; :class:`SpecError` for a bad ``rotor0``."""
    if not perturbations.rotor_lag:
        if rotor0 is not None:
            raise SpecError("rotor0 applies only with an actuator that has a time_constant (rotor lag).", "rotor0")
        return ()
    actuator = perturbations.actuator
    if rotor0 is None and isinstance(actuator, QuadrotorMixer):  # only a mixer has a rotor lag
        return actuator.hover_rotors(plant.mass * plant.gravity)
    rotor0 = jnp.asarray(rotor0, dtype=float)
    if rotor0.shape != (4,) or not bool(jnp.all(jnp.isfinite(rotor0))):
        raise SpecError(f"rotor0 must be 4 finite rotor torques, got {np.asarray(rotor0).tolist()}.", "rotor0")
    return rotor0


def simulate(
    controller: AbstractController,
    initial: State,
    timing: Timing | None = None,
    perturbations: Perturbations | None = None,
    *,
    plant: Vehicle | None = None,
    z0: ControllerState | None = None,
    seed: int = 0,
    rotor0: Float[ArrayLike, " 4"] | None = None,
    estimate0: State | None = None,
    bounds: DivergenceBounds = DivergenceBounds(),
    meta: dict | None = None,
    engine: str = "auto",
) -> Trajectory:
    """Simulate the closed loop of the paper's eq. (1)-(2) under ``controller``.

    Parameters
    ----------
    controller : AbstractController
        The feedback, usually a :class:`PositionController` (eq. 6); it uses its own nominal vehicle.
    initial : State
        Initial ``(x, v, R, w)``; validated (finite, ``R`` a rotation).
    timing : Timing
        Horizon, plant step and control mode (:class:`~vtolpc.Timing`; default 30 s at 1 ms,
        continuous control).
    perturbations : Perturbations, optional
        Disturbance, measurement noise or sensors and estimator, actuator, delay
        (:class:`~vtolpc.Perturbations`; default none). With an actuator ``Trajectory.u, tau``
        are the *applied* inputs and the controller's commands are in
        ``diagnostics["thrust_command"], ["torque_command"]``; with an estimator the estimates
        are in ``diagnostics["estimate_x"], ["estimate_v"], ["estimate_R"], ["estimate_w"]``, the
        gyro's true bias in ``["gyro_bias"]`` and its estimate in ``["gyro_bias_estimate"]``.
    plant : Vehicle, optional
        The simulated vehicle; defaults to the controller's nominal one.
    z0 : ControllerState, optional
        Initial controller state (default: ``controller.initial_state(initial)``, which lets a
        controller start its filters, held heading or hybrid logic from the initial state).
    seed : int
        Root of every random stream (``jax.random.PRNGKey(seed)``; disturbance ``fold_in(key, 0)``,
        measurement ``fold_in(key, 1)``, sensors ``fold_in(key, 2)``); the same seed gives a
        bit-identical trajectory.
    rotor0 : (4,), optional
        Initial rotor torques with rotor lag (default: the clipped hover at ``plant.mass * g``).
    estimate0 : State, optional
        The estimator's initial estimate (default: the true initial state).
    bounds : DivergenceBounds
        A run whose state leaves these bounds (or becomes non-finite) raises
        :class:`SimulationDiverged` (the rule of :mod:`vtolpc.sim.divergence`).
    meta : dict, optional
        Extra JSON-serialisable description stored in the trajectory.
    engine : ``"auto"`` (default), ``"native"`` or ``"xla"``
        What runs the loop, perturbed or not: XLA's ``lax.scan``, or the same step compiled to C++
        by :mod:`vtolpc.engines.native` (many times faster; a C++ compiler is needed; the gains are
        read at run time, so a new gain does not recompile; the random streams are XLA's, bit for
        bit); ``"auto"``: native where it can run, else XLA. ``Trajectory.meta["engine"]`` says
        which ran (and ``meta["engine_note"]`` why ``"auto"`` fell back).

    Returns
    -------
    Trajectory
        ``N = t_final/dt + 1`` samples from ``t = 0`` to ``t_final``; ``Trajectory.z`` is the
        controller state at each, by part.

    Raises
    ------
    SpecError
        Bad settings or initial state (a ``ValueError`` whose ``field`` names the argument).
    SimulationDiverged
        The state became non-finite or left ``bounds`` at ``t_k``; the error names ``t_k`` and the
        last good state, and carries the trajectory (frozen at that state from ``t_k`` on).

    Notes
    -----
    With no perturbation on (a measurement model whose bounds and bias are all zero counts as
    none) the loop has no perturbation code at all (no random key, no rotor state;
    :mod:`vtolpc.sim.loop`). A zero disturbance or an unlimited mixer without lag gives a
    trajectory bit-identical to the unperturbed run on ``engine="xla"`` (adding an exact zero
    changes no floating-point value; the native engine's agrees with it to rounding).
    """
    if not isinstance(controller, AbstractController):
        raise TypeError(
            f"controller must be a PositionController (or another AbstractController), got {type(controller).__name__}."
        )
    check_engine(engine)
    timing = Timing() if timing is None else timing
    perturbations = Perturbations() if perturbations is None else perturbations
    if not isinstance(timing, Timing):
        raise TypeError(f"timing must be a Timing, got {type(timing).__name__}.")
    if not isinstance(perturbations, Perturbations):
        raise TypeError(f"perturbations must be Perturbations, got {type(perturbations).__name__}.")
    initial = check_state(State(*initial), "initial state")
    plant = controller.vehicle if plant is None else plant
    if not isinstance(plant, Vehicle):
        raise TypeError(f"plant must be a Vehicle, got {type(plant).__name__}.")
    z0 = controller.initial_state(initial) if z0 is None else check_controller_state(controller, z0, initial)
    shape = LoopShape.of(timing, perturbations)
    if estimate0 is not None:
        if perturbations.estimator is None:
            raise SpecError("estimate0 applies only with an estimator other than the pass-through one.", "estimate0")
        estimate0 = check_state(State(*estimate0), "estimate0")
    params = LoopParams.of(controller, plant, timing.dt, bounds.as_tuple(), perturbations)
    perturbed = perturbations.perturbed
    key = jax.random.PRNGKey(check_seed(seed)) if perturbed else None
    rotor0 = initial_rotors(perturbations, plant, rotor0)
    (logs, bad), ran = run_engine(
        engine,
        lambda: _run_native(params, initial, z0, rotor0, key, estimate0, shape=shape),
        lambda: _run_xla(params, initial, z0, rotor0, key, estimate0, shape=shape),
    )
    if perturbed:
        rate = None
        if perturbations.measurement is not None:
            rate = timing.control_rate if timing.digital else perturbations.noise_rate
        meta = {
            **(meta or {}),
            "perturbations": {"seed": int(seed), "measurement_rate": rate, **perturbations.describe()},
        }
    logs, (bad_step, bad_cause) = jax.device_get((logs, bad))
    traj = _trajectory(timing, logs, perturbed)
    reference = controller.describe_reference()
    traj = dataclasses.replace(
        traj,
        diagnostics={**traj.diagnostics, **controller.reference_samples(traj.t, traj.z)},
        meta={
            **(meta or {}),
            **ran.as_dict(),
            "simulation": timing.to_dict(),
            "plant": plant.to_dict(),
            "target": {
                "position": np.asarray(controller.target.position).tolist(),
                "attitude": np.asarray(controller.target.attitude).tolist(),
            },
            "controller_state": traj.state_layout(),
            **({} if reference is None else {"reference": reference}),
        },
    )
    if bad_step >= 0:
        raise diverged_error(traj, bad_step, bad_cause)
    return traj


def _trajectory(timing: Timing, logs: dict, perturbed: bool) -> Trajectory:
    """The :class:`Trajectory` of the logged records (``meta`` left empty). A perturbed run's
    ``u, tau`` are the applied inputs, its commands and disturbance go to the diagnostics."""
    out = logs.pop("out")
    n = timing.n_steps + 1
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
        t=np.arange(n) * timing.dt,
        x=logs["x"],
        v=logs["v"],
        R=logs["R"],
        w=logs["w"],
        z=jax.tree_util.tree_map(np.asarray, logs["z"]),
        u=np.asarray(logs["u"] if perturbed else out.thrust),
        tau=np.asarray(logs["tau"] if perturbed else out.torque),
        diagnostics={**{k: np.asarray(getattr(out, k)) for k in _DIAGNOSTICS}, **extra},
    )
