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

The state of a hybrid law is its logic variables followed by one counter, the number of jumps so
far (a diagnostic the feedback never reads): :meth:`AbstractHybridAC.initial_state` and
:meth:`AbstractHybridAC.jump` keep that layout. A :class:`~vtolpc.PositionController` appends it
to its internal state ``z`` (with zero rate) and the simulator applies :meth:`jump` at the plant
step boundaries (continuous control) or at the samples (digital control); see
``docs/how-to/hybrid.md``.
"""

from __future__ import annotations

import abc

import jax.numpy as jnp

from vtolpc.control.attitude.paper import AbstractAC
from vtolpc.model.vehicle import Vehicle

__all__ = ["AbstractHybridAC", "HeldLogic"]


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
    def initial_logic(self):
        """The logic variables at the start of a run, shape (:attr:`logic_dim`,)."""

    @abc.abstractmethod
    def flow_torque(self, R, w, logic, vehicle: Vehicle):
        """``tau_d(R, w, logic)`` (N m, body frame) while the logic variables are held."""

    @abc.abstractmethod
    def switch(self, R, logic):
        """The jump map: ``(new logic, jumped)`` at the attitude ``R``; ``jumped`` is 1.0 in the
        jump set (and then ``new logic`` is ``G(R, logic)``), 0.0 in the flow set."""

    @property
    def state_dim(self) -> int:
        """Entries of the law's state: the logic variables and the jump counter."""
        return self.logic_dim + 1

    def initial_state(self):
        """``(initial logic, 0)``: the state at the start of a run whose attitude is not known."""
        logic = jnp.asarray(self.initial_logic(), float)
        return jnp.concatenate([logic, jnp.zeros((1,), logic.dtype)])

    def initial_logic_at(self, R):
        """The logic variables for a run that starts at the attitude (error) ``R``. The theory
        allows any initial logic (global asymptotic stability holds from every one); default
        :meth:`initial_logic`. A law whose flow from a poorly chosen logic is slow overrides it."""
        return self.initial_logic()

    def initial_state_at(self, R):
        """``(initial_logic_at(R), 0)``: the state at the start of a run from the attitude ``R``."""
        logic = jnp.asarray(self.initial_logic_at(R), jnp.result_type(R))
        return jnp.concatenate([logic, jnp.zeros((1,), logic.dtype)])

    def jump(self, R, state):
        """The state after the jump map at the attitude ``R`` (unchanged in the flow set); the
        counter grows by one at each jump."""
        logic, count = state[:-1], state[-1]
        new, jumped = self.switch(R, logic)
        return jnp.concatenate([new, (count + jumped)[None]])

    def at(self, state) -> HeldLogic:
        """The smooth AC law with the logic variables of ``state`` held (the law between jumps)."""
        return HeldLogic(self, state)

    def torque(self, R, w, vehicle: Vehicle):
        """The memoryless law: the torque with the logic that the jump map picks at ``R`` from the
        initial logic (for callers that keep no logic state; the closed loop keeps one)."""
        logic, _ = self.switch(R, jnp.asarray(self.initial_logic(), jnp.result_type(R)))
        return self.flow_torque(R, w, logic, vehicle)


class HeldLogic(AbstractAC):
    """A hybrid law between jumps: its flow torque at a fixed state, as a smooth AC module (what
    the composition, eq. (6), evaluates)."""

    law: AbstractHybridAC
    state: jnp.ndarray

    def torque(self, R, w, vehicle: Vehicle):
        return self.law.flow_torque(R, w, self.state[:-1], vehicle)
