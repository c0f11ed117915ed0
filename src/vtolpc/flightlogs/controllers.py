"""The controllers a flight log is replayed through or re-flown with, by name, all tracking its set point.

* ``lee-firmware``: :class:`~vtolpc.control.lee_firmware.CrazyflieLee` with the flight's gains
  (its info file) and mass: the firmware's own controller, eqs. (L1)-(L4).
* ``crazyflie-paper``: the paper's composition (9) + (12) + (13) with its gains scaled to the
  Crazyflie (:func:`vtolpc.scenarios.library.crazyflie_modules`), tracking by law (T1) of
  :class:`~vtolpc.control.tracking.TrackingController`.
* any controller of the registry (``vtolpc controllers``): its set-point law with its registered
  gains, applied to the tracking error, :class:`SetpointOnReference` (no acceleration
  feed-forward: a set-point law has none).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from vtolpc.control.composition import AbstractController, ControlOutput
from vtolpc.control.lee_firmware import CrazyflieLee
from vtolpc.control.registry import CONTROLLERS, build_controller
from vtolpc.control.tracking import TrackingController, heading_attitude
from vtolpc.flightlogs.errors import FlightLogError
from vtolpc.flightlogs.info import LeeGains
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
    ``(x - x*(t), v - x*'(t), R, w)``. ``z = (inner state, t)``, ``t' = 1``. Without the
    feed-forward ``m x*''`` that (T1) adds, a moving set point leaves a lag; this is what the
    registered set-point law would have commanded.
    """

    inner: AbstractController
    reference: AbstractReference
    vehicle: Vehicle
    target: Target

    def __init__(self, inner: AbstractController, reference: AbstractReference):
        self.inner = inner
        self.reference = reference
        self.vehicle = inner.vehicle
        start = reference.jet(0.0, order=0)
        self.target = Target(np.asarray(start.position[0]), np.asarray(heading_attitude(start.heading[0])))

    @property
    def integral_dim(self) -> int:
        return self.inner.integral_dim + 1

    def initial_integral_state(self):
        return jnp.concatenate([self.inner.initial_integral_state(), jnp.zeros(1)])

    def initial_integral_state_at(self, state: State):
        x0, v0 = time_derivatives(self.reference.position, 0.0, 1)
        shifted = State(state.x - x0, state.v - v0, state.R, state.w)
        return jnp.concatenate([self.inner.initial_integral_state_at(shifted), jnp.zeros(1)])

    def __call__(self, state: State, z) -> ControlOutput:
        x, v, R, w = state
        xr, vr = time_derivatives(self.reference.position, z[-1], 1)
        out = self.inner(State(x - xr, v - vr, R, w), z[:-1])
        return out._replace(z_dot=jnp.concatenate([out.z_dot, jnp.ones((1,), z.dtype)]))

    def describe_reference(self) -> dict:
        lo, hi = self.reference.span()
        return {"type": type(self.reference).__name__, "span": [float(lo), float(hi)], "law": "set point on the error"}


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
        return TrackingController(
            *crazyflie_modules(), reference, vehicle, check_authority=False, check_smoothness=False
        )
    psi0 = float(np.asarray(reference.jet(0.0, order=0).heading[0]))
    inner = build_controller(name, vehicle, Target(np.zeros(3), np.asarray(heading_attitude(psi0))))
    return SetpointOnReference(inner, reference)
