"""The controllers a flight log is replayed through or re-flown with, by name, all tracking its set point.

* ``lee-firmware``: :class:`~vtolpc.control.lee_firmware.CrazyflieLee` with the flight's gains
  (its info file) and mass: the firmware's own controller, eqs. (L1)-(L4).
* ``crazyflie-paper``: the paper's composition (9) + (12) + (13) with its gains scaled to the
  Crazyflie (:func:`vtolpc.scenarios.library.crazyflie_modules`), tracking the reference by law (T1)
  (goal :class:`~vtolpc.control.goals.TrackReference`).
* any controller of the registry (``vtolpc controllers``): its set-point law with its registered
  gains, applied to the tracking error, :class:`SetpointOnReference` (no acceleration
  feed-forward: a set-point law has none).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.base import AbstractController, ControlOutput
from vtolpc.control.composition import PositionController
from vtolpc.control.goals import AbstractGoal, TrackReference
from vtolpc.control.lee_firmware import CrazyflieLee
from vtolpc.control.registry import CONTROLLERS, build_controller
from vtolpc.control.state import ControllerState
from vtolpc.flightlogs.errors import FlightLogError
from vtolpc.flightlogs.info import LeeGains
from vtolpc.geometry.rotations import heading_rotation
from vtolpc.model.target import Target
from vtolpc.model.vehicle import State, Vehicle
from vtolpc.references.base import AbstractReference, time_derivatives
from vtolpc.scenarios.library import crazyflie_modules

__all__ = ["SetpointOnReference", "LOG_CONTROLLERS", "log_controller", "log_controller_names"]

LOG_CONTROLLERS = {
    "lee-firmware": "The Crazyflie firmware's Lee controller (controller_lee.c) with the flight's gains and mass.",
    "crazyflie-paper": "The paper's (9) + (12) + (13) with gains scaled to the Crazyflie, tracking by law (T1).",
}
"""The log-only controller names (the registry's names are accepted too)."""


def log_controller_names() -> list[str]:
    """Every name :func:`log_controller` accepts."""
    return [*LOG_CONTROLLERS, *CONTROLLERS]


class SetpointOnReference(AbstractController):
    """A set-point controller applied to the tracking error of ``reference``.

    ``inner`` holds the origin with the reference's heading at ``t = 0``; it is evaluated on
    ``(x - x*(t), v - x*'(t), R, w)``. Its goal is the reference in time (the clock in
    ``z.goal``), the rest of the state is ``inner``'s. Without the feed-forward ``m x*''`` that
    (T1) adds, a moving set point leaves a lag; this is what the registered set-point law would
    have commanded.
    """

    inner: AbstractController
    vehicle: Vehicle
    goal: AbstractGoal

    def __init__(self, inner: AbstractController, reference: AbstractReference):
        if inner.goal.moving:
            raise ValueError(f"SetpointOnReference inner must fly a set point, got a {type(inner.goal).__name__} goal.")
        self.inner = inner
        self.vehicle = inner.vehicle
        self.goal = TrackReference(reference, check_authority=False, check_smoothness=False)

    @property
    def hybrid(self) -> bool:
        return self.inner.hybrid

    def _shifted(self, state: State, t) -> State:
        x_r, v_r = time_derivatives(self.goal.reference.position, t, 1)
        return State(state.x - x_r, state.v - v_r, state.R, state.w)

    def initial_state(self, state: State | None = None) -> ControllerState:
        inner = self.inner.initial_state(None if state is None else self._shifted(state, 0.0))
        dtype = jnp.result_type(inner.flatten())
        return inner.replace(goal=jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), self.goal.initial_state()))

    def _inner_state(self, z: ControllerState) -> ControllerState:
        return z.replace(goal={})

    def jump(self, state: State, z: ControllerState) -> ControllerState:
        inner = self.inner.jump(self._shifted(state, z.goal["clock"]), self._inner_state(z))
        return inner.replace(goal=z.goal)

    def __call__(self, state: State, z: ControllerState) -> ControlOutput:
        t = z.goal["clock"]
        out = self.inner(self._shifted(state, t), self._inner_state(z))
        return out._replace(z_dot=out.z_dot.replace(goal={"clock": jnp.ones((), jnp.result_type(t))}))


def log_controller(name: str, vehicle: Vehicle, reference: AbstractReference, gains: LeeGains | None = None):
    """The controller ``name`` for the nominal ``vehicle``, tracking ``reference``.

    Raises
    ------
    FlightLogError
        ``lee-firmware`` without ``gains`` (they are in the flight's info file).
    UnknownController
        A name that is neither a log controller nor registered (the message lists them).
    """
    if name == "lee-firmware":
        if gains is None:
            raise FlightLogError(
                "--controller lee-firmware needs the flight's gains: pass its info file with --info INFO.yaml."
            )
        g = gains._asdict()
        g.pop("mass")
        return CrazyflieLee(vehicle, reference, **g)
    if name == "crazyflie-paper":
        # the recorded set-point stream is C2 (S1): flown with its jumps in wr, wr', as the firmware flew it
        goal = TrackReference(reference, check_authority=False, check_smoothness=False)
        return PositionController(*crazyflie_modules(), vehicle, goal)
    psi0 = float(np.asarray(reference.jet(0.0, order=0).heading[0]))
    inner = build_controller(name, vehicle, Target(np.zeros(3), np.asarray(heading_rotation(psi0))))
    return SetpointOnReference(inner, reference)
