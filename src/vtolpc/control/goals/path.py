r"""Following a closed path at an assigned speed, with no time schedule (the paper's Remark V.5).

The path is a closed curve ``gamma(theta)`` (any :class:`~vtolpc.references.AbstractReference`
read as a curve of its parameter ``theta`` over one period of its :meth:`span`, with its heading
``psi*(theta)``). The point the vehicle is steered to, ``gamma(theta)``, moves along the path by
a *timing law*, virtual-time dynamics that are the goal's state
``z.goal = {"theta": theta, "theta_rate": theta'}``: the point's speed along the path,
``s = |gamma'(theta)| theta'``, obeys

.. math::
    \dot s = -k_s (s - V) + c \tanh\big(\tau(\theta)\cdot(x - \gamma(\theta)) / \ell\big),
    \qquad \tau = \gamma' / |\gamma'|, \tag{P1}

that is ``theta'' = (s' - (tau . gamma'') theta'^2) / |gamma'|``. ``V`` is the assigned speed, ``k_s``
the speed gain, ``c`` (m/s^2) the bound of the coupling that holds the point back while the
vehicle lags behind it (``tau . (x - gamma) < 0``) and ``ell`` its length scale. The position law
is (T1) of :mod:`vtolpc.control.goals.reference` on ``xt = x - gamma(theta)``,
``vt = v - gamma'(theta) theta'``, with the feed-forward

.. math::
    \ddot x^* = \gamma''(\theta)\,\dot\theta^2 + \gamma'(\theta)\,\ddot\theta
             = \tau \dot s + s^2 \kappa n , \tag{P2}

(``kappa n`` the curvature vector) a function of ``(x, theta, theta')``: (P1) reads no
acceleration, so on the exact model the error obeys the set-point law's point-mass closed loop,
``vt' = -sigma(.)``, and ``xt, vt -> 0`` whatever the timing does. The speed error ``s - V`` obeys
``(s - V)' = -k_s (s - V) + c tanh(.)``, driven by an input that vanishes with ``xt``: ``s -> V``.
The path is thus an attractive invariant set of the point mass with the speed ``V`` along it,
and the eq. (6) composition makes it one of the vehicle (Remark V.5); ``wr``, ``wr'`` come by AD
along the closed loop, the timing states' flow included. A vehicle delayed by a gust is waited
for (the coupling slows the point) instead of chasing a schedule.

Authority: started with ``s = V``, ``|s - V| <= c / k_s``, so ``s <= S = V + c / k_s`` and
``|s'| <= 2 c``; a composition checks ``A_i = max_theta (2 c |tau_i| + S^2 |kappa n_i|) < M_i``
(the outer saturation, as eq. A2) and ``A_3 + M_3 < g`` (the thrust points up, eq. T2) before
flying the path (:meth:`FollowPath.check_composition`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from vtolpc.control.goals.base import AbstractGoal, GoalInstant, InstantTarget
from vtolpc.geometry.rotations import heading_rotation
from vtolpc.geometry.types import ScalarLike, Vector3
from vtolpc.model.target import Target
from vtolpc.model.vehicle import Vehicle
from vtolpc.references.base import AbstractReference, time_derivatives
from vtolpc.validation import nonnegative_scalar, positive_scalar

if TYPE_CHECKING:
    from vtolpc.control.pmpc.base import AbstractPMPC

__all__ = ["FollowPath"]

_SAMPLES = 2001  # the path's checks
_NEAREST_SAMPLES = 720  # the start point: the nearest of these to the initial position
_CLOSED_RTOL = 1e-9


def _outer_bound(owner: str, pmpc: AbstractPMPC) -> np.ndarray:
    sat = getattr(pmpc, "saturation", None)
    if sat is None:
        raise TypeError(
            f"{owner} pmpc {type(pmpc).__name__} has no outer saturation, so its authority "
            "along the path cannot be checked; give a saturated law or FollowPath(..., check_authority=False)."
        )
    return np.asarray(sat.bound, dtype=float) * np.ones(3)


def _check_closed(path: AbstractReference, jets: Float[np.ndarray, "n 3 3"], lo: float, hi: float) -> None:
    """``ValueError`` unless ``gamma`` and ``gamma'`` agree at both ends of the span."""
    scale = max(1.0, float(np.max(np.abs(jets[:, 0]))), float(np.max(np.abs(jets[:, 1]))))
    for order, what in ((0, "position"), (1, "tangent")):
        gap = float(np.max(np.abs(jets[-1, order] - jets[0, order])))
        if gap > _CLOSED_RTOL * scale:
            raise ValueError(
                f"FollowPath path {type(path).__name__} is not closed: its {what} differs by {gap:.3g} "
                f"between theta = {lo:g} and {hi:g}; give a closed curve (a circle, ellipse, lemniscate)."
            )


class FollowPath(AbstractGoal):
    """Follow a closed path at an assigned speed, laws (P1), (P2) with (T1).

    Parameters
    ----------
    path : AbstractReference
        The curve ``gamma(theta)``, closed over its :meth:`span` ``[lo, hi]`` (``hi > lo``:
        ``gamma`` and ``gamma'`` equal at both ends), with a tangent that never vanishes.
    speed : float
        ``V > 0`` (m/s), the speed along the path.
    k_speed : float
        ``k_s > 0`` (1/s), the speed loop's gain (default 2).
    coupling : float
        ``c >= 0`` (m/s^2), how hard the point waits for a lagging vehicle (default 0.5).
    coupling_length : float
        ``ell > 0`` (m), the coupling's length scale (default 1).
    check_authority : bool
        A composition checks the acceleration bound of the module docstring before flying (default True).

    Notes
    -----
    ``z.goal = {"theta": theta, "theta_rate": theta'}``; :meth:`initial_state` starts ``theta`` at
    the path's point nearest the initial position (there is no schedule) and
    ``theta' = V / |gamma'(theta)|`` (``s = V``). ``target`` is ``gamma(lo)`` with its heading.
    """

    path: AbstractReference
    speed: jnp.ndarray
    k_speed: jnp.ndarray
    coupling: jnp.ndarray
    coupling_length: jnp.ndarray
    start: Target
    lo: float = eqx.field(static=True)
    hi: float = eqx.field(static=True)
    check_authority: bool = eqx.field(static=True)

    def __init__(
        self,
        path: AbstractReference,
        speed: ScalarLike,
        k_speed: ScalarLike = 2.0,
        coupling: ScalarLike = 0.5,
        coupling_length: ScalarLike = 1.0,
        *,
        check_authority: bool = True,
    ):
        if not isinstance(path, AbstractReference):
            raise TypeError(f"FollowPath path must be an AbstractReference, got {type(path).__name__}.")
        self.speed = jnp.asarray(positive_scalar(speed, "FollowPath speed"))
        self.k_speed = jnp.asarray(positive_scalar(k_speed, "FollowPath k_speed"))
        self.coupling = jnp.asarray(nonnegative_scalar(coupling, "FollowPath coupling"))
        self.coupling_length = jnp.asarray(positive_scalar(coupling_length, "FollowPath coupling_length"))
        lo, hi = (float(a) for a in path.span())
        self.check_authority = bool(check_authority)
        if not hi > lo:
            raise ValueError(
                f"FollowPath path {type(path).__name__} has no span (span() = ({lo:g}, {hi:g})): "
                "a path must be a closed curve over one period."
            )
        self.lo, self.hi = lo, hi
        self.path = path
        thetas, jets, tangent = self._jets()
        _check_closed(path, jets, lo, hi)
        k = int(np.argmin(tangent))
        scale = max(1.0, float(np.max(np.abs(jets[:, 0]))))
        if not tangent[k] > 1e-6 * scale:
            raise ValueError(
                f"FollowPath path {type(path).__name__} has a zero tangent at theta = {thetas[k]:.6g} "
                f"(|gamma'| = {tangent[k]:.3g}): the point on the path is not defined to move; reparametrise the path."
            )
        start = path.jet(lo, order=0)
        self.start = Target(np.asarray(start.position[0]), np.asarray(heading_rotation(start.heading[0])))

    def _jets(self) -> tuple[Float[np.ndarray, " n"], Float[np.ndarray, "n 3 3"], Float[np.ndarray, " n"]]:
        """``(theta, gamma jets (n, 3, 3), |gamma'|)`` on the grid of the checks."""
        thetas = np.linspace(self.lo, self.hi, _SAMPLES)
        jets = jax.vmap(lambda s: jnp.stack(time_derivatives(self.path.position, s, 2)))(jnp.asarray(thetas))
        jets = np.asarray(jets)
        return thetas, jets, np.linalg.norm(jets[:, 1], axis=1)

    @property
    def target(self) -> Target:
        return self.start

    @property
    def moving(self) -> bool:
        return True

    # ------------------------------------------------------------------ checks
    def without_authority_check(self) -> FollowPath:
        return FollowPath(
            self.path, self.speed, self.k_speed, self.coupling, self.coupling_length, check_authority=False
        )

    def check_composition(self, owner: str, pmpc: AbstractPMPC, vehicle: Vehicle) -> None:
        """The acceleration bound of the module docstring against the outer saturation, and (T2)."""
        if not self.check_authority:
            return
        thetas, jets, tangent = self._jets()
        V, ks, c = float(self.speed), float(self.k_speed), float(self.coupling)
        tau = jets[:, 1] / tangent[:, None]
        normal = (jets[:, 2] - tau * np.sum(tau * jets[:, 2], axis=1, keepdims=True)) / tangent[:, None] ** 2
        need = 2.0 * c * np.abs(tau) + (V + c / ks) ** 2 * np.abs(normal)  # (n, 3)
        bound = _outer_bound(owner, pmpc)
        k, i = np.unravel_index(int(np.argmax(need - bound)), need.shape)
        if not need[k, i] < bound[i]:
            raise ValueError(
                f"{owner}: at theta = {thetas[k]:.6g} the path may need an acceleration of "
                f"{need[k, i]:.4g} m/s^2 along e{i + 1}, beyond the outer saturation M{i + 1} = {bound[i]:g}; "
                "lower speed or coupling, or raise k_speed."
            )
        g = float(vehicle.gravity)
        if not float(np.max(need[:, 2])) + bound[2] < g:
            raise ValueError(
                f"{owner}: the path may need {float(np.max(need[:, 2])):.4g} m/s^2 down along e3, "
                f"so with M3 = {bound[2]:g} the thrust could point down (need it + M3 < g = {g:g}); lower the speed."
            )

    # ------------------------------------------------------------------ state
    def initial_state(self, x: Vector3 | None = None) -> dict:
        x = jnp.asarray(self.path.position(self.lo)) if x is None else x
        grid = jnp.linspace(self.lo, self.hi, _NEAREST_SAMPLES, endpoint=False)
        d = jnp.sum((jax.vmap(self.path.position)(grid) - x) ** 2, axis=1)
        theta = grid[jnp.argmin(d)]
        rate = self.speed / jnp.sqrt(jnp.sum(time_derivatives(self.path.position, theta, 1)[1] ** 2))
        return {"theta": theta, "theta_rate": rate}  # s = V at the start

    # ------------------------------------------------------------------ the laws
    def instant(self, x: Vector3, state: dict) -> GoalInstant:
        """``gamma``, ``gamma' theta'``, ``x*''`` (P2), the :class:`InstantTarget` and the rates
        ``(theta', theta'')`` (P1) at the position ``x``."""
        theta, theta_dot = state["theta"], state["theta_rate"]
        g0, g1, g2 = time_derivatives(self.path.position, theta, 2)
        norm1 = jnp.sqrt(jnp.sum(g1**2))
        tau = g1 / norm1
        s_dot = -self.k_speed * (norm1 * theta_dot - self.speed) + self.coupling * jnp.tanh(
            jnp.sum(tau * (x - g0)) / self.coupling_length
        )
        theta_ddot = (s_dot - jnp.sum(tau * g2) * theta_dot**2) / norm1
        accel = g2 * theta_dot**2 + g1 * theta_ddot
        target = InstantTarget(g0, heading_rotation(self.path.heading(theta)))
        dtype = jnp.result_type(theta_dot)
        rate = {"theta": theta_dot, "theta_rate": theta_ddot.astype(dtype)}
        return GoalInstant(g0, g1 * theta_dot, accel, target, rate)

    # ------------------------------------------------------------------ what a run reports
    def point(self, t: ScalarLike, state: dict) -> Vector3:
        """``gamma(theta)``: the point of the path the vehicle is steered to."""
        return self.path.position(state["theta"])

    def describe(self) -> dict:
        """The path, its span and start, the speed."""
        return {
            "type": f"path {type(self.path).__name__}",
            "span": [self.lo, self.hi],
            "start": np.asarray(self.start.position).tolist(),
            "speed": float(self.speed),
        }

    def samples(self, t: Float[ArrayLike, " N"], states: dict) -> dict:
        """``x_ref = gamma(theta)`` (N, 3) and ``psi_ref`` (N,) along the run's ``theta``."""
        thetas = jnp.asarray(np.asarray(states["theta"]), dtype=float)
        return {
            "x_ref": np.asarray(jax.vmap(self.path.position)(thetas)),
            "psi_ref": np.asarray(jax.vmap(self.path.heading)(thetas)),
        }
