"""Independent helpers for the tests: NumPy SO(3) kernels, finite differences with their error
bounds, the check of eq. (8) along a logged trajectory, and the closed loop as a plain vector field on R^(18+p) (R as nine entries), all written
without the library's own kernels or integrator."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import vtolpc

E3 = np.array([0.0, 0.0, 1.0])


# ----------------------------------------------------------------------------- hover closed forms
def tanh_level_inverse(y, lam=1.0, M=5.0):
    """The input of the level ``lam sigma(s / lam)``, ``sigma = M tanh(s / M)``, that outputs ``y``:
    ``lam M atanh(y / (lam M))``."""
    return lam * M * np.arctanh(y / (lam * M))


def static_offset(d, level_inverse=tanh_level_inverse, lam=0.4, K2=0.4):
    """Hover offset of eq. (9) for the deficit ``d = g (rho - 1)``: ``K2 xt3 = lam sigma^-1(sigma^-1(d) / lam)``."""
    return level_inverse(level_inverse(d), lam) / K2


def pid_tanh_offset(d, Kg=0.5, Kq=1.0, M=5.0):
    """Hover offset of eq. (11) with ``sigma = M tanh(s / M)``: ``sigma(yc) + v1 = sigma^-1(d)`` with
    ``yc = d``, so the anti-windup level supplies ``sigma^-1(d) - sigma(d)`` and
    ``Kq qe = Kg sigma^-1((sigma^-1(d) - sigma(d)) / Kg)``."""
    return tanh_level_inverse(tanh_level_inverse(d, M=M) - M * np.tanh(d / M), Kg, M) / Kq


# ----------------------------------------------------------------------------- SO(3), NumPy
def hat_np(w):
    w = np.asarray(w, dtype=float)
    z = np.zeros_like(w[..., 0])
    return np.stack(
        [
            np.stack([z, -w[..., 2], w[..., 1]], -1),
            np.stack([w[..., 2], z, -w[..., 0]], -1),
            np.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def vee_skew_np(A):
    """vee of the skew part of A."""
    A = np.asarray(A, dtype=float)
    return 0.5 * np.stack([A[..., 2, 1] - A[..., 1, 2], A[..., 0, 2] - A[..., 2, 0], A[..., 1, 0] - A[..., 0, 1]], -1)


def rodrigues_np(phi):
    """exp(hat(phi)) for one rotation vector (independent of the library)."""
    phi = np.asarray(phi, dtype=float)
    t = np.linalg.norm(phi)
    K = hat_np(phi)
    if t < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(t) / t * K + (1 - np.cos(t)) / t**2 * (K @ K)


def rot_z(psi):
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def tT(A):
    return np.swapaxes(A, -1, -2)


# ----------------------------------------------------------------------------- finite differences
def central_diff(f, dt):
    """Second-order central difference of samples ``f[k]`` (axis 0), at samples 1..N-2."""
    return (f[2:] - f[:-2]) / (2.0 * dt)


def third_diff_bound(f, dt, window=3):
    """Local bound of |f'''| (per sample 1..N-2) from third differences, max over a window.

    Used to justify the dt^2 tolerance of a central difference: its error is dt^2/6 f'''(t) + O(dt^4).
    """
    d3 = np.abs(f[3:] - 3 * f[2:-1] + 3 * f[1:-2] - f[:-3]) / dt**3
    d3 = d3.reshape(len(d3), -1).max(axis=1)
    # third difference k (covering samples k..k+3) is attributed to central samples k+1 and k+2
    per = np.maximum(np.concatenate([d3, d3[-1:]]), np.concatenate([d3[:1], d3]))
    if window > 1:
        from numpy.lib.stride_tricks import sliding_window_view

        pad = np.pad(per, (window // 2, window // 2), mode="edge")
        per = sliding_window_view(pad, window).max(axis=1)
    return per  # length N-2, aligned with central_diff


def central_diff_tolerance(f, dt, slack=1.5, floor=1e-9):
    """Per-sample tolerance for a central difference of ``f``: slack * dt^2/6 |f'''| + floor."""
    return slack * dt**2 / 6.0 * third_diff_bound(f, dt) + floor


# ----------------------------------------------------------------------------- eq. (8) along a trajectory
def eq8_residuals(traj, inertia, dt):
    """Residuals and per-sample tolerances of eq. (8) and of the reference derivatives."""
    d = traj.diagnostics
    Rt, wt, tau_d, Rr, wr, wr_dot = (d[k] for k in ("Rt", "wt", "tau_d", "Rr", "wr", "wr_dot"))
    J = np.asarray(inertia)
    Jn = np.linalg.norm(J, 2)
    mid = slice(1, -1)
    out = {}
    # Rt' = Rt hat(wt)
    r = central_diff(Rt, dt) - Rt[mid] @ hat_np(wt[mid])
    out["Rt' = Rt hat(wt)"] = (np.abs(r).max(axis=(1, 2)), central_diff_tolerance(Rt, dt), np.abs(wt).max())
    # J wt' + wt x J wt = tau_d
    r = central_diff(wt, dt) @ J.T + np.cross(wt[mid], wt[mid] @ J.T) - tau_d[mid]
    out["J wt' + wt x J wt = tau_d"] = (
        np.abs(r).max(axis=1),
        Jn * central_diff_tolerance(wt, dt, floor=1e-8),
        np.abs(tau_d).max(),
    )
    # wr = vee(Rr^T Rr')  (Rr^T Rr' is skew: compare its skew part and check the symmetric part vanishes)
    W = tT(Rr[mid]) @ central_diff(Rr, dt)
    out["wr = vee(Rr^T Rr')"] = (
        np.abs(vee_skew_np(W) - wr[mid]).max(axis=1),
        central_diff_tolerance(Rr, dt),
        np.abs(wr).max(),
    )
    out["Rr^T Rr' skew"] = (np.abs(W + tT(W)).max(axis=(1, 2)), 2 * central_diff_tolerance(Rr, dt), np.abs(wr).max())
    # wr' = wr_dot
    out["wr' = wr_dot"] = (
        np.abs(central_diff(wr, dt) - wr_dot[mid]).max(axis=1),
        central_diff_tolerance(wr, dt, floor=1e-8),
        np.abs(wr_dot).max(),
    )
    return out


def assert_eq8(traj, inertia, dt):
    for name, (res, tol, _) in eq8_residuals(traj, inertia, dt).items():
        k = int(np.argmax(res / tol))
        assert np.all(res <= tol), (
            f"{name} violated at t = {traj.t[k + 1]:.4f} s: residual {res[k]:.3g} > tolerance {tol[k]:.3g}"
        )


# ----------------------------------------------------------------------------- closed loop on R^(18+p)
def closed_loop_rhs(controller, plant=None):
    """Jitted vector field of the continuous closed loop with R flattened to 9 entries:
    ``y = (x, v, R.ravel(), w, z)``, ``z`` the controller state flat in its layout
    (:meth:`ControllerState.flatten`); R' = R hat(w) is integrated as a matrix ODE (no Lie group)."""
    plant = controller.vehicle if plant is None else plant
    J = np.asarray(plant.inertia)
    Jinv = np.linalg.inv(J)
    m, g = float(plant.mass), float(plant.gravity)
    template = controller.initial_state()

    def rhs(y):
        x, v, R, w = y[0:3], y[3:6], y[6:15].reshape(3, 3), y[15:18]
        z = template.unflatten(y[18:])
        out = controller(vtolpc.State(x, v, R, w), z)
        xd = v
        vd = g * E3 - out.thrust / m * R[:, 2]
        Rd = R @ jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        wd = Jinv @ (out.torque - jnp.cross(w, J @ w))
        return jnp.concatenate([xd, vd, Rd.ravel(), wd, z.flat_rate(out.z_dot)])

    return jax.jit(rhs)


def flat_state(z):
    """A controller state (or a flat array) as a flat float array, in the layout of its parts."""
    if isinstance(z, vtolpc.ControllerState):
        return np.asarray(z.flatten(), dtype=float)
    return np.zeros(0) if z is None else np.asarray(z, dtype=float)


def flat_states(z) -> np.ndarray:
    """A trajectory's controller states (a ControllerState of (N, ...) arrays) as (N, p), in layout order."""
    named = z.named()
    n = len(np.asarray(next(iter(jax.tree_util.tree_leaves(z)))))
    cols = [np.asarray(a, dtype=float).reshape(n, -1) for a in named.values()]
    return np.concatenate(cols, axis=1) if cols else np.zeros((n, 0))


def state_of(controller, flat):
    """The controller's state with the flat entries ``flat`` (its layout)."""
    return controller.initial_state().unflatten(jnp.asarray(flat, dtype=float))


def pack(state, z=None):
    x, v, R, w = (np.asarray(a, dtype=float) for a in state)
    return np.concatenate([x, v, R.ravel(), w, flat_state(z)])


def unpack(y):
    """``(State, flat z)`` of packed rows ``y`` (the inverse of :func:`pack`)."""
    y = np.asarray(y)
    return vtolpc.State(y[..., 0:3], y[..., 3:6], y[..., 6:15].reshape(y.shape[:-1] + (3, 3)), y[..., 15:18]), y[
        ..., 18:
    ]


@st.composite
def upward_thrusts(draw):
    """Any thrust with an upward component (e3 . T < 0), from nearly horizontal to huge."""
    scale = draw(st.sampled_from([1e-3, 1.0, 20.0, 1e4]))
    horiz = draw(arrays(np.float64, 2, elements=st.floats(-1, 1)))
    up = draw(st.floats(1e-3, 1.0))
    return scale * np.array([horiz[0], horiz[1], -up])


def fast_subset(values, fast):
    """``values`` as pytest parameters, those not in ``fast`` marked ``slow``.

    The default suite (``make test``, CI) runs the representative cases in ``fast``; ``make
    test-all`` runs every case. A value may be a tuple, for a parametrisation of several names.
    A name in ``fast`` that is not among ``values`` (a typo would leave every case out) is an error.
    """
    values = list(values)
    missing = [f for f in fast if f not in values]
    if missing:
        raise ValueError(f"fast_subset: {missing} not among the parameters {values}")
    return [
        v if v in fast else pytest.param(*(v if isinstance(v, tuple) else (v,)), marks=pytest.mark.slow) for v in values
    ]
