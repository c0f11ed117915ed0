"""Saturation functions (paper Sec. VI-A conditions (i)-(iv)).

Every member of the family is checked for the class conditions: odd, ``s sigma(s) > 0``,
``sigma'(0) = 1``, ``|sigma| <= M``; the linear-zone saturation also for exactness on
``|s| <= L`` and for the order of contact at its joins; and the autodiff first and second
derivatives (which the controller's ``Rr''`` uses) against finite differences everywhere,
joins included.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jax.experimental import jet

from vtolpc.control.saturation import AbstractSaturation, LinearZoneSaturation, TanhSaturation

ORDERS = (2, 3, 4, 6)


@st.composite
def saturations(draw, kinds=("tanh", "linear-zone")):
    """A saturation with random bounds (scalar M, so every component is the same function)."""
    kind = draw(st.sampled_from(kinds))
    M = draw(st.floats(0.3, 9.5))
    if kind == "tanh":
        return TanhSaturation(M)
    ratio = draw(st.floats(0.05, 0.95))
    return LinearZoneSaturation(M, ratio * M, order=draw(st.sampled_from(ORDERS)))


def _linear(sat) -> float:
    return float(sat.linear[0]) if isinstance(sat, LinearZoneSaturation) else 0.0


@st.composite
def saturation_and_point(draw, kinds=("tanh", "linear-zone")):
    """A saturation and a point, biased towards 0, the joins ``+-L`` (exactly and nearby) and the tail."""
    sat = draw(saturations(kinds))
    M, L = float(sat.bound[0]), _linear(sat)
    anchor = draw(st.sampled_from([0.0, L, -L, 2.0 * M, -2.0 * M]))
    # no subnormals: XLA on the CPU flushes them to zero, so sigma(2e-311) = 0 (a property of the
    # runtime, not of the saturation)
    small = st.floats(-1e-3, 1e-3, allow_subnormal=False)
    offset = draw(st.one_of(st.just(0.0), small, st.floats(-3.0 * M, 3.0 * M, allow_subnormal=False)))
    return sat, anchor + offset


@jax.jit
def _jet(sat, s):
    """``sigma, sigma', sigma''`` of the first component at ``s`` by forward-mode autodiff."""

    def f(x):
        return sat(jnp.full(3, x))[0]

    d1 = jax.grad(f)
    return f(s), d1(s), jax.grad(d1)(s)


@jax.jit
def _slope_at_zero(sat):
    return jax.jacfwd(sat)(jnp.zeros(3))


def _value(sat, s):
    return float(_jet(sat, s)[0])


# ----------------------------------------------------------------------------- class conditions
@given(saturation_and_point())
def test_odd(case):
    sat, s = case
    assert _value(sat, -s) == -_value(sat, s)


@given(saturation_and_point())
def test_sign_condition_and_bound(case):
    sat, s = case
    y, M = _value(sat, s), float(sat.bound[0])
    assert abs(y) <= M
    if s != 0.0:
        assert np.sign(y) == np.sign(s)  # s sigma(s) > 0 (the product itself may underflow)
    # strictly inside the bound wherever float64 can tell tanh from 1
    if abs(s) < 5.0 * M:
        assert abs(y) < M


@given(saturations())
def test_unit_slope_at_zero(sat):
    slope = _slope_at_zero(sat)
    np.testing.assert_allclose(slope, np.eye(3), rtol=0, atol=1e-15)


@given(saturation_and_point())
def test_monotone_with_slope_at_most_one(case):
    # 0 < sigma' <= 1 makes every needed-authority in the hover analysis grow with |rho - 1|
    sat, s = case
    d1 = float(_jet(sat, s)[1])
    assert 0.0 < d1 <= 1.0 + 1e-15 or abs(s) > 15 * float(sat.bound[0])  # tanh' underflows far out


@given(saturation_and_point(kinds=("linear-zone",)))
def test_linear_zone_is_exact(case):
    sat, s = case
    L = _linear(sat)
    if abs(s) <= L:
        y, d1, d2 = (float(a) for a in _jet(sat, s))
        assert y == s and d1 == 1.0 and d2 == 0.0
    else:
        y = abs(_value(sat, s))
        assert y <= abs(s)
        if abs(s) - L > 0.1 * (float(sat.bound[0]) - L):  # (|s| - L)^(n+1) is above rounding
            assert y < abs(s)


def test_linear_zone_joins_are_exact_at_the_breakpoints():
    sat = LinearZoneSaturation(5.0, 3.0)
    s = jnp.array([3.0, -3.0, 2.999999999])
    assert np.array_equal(np.asarray(sat(s)), np.asarray(s))
    assert float(sat(jnp.full(3, 3.1))[0]) < 3.1


@given(saturations(kinds=("tanh",)))
def test_tanh_has_no_linear_zone(sat):
    # the reason the saturated PID (11) keeps an offset with tanh
    s = jnp.array([1e-3, 0.5, 2.0]) * sat.bound[0]
    assert np.all(np.asarray(sat(s)) < np.asarray(s))


# ----------------------------------------------------------------------------- derivatives
@settings(max_examples=80)
@given(saturation_and_point())
def test_autodiff_derivatives_match_finite_differences(case):
    """First and second derivatives by autodiff vs central differences, joins included."""
    sat, s = case
    M = float(sat.bound[0])
    width = min(M, M - _linear(sat)) if isinstance(sat, LinearZoneSaturation) else M  # where sigma bends
    h = 1e-4 * width
    fm, f0, fp = (_value(sat, s + k * h) for k in (-1, 0, 1))
    _, d1, d2 = (float(a) for a in _jet(sat, s))
    fd1 = (fp - fm) / (2 * h)
    fd2 = (fp - 2 * f0 + fm) / h**2
    # |sigma'''| <= C / width^2 (C = 20 covers tanh and every tail order here); the central
    # differences err by h^2/6 |sigma'''| (first) and by h/3 |sigma'''| (second: at a C^2 join
    # sigma''' jumps, so only O(h)), plus rounding eps M / h and 4 eps M / h^2
    third = 20.0 / width**2
    eps = np.finfo(float).eps
    assert fd1 == pytest.approx(d1, abs=h**2 / 6 * third + 4 * eps * M / h + 1e-14)
    assert fd2 == pytest.approx(d2, abs=h / 3 * third + 8 * eps * M / h**2 + 1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_linear_zone_join_has_the_documented_order_of_contact(order):
    """Derivatives 2..n vanish at the join from outside; the (n+1)-th equals -(n+1)!/(n c^n)."""
    M, L = 5.0, 3.0
    c = M - L
    sat = LinearZoneSaturation(M, L, order=order)

    def f(x):
        return sat(jnp.full(3, x))[0]

    def derivatives(x):  # sigma', ..., sigma^(n+1) at x by Taylor-mode autodiff
        _, series = jet.jet(f, (x,), ((1.0,) + (0.0,) * order,))
        return [float(d) for d in series]

    outside, inside = derivatives(L + 1e-7), derivatives(L - 1e-7)
    assert outside[0] == pytest.approx(1.0, abs=1e-6)
    for k in range(2, order + 1):
        assert abs(outside[k - 1]) < 1e-5, k
    assert outside[order] == pytest.approx(-math.factorial(order + 1) / (order * c**order), rel=1e-4)
    assert inside == [1.0] + [0.0] * order  # inside: the identity


# ----------------------------------------------------------------------------- inverse, scaling
@given(saturations(), st.lists(st.floats(-0.999, 0.999), min_size=3, max_size=3))
def test_inverse_inverts(sat, fractions):
    y = np.asarray(fractions) * np.asarray(sat.bound)
    s = sat.inverse(y)
    np.testing.assert_allclose(np.asarray(sat(jnp.asarray(s))), y, rtol=1e-9, atol=1e-12)
    # the generic bisection of the base class agrees with the closed form
    np.testing.assert_allclose(AbstractSaturation.inverse(sat, y), s, rtol=1e-9, atol=1e-12)


@given(saturations())
def test_inverse_outside_the_range_is_nan(sat):
    M = np.asarray(sat.bound)
    out = sat.inverse(np.array([1.0, -1.0, 2.0]) * M)
    assert np.all(np.isnan(out))


@given(saturations(), st.floats(0.1, 5.0), st.floats(-20.0, 20.0))
def test_levels_are_the_same_family_scaled(sat, lam, s):
    """``lam sigma(s / lam)`` (a nested-saturation level) equals ``sigma.scaled(lam)(s)``."""
    x = jnp.full(3, s)
    np.testing.assert_allclose(lam * sat(x / lam), sat.scaled(lam)(x), rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(bound=5.0, linear=5.0), r"component 1: L = 5 >= M = 5 by 0"),
        (dict(bound=[5.0, 5.0, 4.0], linear=[3.0, 3.0, 4.5]), r"component 3: L = 4.5 >= M = 4 by 0.5"),
        (dict(bound=5.0, linear=0.0), r"linear L must be positive definite"),
        (dict(bound=-1.0, linear=0.5), r"bound M must be positive definite"),
        (dict(bound=5.0, linear=3.0, order=1), r"order must be an integer >= 2"),
        (dict(bound=5.0, linear=3.0, order=2.5), r"order must be an integer >= 2"),
    ],
)
def test_linear_zone_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LinearZoneSaturation(**kwargs)


def test_linear_zone_per_component_bounds():
    sat = LinearZoneSaturation([1.0, 2.0, 4.0], [0.5, 1.0, 3.0])
    y = np.asarray(sat(jnp.array([0.5, 1.0, 3.0])))
    np.testing.assert_array_equal(y, [0.5, 1.0, 3.0])
    big = np.asarray(sat(jnp.full(3, 1e6)))
    np.testing.assert_allclose(big, [1.0, 2.0, 4.0], rtol=1e-6)
