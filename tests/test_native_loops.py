"""A scan longer than the unrolling limit runs natively, as a C loop over its body.

Digital control at 10 Hz with ``dt = 1 ms`` holds each control sample for 100 plant steps:
the loop body holds a ``scan`` of length 100, which the native engine runs (it used to leave
the whole loop to XLA), with XLA's summaries.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import vtolpc.engines.native as _native
from test_native import _assert_summaries_equal, _both
from vtolpc.analysis.comparison import build_comparison_controller
from vtolpc.scenarios.library import get_scenario
from vtolpc.sim.spec import Timing
from vtolpc.verify.sampling import sample_initial_conditions

pytestmark = pytest.mark.skipif(not _native.native_available()[0], reason="no working C++ compiler")


def test_digital_10_hz_at_1_ms_runs_natively_and_equals_xla():
    sc = get_scenario("paper-case2")
    ic = sample_initial_conditions(13, np.asarray(sc.initial.x), seed=2)
    timing = Timing(0.5, 1e-3, "digital", 10.0)  # 100 plant steps per control period
    assert timing.substeps == 100
    native, xla = _both(sc, ic, build_comparison_controller("paper", sc), timing)  # asserts the report says native
    _assert_summaries_equal(native, xla, 1e-9)


def _long_scan(c):
    x, k, zero = c

    def step(s, _):
        y, j, z = s
        return (0.999 * y + 0.001 * jnp.sin(y) + z, j + 1, z * 0.0), None  # z stays a structural zero

    (x, k, zero), _ = jax.lax.scan(step, (x, k, zero), None, length=150)
    return x, k, zero


def test_a_long_scan_is_a_loop_with_the_scan_result():
    rng = np.random.default_rng(0)
    carry = (rng.normal(size=(11, 3)), np.arange(11, dtype=np.int32), np.zeros(11))
    loop = _native.NativeLoop(_long_scan, jax.tree_util.tree_map(lambda a: a[0], carry), np.float64)
    assert "for (long" in loop.source
    got = loop(carry, 2)
    want = jax.vmap(lambda c: _long_scan(_long_scan(c)))(carry)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=1e-13, atol=1e-13)


def test_a_long_scan_over_inputs_is_refused_with_the_reason():
    def body(x):
        return jax.lax.scan(lambda s, u: (s + u, None), x, jnp.arange(100.0))[0]

    with pytest.raises(_native.NativeUnsupported, match="scan of length 100 .* per-iteration inputs"):
        _native.NativeLoop(body, jnp.zeros(()), np.float64)


def test_a_long_scan_with_per_iteration_outputs_is_refused_with_the_reason():
    def body(x):
        return jax.lax.scan(lambda s, _: (s + 1.0, s), x, None, length=100)[0]  # ys = s, never used

    with pytest.raises(_native.NativeUnsupported, match="scan of length 100 .* per-iteration inputs or outputs"):
        _native.NativeLoop(body, jnp.zeros(()), np.float64)


def _long_scan_with_a_flag(c):
    x, flag = c

    def step(s, _):
        y, f = s
        return (jnp.where(f, y + 1.0, 0.5 * y), jnp.logical_not(f)), None  # a boolean loop variable

    return jax.lax.scan(step, (x, flag), None, length=101)[0]


def test_a_long_scan_carries_a_boolean_loop_variable():
    carry = (np.linspace(-1.0, 1.0, 7), np.arange(7) % 2 == 0)
    loop = _native.NativeLoop(_long_scan_with_a_flag, jax.tree_util.tree_map(lambda a: a[0], carry), np.float64)
    got, want = loop(carry, 1), jax.vmap(_long_scan_with_a_flag)(carry)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(got[1], want[1])


def _sin_around_a_long_scan(x):
    """``sin`` of the carry before, inside and after a long scan: the same text in three scopes."""
    before = jnp.sin(x)
    x, _ = jax.lax.scan(lambda y, _: (0.999 * y + 0.001 * jnp.sin(y), None), x, None, length=150)
    return x + jnp.sin(x) + before


def test_an_expression_inside_a_long_scan_is_not_reused_after_it():
    """The scalariser writes an expression once per scope: the loop body's ``sin`` of its carry
    is neither the ``sin`` before the loop nor the one after it."""
    x = np.random.default_rng(1).normal(size=(9, 3))
    loop = _native.NativeLoop(_sin_around_a_long_scan, x[0], np.float64)
    np.testing.assert_allclose(
        loop(x, 2), jax.vmap(lambda c: _sin_around_a_long_scan(_sin_around_a_long_scan(c)))(x), rtol=1e-13, atol=1e-13
    )
