r"""The goal of a controller: what the vehicle is asked to do, and the goal's own state.

The eq. (6) composition (:class:`~vtolpc.PositionController`) is written once and flies any goal:

* :class:`~vtolpc.control.goals.HoldSetPoint`: hover at ``(x*, R*)`` (the paper's setting);
* :class:`~vtolpc.control.goals.TrackReference`: follow ``x*(t), psi*(t)`` in time with the
  law (T1), the goal's state the clock ``t`` (``t' = 1``);
* :class:`~vtolpc.control.goals.FollowPath`: follow a closed path at an assigned speed with no
  time schedule (the paper's Remark V.5), the goal's state the path parameter and its rate.

A goal owns its state (``z.goal`` of :class:`~vtolpc.control.state.ControllerState`): its initial
value, its rate and what it means (the point steered to). At each instant it gives the
controller a :class:`GoalInstant`: the point ``x*`` with its velocity and acceleration (the
feed-forward, ``None`` for a point at rest) and the set point the extraction map sees. Because
the goal's state flows with the controller's, :func:`~vtolpc.reference_jet` differentiates the
explicit time dependence of the goal along the closed loop too: ``wr`` and ``wr'`` stay exact
with no derivative code.
"""

from __future__ import annotations

import abc
from typing import Any, NamedTuple

import equinox as eqx
from jaxtyping import Array, ArrayLike, Float

from vtolpc.geometry.types import ScalarLike, Vector3
from vtolpc.model.target import Target
from vtolpc.model.vehicle import Vehicle

__all__ = ["AbstractGoal", "GoalInstant", "InstantTarget"]


class InstantTarget(NamedTuple):
    """The set point of one instant of a moving goal, ``(x*(t), Rz(psi*(t)))``, in the shape of a
    :class:`~vtolpc.Target` (which extraction maps read), built inside the traced loop.

    Attributes
    ----------
    position : (3,) ``x*`` (m).
    attitude : (3, 3) ``Rz(psi*)``: ``b1 = (cos psi, sin psi, 0)``.
    """

    position: Float[Array, " 3"]
    attitude: Float[Array, "3 3"]


class GoalInstant(NamedTuple):
    """What a goal asks at one instant.

    Attributes
    ----------
    position : (3,) the point ``x*`` the vehicle is steered to (m).
    velocity : (3,) its velocity ``x*'`` (m/s), or ``None`` for a point at rest.
    acceleration : (3,) its acceleration ``x*''`` (m/s^2), the feed-forward of (T1), or ``None``.
    target : Target or InstantTarget
        The set point the extraction map sees: ``(x*, R*)``.
    rate : dict
        The rate of the goal's state (same names as :meth:`AbstractGoal.initial_state`).
    """

    position: Any
    velocity: Any
    acceleration: Any
    target: Any
    rate: dict


class AbstractGoal(eqx.Module):
    """Interface of a goal (see the module docstring).

    Every member is abstract: a goal says what it asks at each instant (:meth:`instant`), what its
    state is (:meth:`initial_state`), which point a run's errors are measured against
    (:meth:`point`), how a run records it (:meth:`samples`, :meth:`describe`) and what it needs
    of a composition's position law (:meth:`check_composition`).
    """

    @property
    @abc.abstractmethod
    def target(self) -> Target:
        """The set point of the goal's start, ``(x*(0), R*(0))`` (what ``meta['target']`` records)."""

    @property
    @abc.abstractmethod
    def moving(self) -> bool:
        """Whether the point moves (then a run's errors are measured against :meth:`point` and the
        attitude error of eq. (8), not against ``target``)."""

    @abc.abstractmethod
    def initial_state(self, x: Vector3 | None = None) -> dict:
        """The goal's state at the start of a run from the position ``x`` (``None``: unknown), by name."""

    @abc.abstractmethod
    def instant(self, x: Vector3, state: dict) -> GoalInstant:
        """What the goal asks at the position ``x`` and goal state ``state`` (traceable)."""

    @abc.abstractmethod
    def point(self, t: ScalarLike, state: dict) -> Vector3:
        """The point ``x*`` (3,) the vehicle is steered to at time ``t`` with goal state ``state``."""

    @abc.abstractmethod
    def samples(self, t: Float[ArrayLike, " N"], states: dict) -> dict:
        """``x_ref`` (N, 3) and ``psi_ref`` (N,) along a run (times ``t``, goal states ``states`` with
        a leading axis N), for a trajectory's diagnostics; ``{}`` for a set point."""

    @abc.abstractmethod
    def describe(self) -> dict | None:
        """A JSON-serialisable description (``meta['reference']`` of a run); ``None`` for a set point."""

    @abc.abstractmethod
    def without_authority_check(self) -> AbstractGoal:
        """This goal with :meth:`check_composition` switched off (for a law outside class PMPC,
        which has no authority to check)."""

    @abc.abstractmethod
    # pmpc is an AbstractPMPC; importing that here (even under TYPE_CHECKING) reorders mypy's big import
    # cycle so that `simulate` in vtolpc/__init__.py reads as redefined, so it is left as Any
    def check_composition(self, owner: str, pmpc: Any, vehicle: Vehicle) -> None:
        """Raise ``ValueError`` (or ``TypeError``) if the position law ``pmpc`` cannot fly this goal
        for the nominal ``vehicle`` (its authority along the reference, eq. A2 and T2)."""
