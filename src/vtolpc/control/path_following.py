r"""Path following through the eq. (6) composition (the paper's Remark V.5): a closed path, an
assigned speed along it, and no time schedule.

The path is a closed curve ``gamma(theta)`` (any :class:`~vtolpc.references.AbstractReference`
read as a curve of its parameter ``theta`` over one period of its :meth:`span`, with its heading
``psi*(theta)``). The point the vehicle is steered to, ``gamma(theta)``, moves along the path by
a *timing law*, virtual-time dynamics that are part of the controller's state
``z = (PMPC state, extraction state, theta, theta')``: the point's speed along the path,
``s = |gamma'(theta)| theta'``, obeys

.. math::
    \dot s = -k_s (s - V) + c \tanh\big(\tau(\theta)\cdot(x - \gamma(\theta)) / \ell\big),
    \qquad \tau = \gamma' / |\gamma'|, \tag{P1}

that is ``theta'' = (s' - (tau . gamma'') theta'^2) / |gamma'|``. ``V`` is the assigned speed, ``k_s``
the speed gain, ``c`` (m/s^2) the bound of the coupling that holds the point back while the
vehicle lags behind it (``tau . (x - gamma) < 0``) and ``ell`` its length scale. The position law
is (T1) of :mod:`vtolpc.control.tracking` on ``xt = x - gamma(theta)``, ``vt = v - gamma'(theta)
theta'``, with the feedforward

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
``|s'| <= 2 c``; the constructor checks ``A_i = max_theta (2 c |tau_i| + S^2 |kappa n_i|) < M_i``
(the outer saturation, as eq. A2) and ``A_3 + M_3 < g`` (the thrust points up, eq. T2).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.attitude.paper import AbstractAC
from vtolpc.control.composition import AbstractController, ControlOutput, compose, nominal_vehicle_and_target
from vtolpc.control.extraction.paper import AbstractExtraction
from vtolpc.control.pmpc.paper import AbstractPMPC
from vtolpc.control.tracking import InstantTarget, check_modules, heading_attitude, tracking_thrust
from vtolpc.model.target import Target
from vtolpc.model.vehicle import State, Vehicle
from vtolpc.references.base import AbstractReference, time_derivatives
from vtolpc.validation import nonnegative_scalar, positive_scalar

__all__ = ["PathFollowingController"]

_SAMPLES = 2001  # the path's checks
_NEAREST_SAMPLES = 720  # the start point: the nearest of these to the initial position
_CLOSED_RTOL = 1e-9


def _outer_bound(pmpc) -> np.ndarray:
    sat = getattr(pmpc, "saturation", None)
    if sat is None:
        raise TypeError(
            f"PathFollowingController pmpc {type(pmpc).__name__} has no outer saturation, so its authority "
            "along the path cannot be checked; give a saturated law or check_authority=False."
        )
    return np.asarray(sat.bound, dtype=float) * np.ones(3)


class PathFollowingController(AbstractController):
    """The eq. (6) composition following a closed path at an assigned speed, laws (P1), (P2), (T1).

    Parameters
    ----------
    pmpc, extraction, attitude : the three modules (as :class:`~vtolpc.control.tracking.TrackingController`).
    path : AbstractReference
        The curve ``gamma(theta)``, closed over its :meth:`span` ``[lo, hi]`` (``hi > lo``:
        ``gamma`` and ``gamma'`` equal at both ends), with a tangent that never vanishes.
    speed : float
        ``V > 0`` (m/s), the speed along the path.
    vehicle : Vehicle
        The nominal vehicle (default the paper's).
    k_speed : float
        ``k_s > 0`` (1/s), the speed loop's gain (default 2).
    coupling : float
        ``c >= 0`` (m/s^2), how hard the point waits for a lagging vehicle (default 0.5).
    coupling_length : float
        ``ell > 0`` (m), the coupling's length scale (default 1).
    check_authority : bool
        Check the acceleration bound of the module docstring before flying (default True).

    Notes
    -----
    ``z = (PMPC state, extraction state, theta, theta')``; :meth:`initial_integral_state_at`
    starts ``theta`` at the path's point nearest the initial position (there is no schedule)
    and ``theta' = V / |gamma'(theta)|`` (``s = V``). ``target`` is ``gamma(lo)`` with its heading.
    """

    pmpc: AbstractPMPC
    extraction: AbstractExtraction
    attitude: AbstractAC
    path: AbstractReference
    vehicle: Vehicle
    target: Target
    speed: jnp.ndarray
    k_speed: jnp.ndarray
    coupling: jnp.ndarray
    coupling_length: jnp.ndarray
    lo: float = eqx.field(static=True)
    hi: float = eqx.field(static=True)

    @property
    def follows_reference(self) -> bool:
        """True: errors are measured against the path point ``gamma(theta)``."""
        return True

    def __init__(
        self,
        pmpc,
        extraction,
        attitude,
        path,
        speed,
        vehicle=None,
        k_speed=2.0,
        coupling=0.5,
        coupling_length=1.0,
        check_authority=True,
    ):
        check_modules("PathFollowingController", pmpc, extraction, attitude, ("path", path))
        self.speed = jnp.asarray(positive_scalar(speed, "PathFollowingController speed"))
        self.k_speed = jnp.asarray(positive_scalar(k_speed, "PathFollowingController k_speed"))
        self.coupling = jnp.asarray(nonnegative_scalar(coupling, "PathFollowingController coupling"))
        self.coupling_length = jnp.asarray(positive_scalar(coupling_length, "PathFollowingController coupling_length"))
        lo, hi = (float(a) for a in path.span())
        if not hi > lo:
            raise ValueError(
                f"PathFollowingController path {type(path).__name__} has no span (span() = ({lo:g}, {hi:g})): "
                "a path must be a closed curve over one period."
            )
        self.lo, self.hi = lo, hi
        self.path = path
        thetas = np.linspace(lo, hi, _SAMPLES)
        jets = jax.vmap(lambda s: jnp.stack(time_derivatives(path.position, s, 2)))(jnp.asarray(thetas))
        jets = np.asarray(jets)
        _check_closed(path, jets, lo, hi)
        tangent = np.linalg.norm(jets[:, 1], axis=1)
        k = int(np.argmin(tangent))
        scale = max(1.0, float(np.max(np.abs(jets[:, 0]))))
        if not tangent[k] > 1e-6 * scale:
            raise ValueError(
                f"PathFollowingController path {type(path).__name__} has a zero tangent at theta = {thetas[k]:.6g} "
                f"(|gamma'| = {tangent[k]:.3g}): the point on the path is not defined to move; reparametrise the path."
            )
        start = path.jet(lo, order=0)
        target = Target(np.asarray(start.position[0]), np.asarray(heading_attitude(start.heading[0])))
        vehicle, target = nominal_vehicle_and_target("PathFollowingController", vehicle, target)
        pmpc.check_vehicle(vehicle)
        self.pmpc, self.extraction, self.attitude = pmpc, extraction, attitude
        self.vehicle, self.target = vehicle, target
        if check_authority:
            self._check_authority(thetas, jets, tangent)

    # ------------------------------------------------------------------ checks
    def _check_authority(self, thetas, jets, tangent) -> None:
        """The acceleration bound of the module docstring against the outer saturation and (T2)."""
        V, ks, c = float(self.speed), float(self.k_speed), float(self.coupling)
        tau = jets[:, 1] / tangent[:, None]
        normal = (jets[:, 2] - tau * np.sum(tau * jets[:, 2], axis=1, keepdims=True)) / tangent[:, None] ** 2
        need = 2.0 * c * np.abs(tau) + (V + c / ks) ** 2 * np.abs(normal)  # (n, 3)
        bound = _outer_bound(self.pmpc)
        k, i = np.unravel_index(int(np.argmax(need - bound)), need.shape)
        if not need[k, i] < bound[i]:
            raise ValueError(
                f"PathFollowingController: at theta = {thetas[k]:.6g} the path may need an acceleration of "
                f"{need[k, i]:.4g} m/s^2 along e{i + 1}, beyond the outer saturation M{i + 1} = {bound[i]:g}; "
                "lower speed or coupling, or raise k_speed."
            )
        g = float(self.vehicle.gravity)
        if not float(np.max(need[:, 2])) + bound[2] < g:
            raise ValueError(
                f"PathFollowingController: the path may need {float(np.max(need[:, 2])):.4g} m/s^2 down along e3, "
                f"so with M3 = {bound[2]:g} the thrust could point down (need it + M3 < g = {g:g}); lower the speed."
            )

    # ------------------------------------------------------------------ state
    @property
    def integral_dim(self) -> int:
        """``p + q + 2``: the PMPC's state, the extraction map's state, then ``theta, theta'``."""
        return self.pmpc.integral_dim + self.extraction.state_dim + 2

    def initial_integral_state(self):
        return self._initial_state(None, jnp.asarray(self.path.position(self.lo)))

    def initial_integral_state_at(self, state: State):
        return self._initial_state(state.R, state.x)

    def _initial_state(self, R, x):
        grid = jnp.linspace(self.lo, self.hi, _NEAREST_SAMPLES, endpoint=False)
        d = jnp.sum((jax.vmap(self.path.position)(grid) - x) ** 2, axis=1)
        theta = grid[jnp.argmin(d)]
        parts = [self.pmpc.initial_integral_state()]
        if self.extraction.state_dim:
            parts.append(self.extraction.initial_state(self.target, R))
        rate = self.speed / jnp.sqrt(jnp.sum(time_derivatives(self.path.position, theta, 1)[1] ** 2))
        timing = jnp.stack([theta, rate]).astype(parts[0].dtype)  # s = V at the start
        return jnp.concatenate([*parts, timing])

    # ------------------------------------------------------------------ the laws
    def instant(self, x, z):
        """``(gamma, gamma' theta', x*'')`` (P2), the :class:`InstantTarget` and ``theta''`` (P1)
        at the position ``x`` and the timing states ``theta, theta' = z[-2:]``."""
        theta, theta_dot = z[-2], z[-1]
        g0, g1, g2 = time_derivatives(self.path.position, theta, 2)
        norm1 = jnp.sqrt(jnp.sum(g1**2))
        tau = g1 / norm1
        s_dot = -self.k_speed * (norm1 * theta_dot - self.speed) + self.coupling * jnp.tanh(
            jnp.sum(tau * (x - g0)) / self.coupling_length
        )
        theta_ddot = (s_dot - jnp.sum(tau * g2) * theta_dot**2) / norm1
        accel = g2 * theta_dot**2 + g1 * theta_ddot
        return (g0, g1 * theta_dot, accel), InstantTarget(g0, heading_attitude(self.path.heading(theta))), theta_ddot

    def __call__(self, state: State, z) -> ControlOutput:
        veh, ex, p = self.vehicle, self.extraction, self.pmpc.integral_dim
        stateful = ex.state_dim > 0

        def reference(xx, vv, zz):
            (xr, vr, ar), tgt, _ = self.instant(xx, zz)
            Td = tracking_thrust(self.pmpc, xx - xr, vv - vr, zz[:p], ar, veh)
            h = zz[p:-2]
            return Td, (ex.reference_attitude(Td, xx, tgt, h) if stateful else ex.reference_attitude(Td, xx, tgt))

        def rate(xx, vv, zz, RR):
            (xr, vr, _), tgt, theta_ddot = self.instant(xx, zz)
            parts = [self.pmpc.integral_rate(xx - xr, vv - vr, zz[:p], veh)]
            if stateful:
                parts.append(ex.state_rate(zz[p:-2], RR, tgt))
            return jnp.concatenate([*parts, jnp.stack([zz[-1], theta_ddot]).astype(zz.dtype)])

        return compose(reference, rate, True, state, z, self.attitude, veh)

    # ------------------------------------------------------------------ what a run reports
    def reference_point(self, t, z):
        """``gamma(theta)``: the point of the path the vehicle is steered to (``theta`` from ``z``)."""
        return self.path.position(z[-2])

    def describe_reference(self) -> dict:
        """The path, its span and start, the speed; ``timing_states = 2`` (``theta, theta'``)."""
        return {
            "type": f"path {type(self.path).__name__}",
            "span": [self.lo, self.hi],
            "start": np.asarray(self.target.position).tolist(),
            "speed": float(self.speed),
            "timing_states": 2,
        }

    def reference_samples(self, t, z=None) -> dict:
        """``x_ref = gamma(theta)`` (N, 3) and ``psi_ref`` (N,) along the run's ``theta`` (``z[:, -2]``)."""
        thetas = jnp.asarray(np.asarray(z)[:, -2], dtype=float)
        return {
            "x_ref": np.asarray(jax.vmap(self.path.position)(thetas)),
            "psi_ref": np.asarray(jax.vmap(self.path.heading)(thetas)),
        }


def _check_closed(path, jets, lo, hi) -> None:
    """``ValueError`` unless ``gamma`` and ``gamma'`` agree at both ends of the span."""
    scale = max(1.0, float(np.max(np.abs(jets[:, 0]))), float(np.max(np.abs(jets[:, 1]))))
    for order, what in ((0, "position"), (1, "tangent")):
        gap = float(np.max(np.abs(jets[-1, order] - jets[0, order])))
        if gap > _CLOSED_RTOL * scale:
            raise ValueError(
                f"PathFollowingController path {type(path).__name__} is not closed: its {what} differs by {gap:.3g} "
                f"between theta = {lo:g} and {hi:g}; give a closed curve (a circle, ellipse, lemniscate)."
            )
