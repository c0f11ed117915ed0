r"""The controller interface: anything the simulator flies, and what one evaluation returns.

:class:`AbstractController` follows equinox's abstract/final rule: every member is either
abstract (a controller must give it) or final (written here once, never overridden). A subclass
that leaves an abstract member out, or overrides a final one, is refused when its class is
created, with a ``TypeError`` naming the member; so no controller can forget its logic state
(``hybrid``, ``jump``) or its goal and be flown differently.
"""

from __future__ import annotations

import abc
from typing import Any, NamedTuple

import equinox as eqx
import jax
from jaxtyping import Array, ArrayLike, Float

from vtolpc.control.goals.base import AbstractGoal
from vtolpc.control.state import ControllerState, StatePart
from vtolpc.geometry.types import ScalarLike, Vector3
from vtolpc.model.target import Target
from vtolpc.model.vehicle import State, Vehicle

__all__ = ["AbstractController", "ControlOutput", "check_vehicle"]


class ControlOutput(NamedTuple):
    """What a controller returns at one instant.

    Attributes
    ----------
    thrust : scalar ``u = |Td|`` (N).
    torque : (3,) body torque ``tau`` (N m), eq. (6).
    z_dot : ControllerState
        The rates of the state's flowing parts (``feedback`` and ``goal``; ``logic`` and ``jumps``
        are ``None``: they change only at jumps).
    Td : (3,) desired thrust vector (N, inertial).
    Rr : (3, 3) reference attitude ``Rr(Td, x)``.
    wr : (3,) reference angular velocity ``vee(Rr^T Rr')`` (reference frame).
    wr_dot : (3,) its time derivative ``vee(Rr'^T Rr' + Rr^T Rr'')``.
    Rt : (3, 3) attitude error ``Rr^T R``.
    wt : (3,) angular-velocity error ``w - Rt^T wr``.
    tau_d : (3,) the stabiliser's torque ``tau_d(Rt, wt)``.

    A controller outside the composition fills the fields it has no counterpart for with its
    nearest equivalent (its desired attitude as ``Rr``), and says so in its docstring.
    """

    thrust: Float[Array, ""]
    torque: Float[Array, " 3"]
    z_dot: ControllerState
    Td: Float[Array, " 3"]
    Rr: Float[Array, "3 3"]
    wr: Float[Array, " 3"]
    wr_dot: Float[Array, " 3"]
    Rt: Float[Array, "3 3"]
    wt: Float[Array, " 3"]
    tau_d: Float[Array, " 3"]


def check_vehicle(owner: str, vehicle: Vehicle | None) -> Vehicle:
    """The nominal vehicle: the paper's when ``None``, else ``vehicle`` if it is a :class:`Vehicle`
    (``TypeError`` otherwise)."""
    vehicle = Vehicle.paper() if vehicle is None else vehicle
    if not isinstance(vehicle, Vehicle):
        raise TypeError(f"{owner} vehicle must be a Vehicle, got {type(vehicle).__name__}.")
    return vehicle


_FINAL = (
    "target",
    "follows_reference",
    "reference_point",
    "reference_samples",
    "describe_reference",
    "state_layout",
)
"""The members of :class:`AbstractController` that are final (derived from the goal)."""

_ABSTRACT = ("hybrid", "initial_state", "__call__", "jump")
"""The abstract methods and properties of :class:`AbstractController` (``vehicle`` and ``goal`` are abstract fields)."""


class AbstractController(eqx.Module):
    """Anything the simulator can fly: a feedback ``(measured state, z) -> ControlOutput``.

    :class:`~vtolpc.PositionController` (the paper's composition over a goal) is one; complete
    controllers from outside the architecture (baselines) implement the same interface.

    Abstract members (each controller gives them):

    ``vehicle``
        The controller's *nominal* vehicle (the plant may differ).
    ``goal``
        What it asks of the vehicle (:mod:`vtolpc.control.goals`): a set point, a reference in
        time or a path at a speed.
    :attr:`hybrid`, :meth:`initial_state`, :meth:`__call__`, :meth:`jump`
        Whether it has a logic state, its internal state at the start, the feedback, the jump map.

    Final members (derived from the goal, never overridden): :attr:`target`,
    :attr:`follows_reference`, :meth:`reference_point`, :meth:`reference_samples`,
    :meth:`describe_reference`, :meth:`state_layout`.
    """

    vehicle: eqx.AbstractVar[Vehicle]
    goal: eqx.AbstractVar[AbstractGoal]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        overridden = [name for name in _FINAL if name in cls.__dict__]
        if overridden:
            raise TypeError(
                f"{cls.__name__} overrides {', '.join(overridden)} of AbstractController, which "
                f"{'is' if len(overridden) == 1 else 'are'} final (derived from the goal); give the controller a goal instead."
            )
        if cls.__name__.startswith(("Abstract", "_Abstract")):
            return
        missing = [name for name in _ABSTRACT if getattr(getattr(cls, name), "__isabstractmethod__", False)]
        annotated = {
            name
            for klass in cls.__mro__
            if klass is not AbstractController
            for name in vars(klass).get("__annotations__", {})
        }
        missing += [
            name
            for name in ("vehicle", "goal")
            if name not in annotated and not isinstance(getattr(cls, name, None), property)
        ]
        if missing:
            raise TypeError(
                f"{cls.__name__} does not implement {', '.join(missing)} of AbstractController "
                "(every controller gives its vehicle, goal, hybrid, initial_state, __call__ and jump; "
                "a controller without a logic state has hybrid = False and a jump that returns z)."
            )

    # ------------------------------------------------------------------ abstract
    @property
    @abc.abstractmethod
    def hybrid(self) -> bool:
        """Whether the controller has a logic state with a jump map (:meth:`jump`)."""

    @abc.abstractmethod
    def initial_state(self, state: State | None = None) -> ControllerState:
        """The internal state ``z`` for a run that starts at the (measured) ``state``, or the
        default start when ``state`` is ``None`` (unknown); :func:`vtolpc.simulate` uses it when no
        ``z0`` is given. A filter that must not kick at ``t = 0``, a heading to hold or a hybrid
        law's logic start from the measurement when it is known."""

    @abc.abstractmethod
    def __call__(self, state: State, z: ControllerState) -> ControlOutput:
        """Evaluate the feedback at a (measured) state."""

    @abc.abstractmethod
    def jump(self, state: State, z: ControllerState) -> ControllerState:
        """The internal state after the jump map at the (measured) ``state``: ``z`` itself for a
        controller without a logic state. The simulator calls it (for a :attr:`hybrid` controller
        only) at each plant step boundary (continuous control) or sample (digital control),
        before the feedback is evaluated there; ``z.jumps`` counts the jumps."""

    # ------------------------------------------------------------------ final
    @property
    def target(self) -> Target:
        """The set point of the goal's start (``meta['target']`` of a run)."""
        return self.goal.target

    @property
    def follows_reference(self) -> bool:
        """Whether the goal's point moves (a run's errors are then measured against
        :meth:`reference_point` and the attitude error of eq. (8))."""
        return self.goal.moving

    def reference_point(self, t: ScalarLike, z: ControllerState) -> Vector3:
        """The point ``x*`` the controller steers the vehicle to at time ``t`` (s) with state ``z``."""
        return self.goal.point(t, z.goal)

    def reference_samples(self, t: Float[ArrayLike, " N"], z: ControllerState) -> dict:
        """``x_ref`` (N, 3) and ``psi_ref`` (N,) along a run (``z`` with a leading axis N), for a
        trajectory's diagnostics; none for a set point."""
        return self.goal.samples(t, z.goal)

    def describe_reference(self) -> dict | None:
        """A JSON-serialisable description of a moving goal; ``None`` for a set point."""
        return self.goal.describe()

    def state_layout(self) -> tuple[StatePart, ...]:
        """The flat layout of the internal state (:meth:`ControllerState.layout` of
        :meth:`initial_state`), computed from shapes only."""
        return jax.eval_shape(self.initial_state).layout()
