"""The native kernel computes every primitive as XLA computes it on the CPU, edge values included.

Property tests (hypothesis) against ``jax.vmap`` of the same body under ``jax.jit``: integers of
``int32``, ``int64`` and ``uint32`` (wrap-around, division and remainder by zero and of
``INT_MIN / -1``, shifts by negative and too-large amounts, conversions between them), floats
of ``float64`` and ``float32`` (NaN, +-inf, +-0.0, subnormals, the largest values) and their
conversion to each integer type (NaN to 0, saturation). Integer types a loop's lanes cannot
hold exactly are refused with the type named.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jax import lax

import vtolpc.engines.native as _native

pytestmark = pytest.mark.skipif(not _native.native_available()[0], reason="no working C++ compiler")

N = 24  # examples per kernel call (several SIMD vectors, and a padded one)


def _int_body(c, float_type=jnp.float64):
    a, b = c
    dt = a.dtype
    small = b % jnp.asarray(70, dt)  # shift amounts around the bit width
    logs = {
        "add": a + b,
        "sub": a - b,
        "mul": a * b,
        "neg": -a,
        "abs": jnp.abs(a),
        "sign": jnp.sign(a),
        "div": lax.div(a, b),
        "rem": lax.rem(a, b),
        "max": jnp.maximum(a, b),
        "min": jnp.minimum(a, b),
        "and": a & b,
        "or": a | b,
        "xor": a ^ b,
        "not": ~a,
        "pow3": lax.integer_pow(a, 3),
        "square": lax.square(a),
        "shl": lax.shift_left(a, b),
        "shrl": lax.shift_right_logical(a, b),
        "shra": lax.shift_right_arithmetic(a, b),
        "shl_s": lax.shift_left(a, small),
        "shrl_s": lax.shift_right_logical(a, small),
        "shra_s": lax.shift_right_arithmetic(a, small),
        "lt": a < b,
        "eq": a == b,
        "ge": a >= b,
        "to_i32": a.astype(jnp.int32),
        "to_f": a.astype(float_type),
        "to_b": a.astype(jnp.bool_),
        "const_div": lax.div(a, jnp.asarray(-3 if jnp.issubdtype(dt, jnp.signedinteger) else 3, dt)),
    }
    if float_type == jnp.float64:  # uint32 does not fit a float32 loop's lanes (refused, below)
        logs["to_u32"] = a.astype(jnp.uint32)
    return (a, b), logs


def _float_body(c):
    x, y = c
    mod = jnp.clip(x, -40.0, 40.0)  # transcendental arguments in a range both libraries agree on
    unit = jnp.clip(x, -1.0, 1.0)
    logs = {
        "exact": {
            "add": x + y,
            "sub": x - y,
            "mul": x * y,
            "div": x / y,
            "neg": -x,
            "abs": jnp.abs(x),
            "sign": jnp.sign(x),
            "max": jnp.maximum(x, y),
            "min": jnp.minimum(x, y),
            "floor": jnp.floor(x),
            "ceil": jnp.ceil(x),
            "round": jnp.round(x),
            "round_away": lax.round(x),
            "rem": lax.rem(x, y),
            "sqrt": jnp.sqrt(x),
            "clamp": jnp.clip(x, -1.0, 2.0),
            "select": jnp.where(x > y, x, y),
            "square": x * x,
        },
        "masks": {"isfinite": jnp.isfinite(x), "lt": x < y, "eq": x == y, "ne": x != y, "to_b": x.astype(jnp.bool_)},
        "ints": {"i32": x.astype(jnp.int32)},
        "approx": {
            "exp": jnp.exp(mod),
            "log": jnp.log(x),
            "tanh": jnp.tanh(x),
            "sin": jnp.sin(mod),
            "cos": jnp.cos(mod),
            "atan2": jnp.arctan2(x, y),
            "pow": jnp.power(jnp.abs(x), jnp.clip(y, -4, 4)),
            "log1p": jnp.log1p(jnp.abs(x)),
            "expm1": jnp.expm1(mod),
            "logistic": jax.nn.sigmoid(mod),
            "tan": jnp.tan(unit),
            "asin": jnp.arcsin(unit),
            "acos": jnp.arccos(unit),
            "atan": jnp.arctan(x),
            "sinh": jnp.sinh(mod),
            "cosh": jnp.cosh(mod),
            "asinh": jnp.arcsinh(mod),
            "acosh": jnp.arccosh(2.0 + jnp.abs(mod)),
            "atanh": jnp.arctanh(0.99 * unit),
            "exp2": jnp.exp2(mod),
            "cbrt": jnp.cbrt(x),
            "erf": jax.scipy.special.erf(mod),
            "rsqrt": lax.rsqrt(x),
            "pow_int": lax.integer_pow(mod, -2),
            "pow5": lax.integer_pow(mod, 5),
        },
    }
    if x.dtype == jnp.float64:  # int64 and uint32 do not fit a float32 loop's lanes (refused, below)
        logs["ints"].update(u32=x.astype(jnp.uint32), i64=x.astype(jnp.int64))
    return (x, y), logs


_KERNELS: dict = {}


def _run(body, carry, float_dtype):
    key = (body.__name__, carry[0].dtype.name, np.dtype(float_dtype).name)
    if key not in _KERNELS:
        one = tuple(x[0] for x in carry)
        _KERNELS[key] = (_native.NativeLoop(body, one, float_dtype, logged=True), jax.jit(jax.vmap(body)))
    loop, ref = _KERNELS[key]
    (_, got), (_, want) = loop(carry, 1), ref(carry)
    return jax.tree_util.tree_map(lambda g: g[:, 0], got), want


def _flushed(a):
    """Subnormals as zero: XLA's CPU code and the kernel both run with denormals flushed."""
    a = np.asarray(a)
    if np.issubdtype(a.dtype, np.floating):
        return np.where(np.abs(a) < np.finfo(a.dtype).tiny, 0, a)
    return a


def _ints(dtype):
    info = np.iinfo(dtype)
    edges = [0, 1, -1, 2, 31, 32, 33, 63, 64, info.min, info.max, info.min + 1, info.max - 1]
    edges = [e for e in edges if info.min <= e <= info.max]
    one = st.one_of(st.sampled_from(edges), st.integers(int(info.min), int(info.max)))
    return st.lists(one, min_size=N, max_size=N).map(lambda v: np.array(v, dtype))


def _floats(dtype):
    fi = np.finfo(dtype)
    edges = [
        np.nan,
        np.inf,
        -np.inf,
        0.0,
        -0.0,
        1.0,
        -1.0,
        0.5,
        -2.5,
        float(fi.tiny) / 4,
        -float(fi.tiny) / 4,
        float(fi.max),
        -float(fi.max),
        2.0**31,
        -(2.0**31),
        2.0**32,
        2.0**63,
        -(2.0**63),
        3e9,
        -0.7,
    ]
    width = 32 if dtype == np.float32 else 64
    one = st.one_of(st.sampled_from(edges), st.floats(allow_nan=True, allow_infinity=True, width=width))
    return st.lists(one, min_size=N, max_size=N).map(lambda v: np.array(v, dtype))


# ----------------------------------------------------------------------------- integers
@pytest.mark.parametrize(
    "dtype, float_dtype",
    [
        (np.int32, np.float64),
        (np.int64, np.float64),
        (np.uint32, np.float64),
        (np.int32, np.float32),
    ],
)
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_integer_primitives_follow_xla(dtype, float_dtype, data):
    a, b = data.draw(_ints(dtype)), data.draw(_ints(dtype))
    got, want = _run(_int_body_f32 if float_dtype == np.float32 else _int_body, (a, b), float_dtype)
    for name in want:
        np.testing.assert_array_equal(got[name], np.asarray(want[name]), err_msg=f"{name} of {np.dtype(dtype).name}")
        assert got[name].dtype == np.asarray(want[name]).dtype, name


def _int_body_f32(c):
    """:func:`_int_body` in a float32 loop."""
    return _int_body(c, jnp.float32)


def test_division_edge_cases_never_trap():
    """``INT_MIN / -1`` and division by zero: XLA's values, no SIGFPE (the process is still alive)."""
    for dtype in (np.int32, np.int64):
        info = np.iinfo(dtype)
        a = np.array([info.min, 7, -7, 0] * 6, dtype)
        b = np.array([-1, 0, 0, 0] * 6, dtype)
        got, want = _run(_int_body, (a, b), np.float64)
        np.testing.assert_array_equal(got["div"][:4], [info.min, -1, -1, -1])
        np.testing.assert_array_equal(got["rem"][:4], [0, 7, -7, 0])
        np.testing.assert_array_equal(got["div"], want["div"])


# ----------------------------------------------------------------------------- floats
@pytest.mark.parametrize("dtype, rtol", [(np.float64, 1e-12), (np.float32, 2e-5)])
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_float_primitives_follow_xla(dtype, rtol, data):
    x, y = data.draw(_floats(dtype)), data.draw(_floats(dtype))
    got, want = _run(_float_body, (x, y), dtype)
    for group in ("exact", "masks", "ints"):
        for name, w in want[group].items():
            g, w = got[group][name], np.asarray(w)
            assert g.dtype == w.dtype, name
            np.testing.assert_array_equal(_flushed(g), _flushed(w), err_msg=f"{name} of {np.dtype(dtype).name}")
    for name in ("max", "min", "neg", "abs", "sign", "floor", "ceil"):  # signed zeros
        g, w = _flushed(got["exact"][name]), _flushed(want["exact"][name])
        zero = (g == 0) & (w == 0)
        np.testing.assert_array_equal(np.signbit(g[zero]), np.signbit(w[zero]), err_msg=f"sign of zero: {name}")
    # XLA's own transcendental code flushes a subnormal argument in some functions (log, pow) and
    # not in others (atan2); the kernel always flushes (denormals-are-zero): those lanes are skipped
    normal = (_flushed(x) == x) | np.isnan(x)
    normal &= (_flushed(y) == y) | np.isnan(y)
    for name, w in want["approx"].items():
        np.testing.assert_allclose(
            _flushed(got["approx"][name])[normal],
            _flushed(w)[normal],
            rtol=rtol,
            atol=rtol,
            equal_nan=True,
            err_msg=name,
        )


def test_float_to_integer_saturates_as_xla():
    x = np.array([np.nan, np.inf, -np.inf, 1e300, -1e300, 2.0**31, -(2.0**31), 2.0**32, 2.0**63, -0.7, 2.9, -2.9] * 2)
    got, _ = _run(_float_body, (x, x), np.float64)
    np.testing.assert_array_equal(
        got["ints"]["i32"][:12],
        [0, 2**31 - 1, -(2**31), 2**31 - 1, -(2**31), 2**31 - 1, -(2**31), 2**31 - 1, 2**31 - 1, 0, 2, -2],
    )
    np.testing.assert_array_equal(
        got["ints"]["u32"][:12], [0, 2**32 - 1, 0, 2**32 - 1, 0, 2**31, 0, 2**32 - 1, 2**32 - 1, 0, 2, 0]
    )
    i64 = np.iinfo(np.int64)
    np.testing.assert_array_equal(got["ints"]["i64"][:5], [0, i64.max, i64.min, i64.max, i64.min])


# ----------------------------------------------------------------------------- refusals
def test_integers_the_lanes_cannot_hold_are_refused():
    carry = (np.zeros((), np.int64), np.ones((), np.int64))
    with pytest.raises(_native.NativeUnsupported, match="int64"):
        _native.NativeLoop(lambda c: (c[0] + c[1], c[1]), carry, np.float32)


@pytest.mark.parametrize("dtype, float_dtype", [(np.uint32, np.float32), (np.uint64, np.float64)])
def test_lane_wide_unsigned_integers_are_bit_patterns(dtype, float_dtype):
    """An unsigned type as wide as the lanes is held as its bits: wrap-around arithmetic, bitwise
    operations and logical shifts are exact; what reads its order or value (a comparison, a
    division, a float conversion) is refused, naming the primitive and the type."""
    bits = np.iinfo(dtype).bits
    a = np.array([0, 1, 2**bits - 1, 2 ** (bits - 1), 12345, 2 ** (bits - 1) + 7] * 2, dtype)
    b = np.array([3, 2**bits - 1, 1, 5, bits - 1, 2 ** (bits - 1)] * 2, dtype)

    def body(c):
        x, y = c
        s = lax.shift_right_logical(y, dtype(bits - 5))  # shift amounts 0 .. 31
        logs = {"add": x + y, "mul": x * y, "xor": x ^ y, "or": x | y, "shl": lax.shift_left(x, s)}
        logs.update(shr=lax.shift_right_logical(x, s), eq=x == y, narrow=x.astype(jnp.uint8))
        return (x, y), logs

    loop = _native.NativeLoop(body, (a[0], b[0]), float_dtype, logged=True)
    (_, got), (_, want) = loop((a, b), 1), jax.jit(jax.vmap(body))((a, b))
    for k in want:
        assert got[k].dtype == want[k].dtype, k
        np.testing.assert_array_equal(got[k][:, 0], want[k], err_msg=k)
    for name, op in (
        ("lt", lambda x, y: x < y),
        ("div", lax.div),
        ("convert_element_type", lambda x, y: x.astype(float_dtype)),
    ):
        with pytest.raises(_native.NativeUnsupported, match=f"{name} of {np.dtype(dtype).name}"):
            _native.NativeLoop(lambda c, op=op: (c, op(*c)), (a[0], b[0]), float_dtype, logged=True)
