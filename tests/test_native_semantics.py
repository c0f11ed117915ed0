"""Every primitive the native scalariser handles computes what XLA computes, special values included.

The scalariser (:mod:`vtolpc.engines.scalarise`) turns each primitive of a traced loop body into C++;
its rule table is the dictionaries ``_UNARY_F`` and ``_BINARY`` plus the primitive names its
``_Scalarizer.eqn`` and ``_Scalarizer.unary`` dispatch on (read here from the source, so a rule
added later is a rule this module must exercise). Four loop bodies -- floating-point, integer,
boolean and structural -- use every one of them; hypothesis draws their inputs with NaN, +-inf,
+-0.0 and subnormals among ordinary values, and each body runs once through a
:class:`NativeLoop` and once through ``jax.vmap`` of the same function, in float64 and float32.
Results must agree: NaN where XLA gives NaN, the same infinities, the same sign of a zero,
finite values to the dtype's rounding.
"""

from __future__ import annotations

import ast
import inspect

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vtolpc.engines.native as _native
import vtolpc.engines.scalarise as _scalarise
from vtolpc.engines.errors import NativeUnsupported

pytestmark = pytest.mark.skipif(not _native.native_available()[0], reason="no working C++ compiler")

LANES = 5  # not a whole SIMD vector in either precision: the padding lanes are exercised too
WIDTH = 4  # elements per drawn vector

# Names the table accepts for other JAX versions or spellings; this JAX never emits them.
_ALIASES = {
    "core_call",
    "closed_call",
    "copy_p",
    "custom_vjp_call_jaxpr",
    "custom_lin",
    "checkpoint",
    "scatter_add",
    "remat",
    "pjit",
    "expand_dims",
}  # remat: this JAX names jax.checkpoint "remat2", which the table lacks


# ----------------------------------------------------------------------------- the rule table
def _names_in(node, tables) -> set[str]:
    """String constants (or the keys of a named table) that ``name`` is compared with in ``node``."""
    found = set()
    for cmp in ast.walk(node):
        if not (isinstance(cmp, ast.Compare) and isinstance(cmp.left, ast.Name) and cmp.left.id == "name"):
            continue
        for op, right in zip(cmp.ops, cmp.comparators):
            if isinstance(op, ast.Eq) and isinstance(right, ast.Constant):
                found.add(right.value)
            elif isinstance(op, ast.In) and isinstance(right, (ast.Tuple, ast.Set, ast.List)):
                found |= {e.value for e in right.elts if isinstance(e, ast.Constant)}
            elif isinstance(op, ast.In) and isinstance(right, ast.Name) and right.id in tables:
                found |= set(tables[right.id])
    return found


def handled_primitives() -> set[str]:
    """The primitive names the scalariser has a rule for."""
    tree = ast.parse(inspect.getsource(_scalarise._Scalarizer))
    tables = {"_UNARY_F": _scalarise._UNARY_F, "_BINARY": _scalarise._BINARY}
    methods = {f.name: f for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)}
    return _names_in(methods["eqn"], tables) | _names_in(methods["unary"], tables)


def used_primitives(fn, *args) -> set[str]:
    """The primitive names in the jaxpr of ``fn(*args)``, sub-jaxprs (jit, cond, scan, custom rules) included."""
    seen = set()

    def walk(jaxpr):
        for eqn in jaxpr.eqns:
            seen.add(eqn.primitive.name)
            for v in eqn.params.values():
                for sub in v if isinstance(v, (tuple, list)) else (v,):
                    if hasattr(sub, "eqns"):
                        walk(sub)
                    elif hasattr(sub, "jaxpr") and hasattr(sub.jaxpr, "eqns"):
                        walk(sub.jaxpr)

    walk(jax.make_jaxpr(fn)(*args).jaxpr)
    return seen


# ----------------------------------------------------------------------------- the bodies
@jax.custom_vjp
def _custom_vjp_square(x):
    return x * x


_custom_vjp_square.defvjp(lambda x: (x * x, x), lambda x, g: (2.0 * x * g,))


_FLOAT_OPS = {  # name -> f(a, b); one row of _float_body's output each
    "sqrt": lambda a, b: jnp.sqrt(a),
    "rsqrt": lambda a, b: jax.lax.rsqrt(a),
    "exp": lambda a, b: jnp.exp(a),
    "log": lambda a, b: jnp.log(a),
    "tanh": lambda a, b: jnp.tanh(a),
    "sin": lambda a, b: jnp.sin(a),
    "cos": lambda a, b: jnp.cos(a),
    "tan": lambda a, b: jnp.tan(a),
    "asin": lambda a, b: jnp.arcsin(a),
    "acos": lambda a, b: jnp.arccos(a),
    "atan": lambda a, b: jnp.arctan(a),
    "sinh": lambda a, b: jnp.sinh(a),
    "cosh": lambda a, b: jnp.cosh(a),
    "asinh": lambda a, b: jnp.arcsinh(a),
    "acosh": lambda a, b: jnp.arccosh(a),
    "atanh": lambda a, b: jnp.arctanh(a),
    "log1p": lambda a, b: jnp.log1p(a),
    "expm1": lambda a, b: jnp.expm1(a),
    "exp2": lambda a, b: jnp.exp2(a),
    "cbrt": lambda a, b: jnp.cbrt(a),
    "erf": lambda a, b: jax.lax.erf(a),
    "abs": lambda a, b: jnp.abs(a),
    "floor": lambda a, b: jnp.floor(a),
    "ceil": lambda a, b: jnp.ceil(a),
    "logistic": lambda a, b: jax.nn.sigmoid(a),
    "sign": lambda a, b: jnp.sign(a),
    "neg": lambda a, b: -a,
    "square": lambda a, b: jnp.square(a),
    "is_finite": lambda a, b: jnp.isfinite(a).astype(a.dtype),
    "integer_pow3": lambda a, b: a**3,
    "integer_pow-2": lambda a, b: a**-2,
    "round_even": lambda a, b: jnp.round(a),
    "round_away": lambda a, b: jax.lax.round(a),
    "trunc": lambda a, b: jnp.trunc(a),
    "relu": lambda a, b: jax.nn.relu(a),
    "add": lambda a, b: a + b,
    "sub": lambda a, b: a - b,
    "mul": lambda a, b: a * b,
    "div": lambda a, b: a / b,
    "max": lambda a, b: jnp.maximum(a, b),
    "min": lambda a, b: jnp.minimum(a, b),
    "atan2": lambda a, b: jnp.arctan2(a, b),
    "pow": lambda a, b: jnp.power(a, b),
    "rem": lambda a, b: jnp.fmod(a, b),
    "clamp": lambda a, b: jnp.clip(a, -1.0, b),
    "eq": lambda a, b: jnp.where(a == b, a, b),
    "ne": lambda a, b: jnp.where(a != b, a, b),
    "lt": lambda a, b: jnp.where(a < b, a, b),
    "le": lambda a, b: jnp.where(a <= b, a, b),
    "gt": lambda a, b: jnp.where(a > b, a, b),
    "ge": lambda a, b: jnp.where(a >= b, a, b),
}
_FLOAT_ROWS = list(_FLOAT_OPS)

# Known differences from XLA, each reproduced by a strict xfail below and masked in the property
# tests so that they check everything else (none among the elementwise rules).
_SUBNORMAL_INPUT_DIFFERS: set[str] = set()
_ZERO_SIGN_DIFFERS: set[str] = set()


def _float_body(c):
    """Every floating-point unary and binary rule on special values: ``(a, b, out) -> (a, b, out')``."""
    a, b, _ = c
    return a, b, jnp.stack([f(a, b) for f in _FLOAT_OPS.values()])


def _int_body(c):
    """The integer rules (``d`` is never zero: XLA's integer division by zero is not C++'s)."""
    i, d, _ = c
    ops = [
        i + d,
        i - d,
        i * d,
        i // d,
        jax.lax.div(i, d),
        jax.lax.rem(i, d),
        i % d,
        jnp.maximum(i, d),
        jnp.minimum(i, d),
        i & d,
        i | d,
        i ^ d,
        ~i,
        -i,
        jnp.abs(i),
        jnp.sign(i),
        i**2,
        jnp.clip(i, -7, d),
        jnp.where(i < d, 1, 0),
        jnp.where(i <= d, 1, 0),
        jnp.where(i == d, 1, 0),
        jnp.where(i != d, 1, 0),
        jnp.where(i > d, 1, 0),
        jnp.where(i >= d, 1, 0),
        jnp.int32(3) * i - 1,
    ]
    return i, d, jnp.stack([o.astype(i.dtype) for o in ops])


def _bool_body(c):
    """Boolean rules and conversions between bool, int and float (``x`` floats with specials)."""
    p, q, x, _ = c
    ops = [p & q, p | q, p ^ q, ~p, x.astype(bool), jnp.all(p) & q, jnp.any(q) | p, jnp.isnan(x), jnp.isinf(x)]
    back = [o.astype(x.dtype) + o.astype(jnp.int32).astype(x.dtype) for o in ops]
    return p, q, x, jnp.stack(back + [x.astype(jnp.int32).astype(x.dtype) * 0 + jnp.where(jnp.isfinite(x), 1.0, 2.0)])


def _struct_body(c):
    """Shape, indexing, reduction, control-flow and call rules; ``a`` is a (WIDTH,) vector with specials."""
    a, M, k, _ = c
    S = jnp.reshape(jnp.concatenate([a, a[::-1]]), (2, WIDTH))  # concatenate, rev, reshape
    T = jnp.transpose(M) @ M + jnp.einsum("i,j->ij", a, a)  # transpose, dot_general
    lo, hi = jnp.split(a, 2)  # split
    st_ = jnp.stack([lo, hi])  # stack
    sl = jax.lax.slice(a, (1,), (3,))
    red = jnp.stack([jnp.sum(a), jnp.max(a), jnp.min(a), jnp.prod(a), jnp.sum(S[0] * S[1])])
    iota = jnp.arange(WIDTH, dtype=a.dtype)
    j = jnp.clip(k, -1, WIDTH)  # an index computed in the loop, out of range included (XLA clamps)
    dyn = jax.lax.dynamic_slice(a, (j,), (2,))
    upd = jax.lax.dynamic_update_slice(a, jnp.stack([a[0], a[0]]), (j,))
    g = a[jnp.array([3, 0, 2])]  # gather at constant indices
    sc = a.at[1].set(a[2])  # scatter (scatter-add: _scatter_add_body)
    am = jnp.stack([jnp.argmax(a), jnp.argmin(a)]).astype(a.dtype)
    br = jax.lax.cond(k > 1, lambda v: v * 2.0, lambda v: -v, a)
    sw = jax.lax.switch(jnp.clip(k, 0, 2), [lambda v: v, lambda v: v + 1.0, lambda v: v * v], a)
    loop = jax.lax.fori_loop(0, 3, lambda n, v: v * 0.5 + n, a)
    sel = jax.lax.select_n(jnp.clip(k, 0, 2).astype(jnp.int32), a, -a, a * a)
    call = jax.jit(lambda v: v + 1.0)(a) + _custom_vjp_square(a)
    grad = jax.grad(lambda v: jnp.sum(v * v + jnp.sin(v)))(a)  # add_any
    misc = (
        jax.lax.optimization_barrier(a)
        + jnp.copy(a)
        + jax.lax.reduce_precision(a, exponent_bits=np.finfo(a.dtype).nexp, mantissa_bits=np.finfo(a.dtype).nmant)
    )
    ex = jnp.expand_dims(a, 0)[0] + jnp.squeeze(a[None, :], 0)
    flat = jnp.concatenate(
        [
            S.reshape(-1),
            T.reshape(-1),
            st_.reshape(-1),
            sl,
            red,
            iota,
            dyn,
            upd,
            g,
            sc,
            am,
            br,
            sw,
            loop,
            sel,
            call,
            grad,
            misc,
            ex,
            jnp.broadcast_to(a[0], (2,)),
        ]
    )
    return a, M, k, flat


# ----------------------------------------------------------------------------- inputs
def _specials(dtype):
    fi = np.finfo(dtype)
    tiny_sub = fi.smallest_subnormal
    return [
        np.nan,
        np.inf,
        -np.inf,
        0.0,
        -0.0,
        tiny_sub,
        -tiny_sub,
        7 * tiny_sub,
        fi.tiny,
        -fi.tiny,
        1.0,
        -1.0,
        0.5,
        -0.5,
        2.5,
        -2.5,
        3.0,
    ]


def _floats(dtype):
    """Finite moderate values (so that libm and XLA's approximations agree to rounding) or a special one."""
    return st.one_of(st.sampled_from(_specials(dtype)), st.floats(-40.0, 40.0, width=np.finfo(dtype).bits))


def _array(draw, elements, shape, dtype):
    n = int(np.prod(shape))
    return np.asarray(draw(st.lists(elements, min_size=n, max_size=n)), dtype).reshape(shape)


@st.composite
def _float_carry(draw, dtype):
    e = _floats(dtype)
    a = _array(draw, e, (LANES, WIDTH), dtype)
    b = _array(draw, e, (LANES, WIDTH), dtype)
    return a, b, np.zeros((LANES,) + jax.eval_shape(_float_body, (a[0], b[0], 0))[2].shape, dtype)


@st.composite
def _int_carry(draw):
    i = _array(draw, st.integers(-1000, 1000), (LANES, WIDTH), np.int32)
    d = _array(draw, st.integers(-50, 50).filter(bool), (LANES, WIDTH), np.int32)
    return i, d, np.zeros((LANES,) + jax.eval_shape(_int_body, (i[0], d[0], 0))[2].shape, np.int32)


@st.composite
def _bool_carry(draw, dtype):
    p = _array(draw, st.booleans(), (LANES, WIDTH), bool)
    q = _array(draw, st.booleans(), (LANES, WIDTH), bool)
    x = _array(draw, _floats(dtype), (LANES, WIDTH), dtype)
    return p, q, x, np.zeros((LANES,) + jax.eval_shape(_bool_body, (p[0], q[0], x[0], 0))[3].shape, dtype)


@st.composite
def _struct_carry(draw, dtype):
    a = _array(draw, _floats(dtype), (LANES, WIDTH), dtype)
    M = _array(draw, st.floats(-3.0, 3.0, width=np.finfo(dtype).bits), (LANES, WIDTH, WIDTH), dtype)
    k = _array(draw, st.integers(-3, WIDTH + 2), (LANES,), np.int32)
    return a, M, k, np.zeros((LANES,) + jax.eval_shape(_struct_body, (a[0], M[0], k[0], 0))[3].shape, dtype)


# ----------------------------------------------------------------------------- checks
_TOL = {np.dtype(np.float64): 1e-12, np.dtype(np.float32): 3e-5}
_LOOPS: dict = {}
_REFERENCE: dict = {}


def _run_both(body, carry, dtype):
    """``body`` applied once by the native kernel and by XLA, to a batched carry."""
    key = (body.__name__, np.dtype(dtype).name)
    if key not in _LOOPS:  # one C++ build per body and precision, shared by every example
        one = jax.tree_util.tree_map(lambda x: x[0], carry)
        _LOOPS[key] = _native.NativeLoop(body, one, dtype)
        _REFERENCE[key] = jax.jit(jax.vmap(body))
    return _LOOPS[key](carry, 1), _REFERENCE[key](carry)


def assert_same_values(got, want, rtol, *, zero_sign=True):
    """Same NaNs, same infinities, same sign of zeros, finite values within ``rtol`` (relative and absolute)."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.dtype == want.dtype and got.shape == want.shape, (got.dtype, want.dtype, got.shape, want.shape)
    if not np.issubdtype(want.dtype, np.floating):
        np.testing.assert_array_equal(got, want)
        return
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg="NaN pattern")
    np.testing.assert_array_equal(np.isposinf(got), np.isposinf(want), err_msg="+inf pattern")
    np.testing.assert_array_equal(np.isneginf(got), np.isneginf(want), err_msg="-inf pattern")
    if zero_sign:
        zeros = (got == 0) & (want == 0)
        np.testing.assert_array_equal(np.signbit(got[zeros]), np.signbit(want[zeros]), err_msg="sign of zero")
    fin = np.isfinite(want)
    np.testing.assert_allclose(got[fin], want[fin], rtol=rtol, atol=rtol)


def _check(body, carry, dtype):
    got, want = _run_both(body, carry, dtype)
    rtol = _TOL[np.dtype(dtype)]
    if body is not _float_body:
        # The sign of a zero that a reduction or a dot product gives is not defined by XLA: its
        # float32 max / min reductions are vectorised without ordering -0.0 and +0.0, and a fused
        # multiply-add rounds an underflowing product to a signed zero of its own (so does the
        # kernel, compiled with contraction on, in another order).
        for g, w in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
            assert_same_values(g, w, rtol, zero_sign=body is not _struct_body)
        return
    a = carry[0]
    subnormal = (a != 0) & (np.abs(a) < np.finfo(dtype).tiny)
    g_out, w_out = np.asarray(got[2]).copy(), np.asarray(want[2]).copy()
    for row, name in enumerate(_FLOAT_ROWS):
        g, w = g_out[:, row], w_out[:, row]
        if name in _SUBNORMAL_INPUT_DIFFERS:
            g[subnormal] = w[subnormal] = 0
        try:
            assert_same_values(g, w, rtol, zero_sign=name not in _ZERO_SIGN_DIFFERS)
        except AssertionError as e:
            raise AssertionError(f"{name}: {e}") from None
    for g, w in zip(got[:2], want[:2]):
        assert_same_values(g, w, 0)


DTYPES = pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["float64", "float32"])
FEW = settings(max_examples=12, deadline=None)


@DTYPES
@FEW
@given(data=st.data())
def test_float_rules_follow_xla_on_special_values(dtype, data):
    _check(_float_body, data.draw(_float_carry(dtype)), dtype)


@DTYPES
@FEW
@given(carry=_int_carry())
def test_integer_rules_follow_xla(dtype, carry):
    _check(_int_body, carry, dtype)


@DTYPES
@FEW
@given(data=st.data())
def test_boolean_rules_and_conversions_follow_xla(dtype, data):
    _check(_bool_body, data.draw(_bool_carry(dtype)), dtype)


@DTYPES
@FEW
@given(data=st.data())
def test_structural_rules_follow_xla_on_special_values(dtype, data):
    _check(_struct_body, data.draw(_struct_carry(dtype)), dtype)


def _sign(c):
    return jnp.sign(c)


@DTYPES
def test_sign_at_zero_and_nan(dtype):
    """``sign(+-0) = +-0`` and ``sign(NaN) = NaN``, as XLA gives them, on every lane."""
    a = np.array([0.0, -0.0, np.nan, -np.nan, np.inf, -np.inf, 3.0, -np.finfo(dtype).tiny], dtype)
    got, want = _run_both(_sign, a, dtype)
    np.testing.assert_array_equal(np.signbit(np.asarray(want)[:2]), [False, True])
    assert_same_values(got, want, 0)


def test_log_of_a_subnormal_is_minus_infinity():
    tiny = np.finfo(np.float64).smallest_subnormal
    got, want = _run_both(_log, np.array([tiny, 7 * tiny, -tiny], np.float64), np.float64)
    assert_same_values(got, want, 0)


@DTYPES
def test_sign_of_a_subnormal_is_a_signed_zero(dtype):
    tiny = np.finfo(dtype).smallest_subnormal
    got, want = _run_both(_sign, np.array([tiny, -tiny, 3 * tiny], dtype), dtype)
    assert_same_values(got, want, 0)


@DTYPES
def test_max_and_min_order_signed_zeros(dtype):
    a = np.array([0.0, -0.0, 0.0, -0.0], dtype)
    b = np.array([-0.0, 0.0, 0.0, -0.0], dtype)
    got, want = _run_both(_max_min, (a, b), dtype)
    for g, w in zip(got, want):
        assert_same_values(g, w, 0)


def test_sum_of_negative_zeros_is_positive_zero():
    a = np.full((LANES, WIDTH), -0.0)
    got, want = _run_both(_sum, a, np.float64)
    assert_same_values(got, want, 0)


def _scatter_add_body(c):
    """``.at[...].add`` twice at one index: scatter-add."""
    return c.at[jnp.array([0, 0, 2])].add(c[3])


@DTYPES
@FEW
@given(data=st.data())
def test_scatter_add_follows_xla(dtype, data):
    a = _array(data.draw, _floats(dtype), (LANES, WIDTH), dtype)
    got, want = _run_both(_scatter_add_body, a, dtype)
    assert_same_values(got, want, _TOL[np.dtype(dtype)], zero_sign=False)


def _sum(c):
    return jnp.sum(c) + c * 0


def _log(c):
    return jnp.log(c)


def _max_min(c):
    a, b = c
    return jnp.maximum(a, b), jnp.minimum(a, b)


@pytest.mark.xfail(
    strict=True,
    reason="the scalariser folds x * 0 (a literal zero) to 0, but NaN * 0 and inf * 0 are NaN in XLA "
    "(the fold removes over a third of the kernel; see docs/how-to/native-engine.md)",
)
def test_multiplying_by_a_literal_zero_keeps_nan():
    def body(c):
        return c * 0.0 + 1.0

    x = np.array([np.nan, np.inf, 1.0, -np.inf], np.float64)
    got = _native.NativeLoop(body, x[0], np.float64)(x, 1)
    assert_same_values(got, jax.vmap(body)(x), 0)


def _random_body(c):
    """Normal draws: the random bits become floats by ``bitcast_convert_type`` and normals by
    ``erf_inv`` (their values against XLA's are checked in test_native_random.py); and the hash
    itself on counters (``threefry2x32`` of a run-time key, as the sensors draw)."""
    from jax.extend.random import threefry_2x32

    x, k = c
    key = jax.random.fold_in(jax.random.PRNGKey(0), k)
    draw = jax.random.normal(key, x.shape, x.dtype)
    words = threefry_2x32(jax.random.key_data(key), jnp.stack([k.astype(jnp.uint32), jnp.uint32(7)]))
    return x + draw + words.sum().astype(x.dtype) * 2.0**-33, k + 1


def test_every_handled_primitive_is_exercised():
    """The bodies above use every primitive of the rule table (the aliases of other JAX versions aside)."""
    f, i, b, s = np.float64, np.int32, bool, np.float64
    a = np.zeros(WIDTH, f)
    used = (
        used_primitives(_float_body, (a, a, 0))
        | used_primitives(_int_body, (np.zeros(WIDTH, i), np.ones(WIDTH, i), 0))
        | used_primitives(_bool_body, (np.zeros(WIDTH, b), np.zeros(WIDTH, b), a, 0))
        | used_primitives(_struct_body, (np.zeros(WIDTH, s), np.zeros((WIDTH, WIDTH), s), np.int32(0), 0))
        | used_primitives(_scatter_add_body, a)
        | used_primitives(_random_body, (a, np.int32(0)))
    )
    table = handled_primitives()
    assert {"sign", "add", "scan", "cond", "dot_general"} <= table  # the table was read
    missing = table - _ALIASES - used
    assert not missing, f"handled but never exercised: {sorted(missing)}"


# ----------------------------------------------------------------------------- parameters
def _affine(p, c):
    (x,) = c
    return (p["gain"] @ x + p["offset"],)


def test_parameters_are_read_at_run_time_and_zero_entries_folded():
    """Float parameters are kernel arguments: other values with the same zero pattern run on the
    same kernel and give XLA's result for those values; a zero entry is a constant of the kernel."""
    rng = np.random.default_rng(7)
    gain = np.array([[1.5, 0.0, -0.5], [0.0, 2.0, 0.0], [0.25, 0.0, 1.0]])
    first = {"gain": gain, "offset": np.array([0.1, 0.0, -0.3])}
    other = {"gain": 3.0 * gain, "offset": np.array([-2.0, 0.0, 0.7])}
    x = rng.normal(size=(LANES, 3))
    loop = _native.NativeLoop(_affine, (x[0],), np.float64, params=first)
    assert loop.n_params == np.count_nonzero(gain) + 2  # the five zeros of the gain and the zero offset fold
    for params in (first, other):
        (got,) = loop((x,), 1, params=params)
        (want,) = jax.vmap(lambda xi, p=params: _affine(p, (xi,)))(x)
        np.testing.assert_allclose(got, want, rtol=1e-15, atol=1e-15)


def _on_both(body, x):
    """``body`` of a one-array carry ``(x,)`` on the native engine and under ``jax.vmap`` (XLA),
    one step, every lane a row of ``x``."""
    (got,) = _native.NativeLoop(body, (x[0],), np.float64)((x,), 1)
    (want,) = jax.vmap(lambda xi: body((xi,)))(x)
    return got, want


def _wrapped_counts(body):
    """``body`` of the carry ``(x, k)`` (``x`` from -1 to 1, ``k`` int32 zeros) on both engines:
    the two ``k`` after one step."""
    x = np.linspace(-1.0, 1.0, LANES)
    carry = (x, np.zeros(LANES, np.int32))
    loop = _native.NativeLoop(body, jax.tree_util.tree_map(lambda a: a[0], carry), np.float64)
    return loop(carry, 1)[1], jax.vmap(body)(carry)[1]


def _powers_of_constants(c):
    (x,) = c
    steps = jnp.array([1.5, -0.5, 2.25])  # a constant operand: the unrolled scan reads its entries as numbers
    x = jax.lax.scan(lambda s, u: (s + jnp.square(u) + u**3, None), x, steps)[0]
    return (x,)


def test_powers_of_float_constants_fold_as_floats():
    """``square`` and ``integer_pow`` of a float the scalariser knows (not a symbol) are folded in
    floating point, not as integers."""
    x = np.linspace(-1.0, 1.0, LANES)
    got, want = _on_both(_powers_of_constants, x)
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=1e-15)


def _narrowed_max(c):
    x, k = c
    i = (x > 0).astype(jnp.int32)  # known range [0, 1]
    m = jnp.maximum(i, i + 200)  # known range [200, 201]: outside int8, so the conversion must wrap
    return x, k + m.astype(jnp.int8).astype(jnp.int32)


def test_the_known_range_of_a_maximum_is_that_of_the_larger_operand():
    got, want = _wrapped_counts(_narrowed_max)
    np.testing.assert_array_equal(got, want)
    assert set(np.asarray(want).tolist()) == {-56, -55}  # 200 and 201 wrapped to int8


def _narrowed_min(c):
    x, k = c
    i = (x > 0).astype(jnp.int32)  # known range [0, 1]
    m = jnp.minimum(i - 300, i)  # known range [-300, -299]: below int8, so the conversion must wrap
    return x, k + m.astype(jnp.int8).astype(jnp.int32)


def test_the_known_range_of_a_minimum_is_that_of_the_smaller_operand():
    got, want = _wrapped_counts(_narrowed_min)
    np.testing.assert_array_equal(got, want)
    assert set(np.asarray(want).tolist()) == {-44, -43}  # -300 and -299 wrapped to int8


def _narrowed_max_of_overlapping(c):
    x, k = c
    i = (x > 0).astype(jnp.int32)  # known range [0, 1]
    m = jnp.maximum(i - 300, 500 * i - 400)  # operands [-300, -299] and [-400, 100]: [-300, 100]
    return x, k + m.astype(jnp.int8).astype(jnp.int32)


def test_the_known_range_of_a_maximum_has_the_larger_lower_end():
    """The lower end of ``max(a, b)``'s range is the larger of the two lower ends (here -300, so
    the int8 conversion must wrap it to -44); taking an upper end for it claimed [100, 100]."""
    got, want = _wrapped_counts(_narrowed_max_of_overlapping)
    np.testing.assert_array_equal(got, want)
    assert set(np.asarray(want).tolist()) == {-44, 100}


def _integer_power_overflows(c):
    x, k = c
    i = 10 + (x > 0).astype(jnp.int8)  # 10 or 11 as int8
    return x, k + (i**3).astype(jnp.int32)  # 1000 and 1331 wrap in int8


def test_an_integer_power_wraps_at_every_product():
    got, want = _wrapped_counts(_integer_power_overflows)
    np.testing.assert_array_equal(got, want)
    assert set(np.asarray(want).tolist()) == {-24, 51}  # 1000 - 1024 and 1331 - 1280


_FOLDED = {  # every unary rule the scalariser evaluates itself when the operand is a known constant
    name: _FLOAT_OPS[name] for name in sorted(set(_FLOAT_OPS) & set(_scalarise._NUMPY_UNARY))
}


def _folded_constants(c):
    (x,) = c
    consts = jnp.array([0.3, 0.55, 0.8])  # a constant in every rule's domain (acosh: 1 + it)
    return (x + jnp.stack([f(1.0 + consts if n == "acosh" else consts, None) for n, f in _FOLDED.items()]),)


def test_constant_operands_fold_to_xla_values():
    x = np.zeros((LANES, len(_FOLDED), 3))
    got, want = _on_both(_folded_constants, x)
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=1e-15)


def _reversed_scan(c):
    (x,) = c
    steps = jnp.stack([x, 2.0 * x, 3.0 * x])
    total, partial = jax.lax.scan(lambda s, u: (s + u, s * u), x, steps, reverse=True)
    return (total + partial[0] - 2.0 * partial[2],)  # the outputs in the inputs' order, not the visit order


def test_a_reversed_scan_keeps_its_outputs_in_input_order():
    x = np.linspace(-1.0, 1.0, LANES)
    got, want = _on_both(_reversed_scan, x)
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=1e-15)


def _constant_sums(c):
    (x,) = c
    total = jnp.sum(jnp.array([1.5, -0.5, 2.0]))  # every term known: the scalariser folds the sum
    zeros = jnp.sum(jnp.array([-0.0, -0.0]))  # XLA's sum starts from +0.0: +0.0, so 1/zeros is +inf
    return (x + jnp.stack([total, 1.0 / zeros]),)


def test_a_sum_of_constants_folds_to_the_xla_value():
    x = np.zeros((LANES, 2))
    got, want = _on_both(_constant_sums, x)
    np.testing.assert_array_equal(got, want)
    assert want[0].tolist() == [3.0, np.inf]


def test_folding_special_constants_warns_of_nothing():
    """``1/0``, ``log 0`` and ``sqrt(-1)`` of known constants fold to XLA's inf, -inf and NaN
    without NumPy's floating-point warnings (the library announces nothing it does on purpose)."""
    import warnings

    def body(c):
        (x,) = c
        return (x + jnp.stack([1.0 / jnp.float64(0.0), jnp.log(jnp.float64(0.0)), jnp.sqrt(jnp.float64(-1.0))]),)

    x = np.zeros((LANES, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loop = _native.NativeLoop(body, (x[0],), np.float64)
        (got,) = loop((x,), 1)
    (want,) = jax.vmap(lambda xi: body((xi,)))(x)
    np.testing.assert_array_equal(got, want)


def _scan_with_a_constant(c):
    (x,) = c
    gain = 2.0 * x  # a traced value closed over: the scan's constant, before its carry and inputs
    steps = jnp.stack([x, x + 1.0, x - 2.0])
    total, _ = jax.lax.scan(lambda s, u: (s + gain * u, None), x, steps)
    return (total,)


def test_a_short_scan_reads_constants_carry_and_inputs_in_their_places():
    x = np.linspace(-1.0, 1.0, LANES)
    got, want = _on_both(_scan_with_a_constant, x)
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=1e-15)


def _narrowed_product_and_difference(c):
    x, k = c
    i = (x > 0).astype(jnp.int32)  # known range [0, 1]
    prod = (i + 2) * (i + 50)  # ranges [2, 3] x [50, 51]: [100, 153], past int8 (a sum's range would fit)
    diff = i - (i - 128)  # ranges [0, 1] - [-128, -127]: [127, 129], past int8 (a product's would fit)
    return x, k + prod.astype(jnp.int8).astype(jnp.int32) + 1000 * diff.astype(jnp.int8).astype(jnp.int32)


def test_the_known_ranges_of_a_product_and_a_difference():
    got, want = _wrapped_counts(_narrowed_product_and_difference)
    np.testing.assert_array_equal(got, want)
    assert set(np.asarray(want).tolist()) == {100 - 128000, -103 - 128000}  # 100, 153 -> -103; 128 -> -128


def _integer_constant_folds(c):
    (x,) = c
    i = jnp.int32(3)
    powers = jnp.stack([jax.lax.integer_pow(i, 3), jax.lax.square(i), jax.lax.integer_pow(jnp.int32(70000), 2)])
    to_int = jnp.array([jnp.nan, 1e30, -1e30, 2.7, -2.7, jnp.inf]).astype(jnp.int32)  # NaN to 0, saturated
    narrowed = jnp.array([300, -129], jnp.int32).astype(jnp.int8).astype(jnp.int32)  # wrapped
    return (x + jnp.concatenate([powers, to_int, narrowed]).astype(x.dtype),)


def test_integer_constants_fold_to_xla_values():
    """Integer powers of known integers (70000^2 wraps in int32) and conversions of known floats
    (NaN, +-1e30, inf: XLA's 0 and saturation) and integers (to int8: wrapped) fold to XLA's
    values, not NumPy's (which gives INT_MIN for NaN)."""
    x = np.zeros((LANES, 11))
    got, want = _on_both(_integer_constant_folds, x)
    np.testing.assert_array_equal(got, want)
    assert want[0].tolist() == [27, 9, 605032704, 0, 2**31 - 1, -(2**31), 2, -2, 2**31 - 1, 44, 127]


def test_reduce_precision_to_a_narrower_type_is_refused():
    """``reduce_precision`` to fewer bits than the loop's type (to half precision here) is refused,
    naming it; to the type's own bits it is the identity."""

    def narrower(c):
        return (jax.lax.reduce_precision(c[0], exponent_bits=5, mantissa_bits=10),)

    def same(c):
        return (jax.lax.reduce_precision(c[0], exponent_bits=11, mantissa_bits=52) + 1.0,)

    with pytest.raises(NativeUnsupported, match="reduce_precision"):
        _native.NativeLoop(narrower, (np.zeros(()),), np.float64)
    x = np.linspace(-1.0, 1.0, LANES)
    got, want = _on_both(same, x)
    np.testing.assert_array_equal(got, want)


def _unsigned_count(c):
    (x,) = c
    mask = jnp.stack([x > 0.0, x > 0.5, x < -0.5])
    count = jnp.sum(mask, dtype=jnp.uint64)  # a uint64 whose known range 0..3 fits int32 lanes
    return (x + count.astype(x.dtype),)


def test_a_float32_loop_holds_an_unsigned_64_bit_count_of_a_mask():
    """A ``uint64`` is wider than a float32 loop's lanes; the count of a mask is held anyway,
    its known range (from 0, the type's own minimum, to the mask's length) fitting them."""
    x = np.linspace(-1.0, 1.0, LANES).astype(np.float32)
    (got,) = _native.NativeLoop(_unsigned_count, (x[0],), np.float32)((x,), 1)
    (want,) = jax.vmap(lambda xi: _unsigned_count((xi,)))(x)
    np.testing.assert_array_equal(got, want)


def _empty_reductions(c):
    (x,) = c
    empty = x[:0]  # a reduction over no element gives the identity of its operation
    ids = [
        jnp.sum(empty),
        jnp.prod(empty),
        jax.lax.reduce_max(empty, axes=(0,)),
        jax.lax.reduce_min(empty, axes=(0,)),
    ]
    return (x + jnp.stack(ids),)


def test_a_reduction_over_no_element_is_its_identity():
    """Sum 0, product 1, maximum -inf and minimum +inf of an empty axis, as XLA gives them."""
    x = np.zeros((LANES, 4))
    got, want = _on_both(_empty_reductions, x)
    np.testing.assert_array_equal(got, want)
    assert want[0].tolist() == [0.0, 1.0, -np.inf, np.inf]


def _rearranged(c):
    (x,) = c
    m = x.reshape(2, 3)
    return (jnp.concatenate([m.T.reshape(-1), jnp.flip(m, axis=1).reshape(-1)])[:6] * 1.0 + x,)


def test_transpose_and_reverse_move_the_elements_as_xla_does():
    """``transpose`` and ``rev`` of a 2x3 block (structural: no operation, elements renamed)."""
    x = np.arange(LANES * 6, dtype=np.float64).reshape(LANES, 6)
    got, want = _on_both(_rearranged, x)
    np.testing.assert_array_equal(got, want)


def _partial_reductions(c):
    (x,) = c
    m = x.reshape(2, 3)
    return (jnp.concatenate([jnp.sum(m, axis=1), jnp.max(m, axis=0), jnp.prod(m, axis=1)[:1]]) + x,)


def test_a_reduction_over_some_axes_keeps_the_others():
    """Sums, maxima and products along one axis of a 2x3 block (the kept axis in its order)."""
    x = np.arange(LANES * 6, dtype=np.float64).reshape(LANES, 6) - 10.0
    got, want = _on_both(_partial_reductions, x)
    np.testing.assert_array_equal(got, want)


_FLOAT_A = [1.5, -0.0, np.nan, np.inf, -3.0, 2.0, 7.0, -1.0]
_FLOAT_B = [0.0, -2.5, 1.0, np.inf, 0.5, -0.0, 2.0, 3.0]  # the last two: quotients that are not integers
_INT_A = [7, -7, 0, -(2**31), 5, -1, 9, -9]
_INT_B = [2, -3, 0, -1, 33, 31, 4, 4]  # with zero divisors, INT_MIN / -1 and shifts out of range


def _binary_constant_folds(c):
    (x,) = c
    fa, fb = jnp.array(_FLOAT_A), jnp.array(_FLOAT_B)
    ia, ib = jnp.array(_INT_A, jnp.int32), jnp.array(_INT_B, jnp.int32)
    lax = jax.lax
    floats = [lax.add, lax.sub, lax.mul, lax.div, lax.rem, lax.pow, lax.atan2, lax.max, lax.min]
    ints = [lax.add, lax.sub, lax.mul, lax.div, lax.rem, lax.max, lax.min, lax.bitwise_and, lax.bitwise_or]
    ints += [lax.bitwise_xor, lax.shift_left, lax.shift_right_logical, lax.shift_right_arithmetic]
    comparisons = [lax.eq, lax.ne, lax.lt, lax.le, lax.gt, lax.ge]
    rows = [f(fa, fb) for f in floats] + [f(ia, ib).astype(x.dtype) for f in ints]
    rows += [f(fa, fb).astype(x.dtype) for f in comparisons] + [f(ia, ib).astype(x.dtype) for f in comparisons]
    return (x + jnp.stack(rows),)


def test_binary_operations_on_constants_fold_to_xla_values():
    """Every binary primitive of floats and of int32 integers on known operands (NaN, infinities,
    signed zeros; zero divisors, INT_MIN / -1, shifts by negative and too large amounts) folds to
    XLA's value, the sign of a zero included (a NaN's sign bit is not specified by IEEE 754)."""
    x = np.zeros((LANES, 34, len(_FLOAT_A)))
    got, want = _on_both(_binary_constant_folds, x)
    number = ~np.isnan(want)
    np.testing.assert_array_equal(np.signbit(got)[number], np.signbit(want)[number])
    np.testing.assert_array_equal(got, want)


def _bits_with_constants(c):
    x, k = c
    n = (jnp.round(x * 20.0)).astype(jnp.int32)  # -20 .. 20, known only at run time
    b = x > 0.0
    ints = jnp.stack([n & 6, 6 & n, n | 9, n ^ 5, n & 0, n | 0])
    masks = jnp.stack([b & True, b | False, b & False, b | True]).astype(jnp.int32)
    return x, k + jnp.sum(ints * jnp.array([1, 3, 7, 11, 13, 17], jnp.int32)) + jnp.sum(
        masks * jnp.array([1, 2, 4, 8], jnp.int32)
    )


def test_bitwise_operations_with_a_constant_operand():
    """``and``, ``or``, ``xor`` of a run-time int32 and a constant (the identities of a boolean
    constant apply to masks only, not to integers), and of masks with ``True`` and ``False``."""
    got, want = _wrapped_counts(_bits_with_constants)
    np.testing.assert_array_equal(got, want)


_SPECIAL = [np.nan, np.inf, -np.inf, 0.0, -0.0, -2.5, 2.5, 0.5, -0.5, 1e300]


def _special_folds(c):
    (x,) = c
    consts = jnp.array(_SPECIAL)
    return (x + jnp.stack([f(consts, None) for f in _FOLDED.values()]),)


def test_constant_special_values_fold_to_xla_values():
    """Every unary rule the scalariser folds, on known NaN, infinities, signed zeros, values
    outside some rules' domains (log of a negative, acosh below 1) and halves (the rounding
    rules): XLA's NaN, infinity or signed zero exactly, and its finite values to 1e-15."""
    x = np.zeros((LANES, len(_FOLDED), len(_SPECIAL)))
    got, want = _on_both(_special_folds, x)
    special = ~np.isfinite(want) | (want == 0)
    number = ~np.isnan(want)
    bad = [
        (name, v)
        for j, name in enumerate(_FOLDED)
        for k, v in enumerate(_SPECIAL)
        if (
            special[0, j, k]
            and not (
                np.array_equal(got[0, j, k], want[0, j, k], equal_nan=True)
                and (not number[0, j, k] or np.signbit(got[0, j, k]) == np.signbit(want[0, j, k]))
            )
        )
    ]
    assert not bad, f"folds that differ from XLA: {bad}"
    np.testing.assert_allclose(got[~special], want[~special], rtol=1e-15)


_RANGES = [((100, 127), (0, 27)), ((-128, -100), (-28, 0)), ((-3, 5), (-40, 40)), ((0, 11), (0, 11))]
_RANGES += [((100, 200), (0, 150)), ((-200, -100), (-150, 0))]  # a maximum or minimum past int8


def _ranged(c):
    x, k = c
    out = k
    for j, ((la, ha), (lb, hb)) in enumerate(_RANGES):
        # run-time integers of known ranges (built from masks, whose range is 0..1): each range's
        # two ends and a point inside, over the lanes
        a = (
            la
            + (ha - la) // 3 * (x > -0.5).astype(jnp.int32)
            + (ha - la - (ha - la) // 3) * (x > 0.5).astype(jnp.int32)
        )
        b = hb - (hb - lb) // 2 * (x > 0.0).astype(jnp.int32) - (hb - lb - (hb - lb) // 2) * (x > 0.7).astype(jnp.int32)
        for m, r in enumerate([a + b, a - b, a * b, jnp.maximum(a, b), jnp.minimum(a, b)]):
            # narrowing to int8 wraps unless the known range of r fits: a range too narrow skips the wrap
            out = out + (r.astype(jnp.int8).astype(jnp.int32) + 256 * r.astype(jnp.int16).astype(jnp.int32)) * (
                7 + 3 * (5 * j + m)
            )
    return x, out


def test_narrowing_after_ranged_arithmetic_wraps_as_xla_does():
    """Sums, differences, products, maxima and minima of integers of known ranges (some past
    int8's bounds, some inside), narrowed to int8 and int16: the range analysis decides whether
    the narrowing wraps, and every lane (each range's ends and inside) must match XLA."""
    got, want = _wrapped_counts(_ranged)
    np.testing.assert_array_equal(got, want)


def _rounded_constants(c):
    (x,) = c
    halves = jnp.array([2.5, -2.5, 0.5, -0.5, 1.5, 0.3, -0.7, -0.0])
    away = jax.lax.round(halves, jax.lax.RoundingMethod.AWAY_FROM_ZERO)
    even = jax.lax.round(halves, jax.lax.RoundingMethod.TO_NEAREST_EVEN)
    return (x + jnp.stack([away, even]),)


def test_rounding_known_halves_folds_to_xla_values():
    """``round`` of known halves away from zero (2.5 to 3, -2.5 to -3) and to nearest even (2.5 to
    2), as XLA rounds them, the sign of -0.0 kept."""
    x = np.zeros((LANES, 2, 8))
    got, want = _on_both(_rounded_constants, x)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.signbit(got), np.signbit(want))
    assert want[0, 0, :2].tolist() == [3.0, -3.0] and want[0, 1, :2].tolist() == [2.0, -2.0]


def _sliced_at_known_starts(c):
    (x,) = c
    parts = [jax.lax.dynamic_slice(x, (jnp.int32(s),), (2,)) for s in (0, -3, 2, 10)]
    rolled = jax.lax.dynamic_update_slice(x, jnp.array([7.0, 8.0]), (jnp.int32(-1),))
    return (jnp.concatenate(parts + [rolled])[:6] + x + jnp.concatenate(parts + [rolled])[6:12],)


def test_a_slice_at_a_known_start_is_clamped_as_xla_clamps_it():
    """``dynamic_slice`` and ``dynamic_update_slice`` at known starts 0, -3 (clamped to 0), 2 and
    10 (clamped to the last start that fits)."""
    x = np.arange(LANES * 6, dtype=np.float64).reshape(LANES, 6)
    got, want = _on_both(_sliced_at_known_starts, x)
    np.testing.assert_array_equal(got, want)
