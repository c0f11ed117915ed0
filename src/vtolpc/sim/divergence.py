"""The one divergence rule of every closed-loop run (:func:`vtolpc.simulate` and the batch).

The *state* of a run at plant step ``k`` is ``(R_k, x_k, v_k, w_k, z_k, r_k)`` (``r`` the rotor
torques under rotor lag). It is **healthy** when every entry is finite and

.. math:: |x_k| \\le b_x, \\quad |v_k| \\le b_v, \\quad |w_k| \\le b_w

(the :class:`DivergenceBounds`, compared squared). The first ``k`` whose state is not healthy is
the run's ``bad_step`` (``-1`` if none; ``0`` when the initial state already is not). From then
on the run is **frozen** at its last good state ``k - 1`` (``jnp.where`` inside the compiled
loop, so a NaN or a blow-up never reaches the other samples of a batch), and its summaries stop
at ``k - 1``. :func:`vtolpc.simulate` raises :class:`SimulationDiverged` at ``t_k`` naming the
last good state; the batch reports ``bad_step`` (:mod:`vtolpc.sim.recorders`).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Int, PyTree

from vtolpc.geometry.types import Matrix3, ScalarLike, Vector3
from vtolpc.model.vehicle import State

if TYPE_CHECKING:
    from vtolpc.sim.trajectory import Trajectory

__all__ = [
    "DivergenceBounds",
    "SimulationDiverged",
    "health",
    "bad_cause",
    "NON_FINITE",
    "OUT_OF_BOUNDS",
    "diverged_error",
]

NON_FINITE, OUT_OF_BOUNDS = 1, 2  # the cause of a bad step (0: none)


class SimulationDiverged(RuntimeError):
    """The closed loop left the bounded region (or produced NaN); carries the time and state."""

    def __init__(self, message: str, time: float, state: State, trajectory: Trajectory | None = None):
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

    def as_tuple(self) -> tuple:
        """``(position, velocity, angular_velocity)`` as floats (the loop's run-time argument)."""
        return (float(self.position), float(self.velocity), float(self.angular_velocity))


def health(
    R: Matrix3,
    x: Vector3,
    v: Vector3,
    w: Vector3,
    z: PyTree,
    r: Array | tuple[()],
    bounds: tuple[ScalarLike, ScalarLike, ScalarLike],
) -> tuple[Bool[Array, ""], Bool[Array, ""]]:
    """``(finite, inside)`` of one state under ``bounds = (b_x, b_v, b_w)`` (see the module
    docstring); ``r`` may be ``()`` (no rotor state)."""
    finite = jnp.all(jnp.isfinite(R)) & jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(v))
    finite = finite & jnp.all(jnp.isfinite(w))
    for leaf in jax.tree_util.tree_leaves(z):  # the controller state, every part
        finite = finite & jnp.all(jnp.isfinite(leaf))
    if not isinstance(r, tuple):
        finite = finite & jnp.all(jnp.isfinite(r))
    bp, bv, bw = bounds
    inside = (jnp.sum(x * x) <= bp * bp) & (jnp.sum(v * v) <= bv * bv) & (jnp.sum(w * w) <= bw * bw)
    return finite, inside


def bad_cause(finite: Bool[Array, ""]) -> Int[Array, ""]:
    """The cause (int32) of a bad state: :data:`NON_FINITE` unless it is ``finite`` (then it left
    the bounds, :data:`OUT_OF_BOUNDS`)."""
    return jnp.where(finite, OUT_OF_BOUNDS, NON_FINITE).astype(jnp.int32)


def diverged_error(traj: Trajectory, bad_step: int, cause: int) -> SimulationDiverged:
    """The :class:`SimulationDiverged` of a trajectory whose state first went bad at sample
    ``bad_step`` (the trajectory is frozen from there at the last good state)."""
    k = int(bad_step)
    j = max(k - 1, 0)
    what = "a non-finite value (NaN/inf)" if cause == NON_FINITE else "the divergence bounds"
    return SimulationDiverged(
        f"simulation diverged at t = {traj.t[k]:.6g} s ({what}); last good state at t = {traj.t[j]:.6g} s: "
        f"x = {np.round(traj.x[j], 4).tolist()}, v = {np.round(traj.v[j], 4).tolist()}, "
        f"w = {np.round(traj.w[j], 4).tolist()}, thrust = {traj.u[j]:.4g}",
        time=float(traj.t[k]),
        state=State(traj.x[j], traj.v[j], traj.R[j], traj.w[j]),
        trajectory=traj,
    )
