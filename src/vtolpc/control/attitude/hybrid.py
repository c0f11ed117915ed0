r"""Hybrid attitude stabilisers: an AC law with a discrete logic state and a jump map.

No continuous feedback on SO(3) stabilises ``I`` globally (Bhat & Bernstein, Syst. Control Lett.
39, 2000): every smooth AC law (class AC, Def. 4.2) has other equilibria, and near them a small
measurement noise can hold the vehicle back (Mayhew, Sanfelice & Teel, "Quaternion-based hybrid
control for robust global attitude tracking", IEEE TAC 56(11), 2011). A *hybrid* law adds a
logic variable ``q`` that the feedback does not integrate but switches: it flows with
``q' = 0`` while the attitude is in the flow set of ``q`` and jumps ``q -> G(R, q)`` when it is
in the jump set. With hysteresis (a margin ``delta > 0`` between the two sets) the result is
*globally* asymptotically stable and robust to small noise.

In the composition (eq. 6) the law is evaluated on the attitude error ``(Rt, wt)``, as any AC law;
eq. (8) then holds between jumps: the error is a rigid body under ``tau_d(Rt, wt, q)``.

The state of a hybrid law is its logic variables and a counter of the jumps so far (a diagnostic
the feedback never reads): a :class:`~vtolpc.PositionController` keeps them as ``z.logic`` and
``z.jumps`` of its :class:`~vtolpc.control.state.ControllerState` on every goal, and the simulator
applies :meth:`AbstractHybridAC.jump` at the plant step boundaries (continuous control) or at the
samples (digital control); see ``docs/how-to/hybrid.md``. A hybrid law has no memoryless torque:
:meth:`AbstractHybridAC.torque` refuses, so it cannot be flown without its logic by mistake.
"""

from __future__ import annotations

import abc
from typing import NoReturn

import jax.numpy as jnp
from jaxtyping import Array, Float

from vtolpc.control.attitude.base import AbstractAC
from vtolpc.geometry.types import Matrix3, Scalar, Vector3
from vtolpc.model.vehicle import Vehicle

__all__ = ["AbstractHybridAC", "HeldLogic"]

Logic = Float[Array, " l"]
"""A hybrid law's logic variables, shape (:attr:`AbstractHybridAC.logic_dim`,)."""


class AbstractHybridAC(AbstractAC):
    """Interface of a hybrid attitude stabiliser (an AC law with a logic state).

    Subclasses give the number of logic variables (:attr:`logic_dim`), their initial value, the
    flow torque ``tau_d(R, w, logic)`` and the jump map (:meth:`switch`); the counter of jumps
    that follows the logic variables is kept here.
    """

    @property
    @abc.abstractmethod
    def logic_dim(self) -> int:
        """Number of logic variables (the state has one more entry, the jump counter)."""

    @abc.abstractmethod
    def initial_logic(self) -> Logic:
        """The logic variables at the start of a run, shape (:attr:`logic_dim`,)."""

    @abc.abstractmethod
    def flow_torque(self, R: Matrix3, w: Vector3, logic: Logic, vehicle: Vehicle) -> Vector3:
        """``tau_d(R, w, logic)`` (N m, body frame) while the logic variables are held."""

    @abc.abstractmethod
    def switch(self, R: Matrix3, logic: Logic) -> tuple[Logic, Scalar]:
        """The jump map: ``(new logic, jumped)`` at the attitude ``R``; ``jumped`` is 1.0 in the
        jump set (and then ``new logic`` is ``G(R, logic)``), 0.0 in the flow set."""

    def initial_logic_at(self, R: Matrix3) -> Logic:
        """The logic variables for a run that starts at the attitude (error) ``R``. The theory
        allows any initial logic (global asymptotic stability holds from every one); default
        :meth:`initial_logic`. A law whose flow from a poorly chosen logic is slow overrides it."""
        return self.initial_logic()

    def jump(self, R: Matrix3, logic: Logic, jumps: Scalar) -> tuple[Logic, Scalar]:
        """``(logic, jumps)`` after the jump map at the attitude ``R`` (unchanged in the flow set);
        the counter grows by one at each jump."""
        new, jumped = self.switch(R, logic)
        return new, jumps + jumped

    def at(self, logic: Logic) -> HeldLogic:
        """The smooth AC law with the logic variables ``logic`` held (the law between jumps)."""
        return HeldLogic(self, logic)

    def torque(self, R: Matrix3, w: Vector3, vehicle: Vehicle) -> NoReturn:
        """Refused: a hybrid law's torque depends on its logic state, which a caller of ``torque``
        does not keep. Fly it in a :class:`~vtolpc.PositionController` (which keeps the logic in
        ``z.logic`` on every goal), or call :meth:`flow_torque` with the logic."""
        raise TypeError(
            f"{type(self).__name__} is a hybrid attitude law: its torque needs its logic state, so it has no "
            "memoryless torque(R, w); fly it in a PositionController (which keeps z.logic) or call "
            "flow_torque(R, w, logic, vehicle)."
        )


class HeldLogic(AbstractAC):
    """A hybrid law between jumps: its flow torque at a fixed state, as a smooth AC module (what
    the composition, eq. (6), evaluates)."""

    law: AbstractHybridAC
    logic: jnp.ndarray

    def torque(self, R: Matrix3, w: Vector3, vehicle: Vehicle) -> Vector3:
        return self.law.flow_torque(R, w, self.logic, vehicle)
