"""The reference row of ``vtolpc bench``: an adaptive SciPy DOP853 integration of the same closed loop.

The feedback and the rigid-body equations are jitted and called from Python by
:func:`scipy.integrate.solve_ivp` (``DOP853``, ``rtol = atol = 1e-9``, the attitude integrated as
a matrix ODE): the time a user would get from a general-purpose adaptive integrator, and the
ratios of the simulator's runs to it (``speedup_vs_scipy``). The final positions of the two
integrations are compared (``final_x_difference_m``), so a fast but wrong simulator shows.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.base import AbstractController
from vtolpc.geometry.rotations import hat
from vtolpc.model.vehicle import State, Vehicle, rigid_body_rates

__all__ = ["scipy_baseline"]


def scipy_baseline(
    controller: AbstractController,
    plant: Vehicle,
    initial: State,
    t_final: float,
    say: Callable[[str], None],
) -> dict:
    """Integrate the closed loop over ``t_final`` with SciPy's DOP853; ``{"skipped": True, "note"}``
    without SciPy (a test-only dependency)."""
    try:
        from scipy.integrate import solve_ivp
    except ImportError:
        return {"skipped": True, "note": "scipy is not installed (it is a test-only dependency); baseline skipped."}

    z0 = controller.initial_state(initial)
    z_flat0 = np.asarray(z0.flatten(), dtype=float)  # the controller state as one flat vector (its layout)
    p = int(z_flat0.shape[0])

    def field(y):
        x, v, R, w = y[0:3], y[3:6], y[6:15].reshape(3, 3), y[15:18]
        z = z0.unflatten(y[18 : 18 + p])
        out = controller(State(x, v, R, w), z)
        x_dot, v_dot, w_dot = rigid_body_rates(plant, State(x, v, R, w), out.thrust, out.torque)
        return jnp.concatenate([x_dot, v_dot, (R @ hat(w)).reshape(9), w_dot, z.flat_rate(out.z_dot)])

    rhs_jit = jax.jit(field)
    y0 = np.concatenate(
        [np.asarray(a, dtype=float).reshape(-1) for a in (initial.x, initial.v, initial.R, initial.w, z_flat0)]
    )
    rhs_jit(y0).block_until_ready()  # compile outside the timing

    say(f"baseline: scipy DOP853 (rtol = atol = 1e-9), {t_final:g} s closed loop ...")
    t0 = time.perf_counter()
    sol = solve_ivp(lambda t, y: np.asarray(rhs_jit(y)), (0.0, t_final), y0, method="DOP853", rtol=1e-9, atol=1e-9)
    elapsed = time.perf_counter() - t0
    if not sol.success:  # pragma: no cover - the closed loop is smooth and bounded
        return {"skipped": True, "note": f"scipy DOP853 failed: {sol.message}"}
    y_end = sol.y[:, -1]
    R_end = y_end[6:15].reshape(3, 3)
    return {
        "method": "scipy.integrate.solve_ivp DOP853, rtol=1e-9, atol=1e-9, jitted closed-loop field",
        "scipy_dop853_s": elapsed,
        "nfev": int(sol.nfev),
        "n_accepted_steps": int(sol.t.size - 1),
        "us_per_field_eval": 1e6 * elapsed / max(int(sol.nfev), 1),
        "final_x": y_end[0:3].tolist(),
        "final_R_orthogonality_error": float(np.linalg.norm(R_end.T @ R_end - np.eye(3))),
    }
