"""One RKMK4 step (``sim/integrate.py``) against closed forms and an independent integration.

The closed-loop tests see the integrator only through whole trajectories (fourth-order
convergence over 45 s, DOP853 agreement), which costs minutes; these check one step in seconds:

* on a linear field ``y' = A y`` one classical RK4 step is exactly the degree-4 Taylor polynomial
  of ``exp(hA)`` (the stability function of RK4), for the pytree part of the state;
* the Cayley map is ``(I - hat(theta)/2)^{-1} (I + hat(theta)/2)`` (solved with NumPy);
* ``dcay^{-1}`` inverts the right-trivialised differential of ``cay``: moving ``theta`` along
  ``dcay^{-1}_theta(w)`` turns ``cay(theta)`` at the body rate ``w``;
* the attitude step under a body rate whose direction turns (so that the Lie-algebra elements do
  not commute) has a local error of order five against SciPy's DOP853, and the looped and
  unrolled stages give the same step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from vtolpc.geometry.rotations import hat
from vtolpc.sim.integrate import _dcayinv, cayley, rkmk4_step

finite = st.floats(-2.0, 2.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)


def _linear_field(A, B):
    def field(R, y):
        a, b = y
        return jnp.zeros(3), (A @ a, B @ b), a  # no rotation; aux: the first stage's a

    return field


def _taylor4(Z):
    term, total = np.eye(len(Z)), np.eye(len(Z))
    for k in range(1, 5):
        term = term @ Z / k
        total = total + term
    return total


@pytest.mark.parametrize("stage_loop", [True, False])
@given(a=st.lists(finite, min_size=4, max_size=4), b=finite, h=st.floats(0.05, 0.5))
def test_linear_field_step_is_the_rk4_stability_polynomial(stage_loop, a, b, h):
    A = np.array(a).reshape(2, 2)
    B = np.array([[b]])
    y0 = (np.array([1.0, -0.5]), np.array([0.7]))
    R0 = np.eye(3)
    R1, (ya, yb), aux = rkmk4_step(
        _linear_field(jnp.asarray(A), jnp.asarray(B)), jnp.asarray(R0), y0, h, stage_loop=stage_loop
    )
    np.testing.assert_allclose(ya, _taylor4(h * A) @ y0[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(yb, _taylor4(h * B) @ y0[1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(R1, R0, atol=1e-15)
    np.testing.assert_allclose(aux, y0[0], atol=0)  # the auxiliary output is the value at the step start


@given(theta=vec3)
def test_cayley_is_the_closed_form_and_a_rotation(theta):
    K = np.asarray(hat(jnp.asarray(theta)))
    expected = np.linalg.solve(np.eye(3) - K / 2, np.eye(3) + K / 2)
    C = np.asarray(cayley(jnp.asarray(theta)))
    np.testing.assert_allclose(C, expected, atol=1e-12)
    np.testing.assert_allclose(C.T @ C, np.eye(3), atol=1e-12)
    assert np.linalg.det(C) == pytest.approx(1.0, abs=1e-12)


@given(theta=vec3, w=vec3)
def test_dcayinv_inverts_the_right_trivialised_differential_of_cay(theta, w):
    th, ww = jnp.asarray(theta), jnp.asarray(w)
    C, dC = jax.jvp(cayley, (th,), (_dcayinv(th, ww),))
    np.testing.assert_allclose(np.asarray(C).T @ np.asarray(dC), np.asarray(hat(ww)), atol=1e-11)


def _turning_rate(s):
    """A body rate whose direction turns with the clock ``s``: its values at two times do not commute."""
    return jnp.stack([2.0 * jnp.cos(s), 2.0 * jnp.sin(s), 0.5 + 0.0 * s])


def _turning_field(R, y):
    return _turning_rate(y[0]), jnp.ones(1), ()


def _reference(R0, h):
    def rhs(t, r):
        R = r.reshape(3, 3)
        return (R @ np.asarray(hat(_turning_rate(jnp.asarray(t))))).ravel()

    sol = solve_ivp(rhs, (0.0, h), R0.ravel(), method="DOP853", rtol=1e-13, atol=1e-15)
    return sol.y[:, -1].reshape(3, 3)


@pytest.mark.parametrize("stage_loop", [True, False])
def test_attitude_step_has_local_error_of_order_five(stage_loop):
    R0 = np.asarray(cayley(jnp.array([0.3, -0.2, 0.5])))
    errors = []
    for h in (0.2, 0.1):
        R1, _, _ = rkmk4_step(_turning_field, jnp.asarray(R0), jnp.zeros(1), h, stage_loop=stage_loop)
        errors.append(np.abs(np.asarray(R1) - _reference(R0, h)).max())
    assert 24.0 < errors[0] / errors[1] < 40.0, errors  # 2^5 = 32 for a local error O(h^5)


def test_looped_and_unrolled_stages_give_the_same_step():
    R0 = jnp.asarray(cayley(jnp.array([0.3, -0.2, 0.5])))
    looped = rkmk4_step(_turning_field, R0, jnp.zeros(1), 0.15, stage_loop=True)
    unrolled = rkmk4_step(_turning_field, R0, jnp.zeros(1), 0.15, stage_loop=False)
    for a, b in zip(jax.tree_util.tree_leaves(looped), jax.tree_util.tree_leaves(unrolled), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)
