"""The native scalariser's shortcuts and refusals, one rule at a time.

:mod:`test_native_semantics` runs every primitive on drawn operands; this module covers the
branches that a drawn operand does not reach:

* the algebraic identities with a literal operand (``x * 1``, ``x * -1``, ``x / 1``, ``x - 0``,
  ``x + -0.0``, ``-0.0 - x``) are exact on NaN, infinities and signed zeros, as XLA computes them;
  the two identities that are not (``x + 0.0`` and ``0.0 - x`` lose the sign of a zero) are strict
  expected failures, kept visible as the documented deviation;
* integer negation of known integers wraps, ``x ** 0`` is one, ``max``/``min`` of masks, a one-case
  ``select_n``, ``argmax`` of integers, ``bitcast_convert_type`` between floats and integers of the
  lane's width, the random bits of a key held in the carry;
* a long scan whose carry starts at constants becomes a loop only in the elements that change;
* what the engine cannot compute is refused with a :class:`NativeUnsupported` naming it: a dtype it
  has no lane for, a float of another width, a primitive without a rule, a gather at computed
  indices or out of bounds, a bitcast that changes the width, a body that reshapes its carry.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import vtolpc.engines.native as _native
from test_native_semantics import LANES, assert_same_values
from vtolpc.engines.errors import NativeUnsupported

pytestmark = pytest.mark.skipif(not _native.native_available()[0], reason="no working C++ compiler")

# NaN, infinities, signed zeros and ordinary values (no subnormals: XLA's CPU code flushes them)
SPECIALS = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 1.5, -2.25])


def _native_and_xla(body, carry, dtype=np.float64):
    """``body`` over a batched carry, once on the native engine and once under ``jax.vmap``."""
    one = jax.tree_util.tree_map(lambda a: a[0], carry)
    return _native.NativeLoop(body, one, dtype)(carry, 1), jax.vmap(body)(carry)


def _exact_identities(c):
    (x,) = c
    a = x[0]
    return (jnp.stack([a * 1.0, 1.0 * a, a * -1.0, -1.0 * a, a / 1.0, a - 0.0, a + -0.0, -0.0 + a, -0.0 - a, a]),)


@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["float64", "float32"])
def test_identities_with_a_literal_operand_are_exact_on_special_values(dtype):
    """Each shortcut gives XLA's value, sign of zero and NaN pattern included, where it replaces
    an operation by its operand or its negation."""
    x = np.zeros((SPECIALS.size, 10), dtype)
    x[:, 0] = SPECIALS
    (got,), (want,) = _native_and_xla(_exact_identities, (x,), dtype)
    assert_same_values(got, want, 0)
    # the closed forms, independent of both engines: a, a, -a, -a, a, a, a, a, -a
    a = SPECIALS.astype(dtype)
    expected = np.stack([a, a, -a, -a, a, a, a, a, -a, a], axis=1)
    assert_same_values(np.asarray(want), expected, 0)


def _products_with_other_constants(c):
    (x,) = c
    a = x[0]
    return (jnp.stack([a * -2.0, -2.0 * a, a * 2.0, 0.5 * a, a / -1.0, a]),)


def test_products_with_constants_other_than_the_identities_are_computed():
    """Only 0, 1 and -1 take a shortcut: a product with -2, 2 or 0.5 and a division by -1 give
    XLA's values (a shortcut taken for another constant would drop its factor)."""
    x = np.zeros((SPECIALS.size, 6))
    x[:, 0] = SPECIALS
    (got,), (want,) = _native_and_xla(_products_with_other_constants, (x,))
    assert_same_values(got, want, 0)
    a = SPECIALS
    assert_same_values(np.asarray(want), np.stack([-2 * a, -2 * a, 2 * a, 0.5 * a, -a, a], axis=1), 0)


@pytest.mark.xfail(
    strict=True,
    reason="the scalariser folds x + 0.0 to x and 0.0 - x to -x (literal positive zeros, the "
    "structural zeros of the derivatives), which give -0.0 where IEEE arithmetic and XLA give +0.0 "
    "(see docs/how-to/native-engine.md)",
)
def test_adding_a_literal_positive_zero_gives_a_positive_zero():
    def body(c):
        (x,) = c
        return (jnp.stack([x[0] + 0.0, 0.0 - x[1]]),)

    x = np.array([[-0.0, 0.0]] * LANES)
    (got,), (want,) = _native_and_xla(body, (x,))
    assert_same_values(got, want, 0)


def _integer_shortcuts(c):
    (x,) = c
    k = jnp.round(x[0] * 10.0).astype(jnp.int32)
    known = [jax.lax.neg(jnp.int32(v)) for v in (5, -7, -(2**31), 2**31 - 1)]
    return (
        jnp.concatenate(
            [
                jnp.stack(known).astype(x.dtype),
                jnp.stack([jax.lax.integer_pow(k, 0), jax.lax.integer_pow(k, 1), jax.lax.integer_pow(k, 3)]).astype(
                    x.dtype
                ),
                jnp.stack([jnp.argmax(jnp.stack([k, -k, k * k, jnp.int32(3)]))]).astype(x.dtype),
            ]
        ),
    )


def test_integer_shortcuts_follow_xla():
    """Negation of known int32 values (``-INT_MIN`` wraps to ``INT_MIN``), powers 0, 1 and 3 of a
    variable integer, and ``argmax`` over integers (the first of equal maxima)."""
    x = np.zeros((LANES, 8))
    x[:, 0] = np.linspace(-1.0, 1.0, LANES)
    (got,), (want,) = _native_and_xla(_integer_shortcuts, (x,))
    np.testing.assert_array_equal(got, want)
    assert np.asarray(want)[0, :4].tolist() == [-5.0, 7.0, -(2.0**31), -(2.0**31) + 1]
    assert np.all(np.asarray(want)[:, 4] == 1.0)


def _masks(c):
    (x,) = c
    a, b = x[0] > 0.0, x[1] > 0.0
    one_case = jax.lax.select_n(a, x[2])
    return (jnp.stack([jnp.maximum(a, b), jnp.minimum(a, b), a]).astype(x.dtype) + one_case,)


def test_max_and_min_of_masks_are_or_and_and():
    """``max``/``min`` of booleans are their ``or``/``and``; a ``select_n`` of one case is it."""
    a = np.array([1.0, 1.0, -1.0, -1.0, 0.0])
    b = np.array([1.0, -1.0, 1.0, -1.0, 0.0])
    x = np.stack([a, b, np.arange(5.0)], axis=1)
    (got,), (want,) = _native_and_xla(_masks, (x,))
    np.testing.assert_array_equal(got, want)
    expected = np.stack([(a > 0) | (b > 0), (a > 0) & (b > 0), a > 0], axis=1) + np.arange(5.0)[:, None]
    np.testing.assert_array_equal(want, expected)


def _bitcasts(c):
    x, k, _ = c
    bits = jax.lax.bitcast_convert_type(x, jnp.int64)
    back = jax.lax.bitcast_convert_type(bits ^ jnp.int64(1), jnp.float64)  # the next float away from 0 or toward
    unsigned = jax.lax.bitcast_convert_type(k, jnp.uint32)  # -1 is 2^32 - 1
    known = jax.lax.bitcast_convert_type(jnp.float64(1.5), jnp.int64)
    return x, k, jnp.stack([back, unsigned.astype(jnp.float64), (bits - known).astype(jnp.float64)])


def test_bitcasts_between_floats_and_integers_of_the_lane_width():
    """float64 <-> int64 in a float64 loop, int32 -> uint32, and a known float's bits, as XLA."""
    x = np.array([1.5, -0.0, np.inf, 1e-300, np.pi])
    k = np.array([-1, 0, 7, -(2**31), 2**31 - 1], np.int32)
    (_, _, got), (_, _, want) = _native_and_xla(_bitcasts, (x, k, np.zeros((5, 3))))
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.asarray(want)[:, 1], k.astype(np.uint32).astype(np.float64))
    np.testing.assert_array_equal(np.asarray(want)[:, 0], (x.view(np.int64) ^ 1).view(np.float64))


def _random_key_in_the_carry(c, twice=True):
    key, x = c
    k = jax.random.wrap_key_data(key, impl="threefry2x32")
    bits = jax.random.bits(jax.random.fold_in(k, 3), (3,), jnp.uint32).astype(x.dtype)
    if twice:  # the same hashes again: computed once
        bits = bits - 0.5 * jax.random.bits(jax.random.fold_in(k, 3), (3,), jnp.uint32).astype(x.dtype)
    return jax.random.key_data(jax.random.split(k)[0]), x + bits


def test_random_bits_of_a_key_held_in_the_carry_are_xlas():
    """``split``, ``fold_in`` and ``bits`` of a key that the loop carries (variable hash inputs:
    the kernel's Threefry helper), bit for bit, over several steps."""
    keys = np.stack([np.asarray(jax.random.key_data(jax.random.key(s))) for s in range(LANES)])
    carry = (keys, np.zeros((LANES, 3)))
    loop = _native.NativeLoop(_random_key_in_the_carry, jax.tree_util.tree_map(lambda a: a[0], carry), np.float64)
    assert "v_threefry(" in loop.source
    once = _native.NativeLoop(
        lambda c: _random_key_in_the_carry(c, twice=False), jax.tree_util.tree_map(lambda a: a[0], carry), np.float64
    )
    assert loop.source.count("v_threefry(") == once.source.count("v_threefry(")
    got = loop(carry, 3)
    want = carry
    for _ in range(3):
        want = jax.vmap(_random_key_in_the_carry)(want)
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)


def _long_scan_from_constants(c):
    (x,) = c

    def step(i, s):
        acc, follower, zero = s
        return acc + x[0], 0.5 * follower + acc, 2.0 * zero

    return (jnp.stack(jax.lax.fori_loop(0, 100, step, (0.0, 0.0, 0.0))) + x,)


def test_a_long_scan_whose_carry_starts_at_constants_loops_over_the_elements_that_change():
    """``acc`` changes in the first pass of the body, ``follower`` only once ``acc`` is a
    variable, ``zero`` never: the loop has ``acc``, ``follower`` and the counter as variables and
    gives XLA's sums."""
    x = np.zeros((LANES, 3))
    x[:, 0] = np.linspace(-1.0, 1.0, LANES)
    loop = _native.NativeLoop(_long_scan_from_constants, (x[0],), np.float64)
    assert "for (long" in loop.source
    (got,) = loop((x,), 1)
    want = jax.vmap(lambda xi: _long_scan_from_constants((xi,))[0])(x)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(want[:, 0], 101 * x[:, 0], rtol=1e-13)  # acc = 100 x, plus x
    np.testing.assert_array_equal(want[:, 2], 0.0)


def _filled_gathers(c):
    (x,) = c
    at = jnp.array([0, 20, -7, 2])
    return (
        jnp.concatenate(
            [
                x.at[at].get(mode="fill", fill_value=-1.0),
                x.at[at].get(mode="fill"),  # NaN by default
                x.at[at].get(mode="clip"),
                x.astype(jnp.int32).at[at].get(mode="fill").astype(x.dtype),  # the integer fill
            ]
        )[: x.size],
    )


def test_a_gather_out_of_bounds_takes_the_fill_value():
    """Indices out of bounds under ``mode="fill"`` give the fill value (given, or JAX's default:
    NaN for floats, the type's minimum for int32), under ``mode="clip"`` the last element; a
    negative index counts from the end, as in NumPy."""
    x = np.tile(np.arange(16.0) + 1.0, (LANES, 1))
    (got,), (want,) = _native_and_xla(_filled_gathers, (x,))
    assert_same_values(got, want, 0)
    want = np.asarray(want)[0]
    np.testing.assert_array_equal(want[:12], [1, -1, 10, 3, 1, np.nan, 10, 3, 1, 16, 10, 3])
    assert want[12:].tolist() == [1, np.iinfo(np.int32).min, 10, 3]


@pytest.mark.parametrize(("n_consts", "n_carry"), [(1, 1), (1, 2), (2, 1), (3, 2), (2, 3)])
def test_a_long_scan_reads_its_constants_and_carry_in_their_places(n_consts, n_carry):
    """A long scan (a C loop) whose body closes over ``n_consts`` loop values and carries
    ``n_carry`` values besides its counter: each is read where the scan's operands put it."""

    def body(c):
        (x,) = c
        consts = [x[j] for j in range(n_consts)]

        def step(i, s):
            total = sum((j + 1.0) * k for j, k in enumerate(consts))
            return tuple(0.5 * s[m] + (m + 1.0) * total + consts[m % n_consts] for m in range(n_carry))

        out = jax.lax.fori_loop(0, 80, step, tuple(x[3 + m] for m in range(n_carry)))
        return (x.at[3 : 3 + n_carry].set(jnp.stack(out)),)

    x = np.zeros((LANES, 6))
    x[:, :3] = np.linspace(-1.0, 1.0, 3 * LANES).reshape(LANES, 3)
    x[:, 3:] = np.linspace(0.5, 2.0, 3 * LANES).reshape(LANES, 3)
    loop = _native.NativeLoop(body, (x[0],), np.float64)
    assert "for (long" in loop.source
    (got,) = loop((x,), 1)
    np.testing.assert_allclose(got, jax.vmap(lambda xi: body((xi,))[0])(x), rtol=1e-13, atol=1e-13)


def _arg_reductions(c):
    (x,) = c
    m = x[:12].reshape(3, 4)
    picks = [jnp.argmax(m, axis=0), jnp.argmin(m, axis=1), jnp.argmax(m.astype(jnp.int32), axis=1)]
    return (x.at[:10].set(jnp.concatenate(picks).astype(x.dtype)),)


def test_argmax_and_argmin_along_either_axis_of_a_matrix():
    """The index of the first extremum along axis 0 and axis 1 of a 3 x 4 block (floats with a
    NaN, which counts as extremal, and integers), as XLA gives it."""
    rng = np.random.default_rng(3)
    x = np.round(rng.normal(size=(LANES, 12)) * 3.0)  # ties among the rounded values
    x[1, 5] = np.nan
    (got,), (want,) = _native_and_xla(_arg_reductions, (x,))
    assert_same_values(got, want, 0)
    m = x[0, :12].reshape(3, 4)
    np.testing.assert_array_equal(np.asarray(want)[0, :7], np.concatenate([m.argmax(axis=0), m.argmin(axis=1)]))


# ----------------------------------------------------------------------------- refusals
def _refused(body, carry, match, dtype=np.float64):
    with pytest.raises(NativeUnsupported, match=match):
        _native.NativeLoop(body, carry, dtype)


@pytest.mark.parametrize(
    ("body", "match"),
    [
        (lambda x: x + jax.lax.lgamma(x), "primitive lgamma"),
        (lambda x: x + jax.lax.population_count(x.astype(jnp.int32)).astype(x.dtype), "primitive population_count"),
        (lambda x: x + x.astype(jnp.float32).astype(x.dtype), "a float32 value in a float64 loop"),
        (lambda x: x + jax.lax.bitcast_convert_type(x, jnp.int32)[0].astype(x.dtype), "bitcast_convert_type"),
        (
            lambda x: x + jax.lax.bitcast_convert_type(x.astype(jnp.int32), jnp.float32).astype(x.dtype),
            "a float32 value in a float64 loop|bitcast_convert_type from int32 to float32",
        ),
        (lambda x: x + jnp.stack([x, x])[jnp.stack([x > 0, x < 0]).astype(jnp.int32)][0], "gather at indices"),
        (lambda x: jnp.stack([x, x]), "the loop body must map the carry to a carry of the same shapes"),
        (lambda x: jax.lax.while_loop(lambda s: s < 10.0, lambda s: s + 1.0, x), "primitive while"),
    ],
    ids=[
        "lgamma",
        "popcount",
        "float32",
        "narrower-bitcast",
        "float32-bitcast",
        "computed-gather",
        "reshaped",
        "while",
    ],
)
def test_what_the_engine_cannot_compute_is_refused_naming_it(body, match):
    _refused(body, jnp.zeros(()), match)


def test_an_operation_on_whole_keys_other_than_moving_them_is_refused():
    """Keys may be split, folded, sliced and reshaped; a selection between keys is refused."""

    def body(c):
        k = jax.random.wrap_key_data(c, impl="threefry2x32")
        other = jax.random.fold_in(k, 1)
        return jax.random.key_data(jax.lax.select_n(c[0] > 3, k, other))

    _refused(body, jnp.zeros(2, jnp.uint32), "select_n of PRNG keys")


def test_a_carry_of_an_unsupported_dtype_is_refused():
    """A complex carry, and a float32 leaf in a float64 loop, name the dtype."""
    _refused(lambda z: z * 2.0, jnp.zeros((), jnp.complex128), "dtype complex128 is not supported")
    _refused(
        lambda c: (c[0] + 1.0, c[1]), (jnp.zeros(()), jnp.zeros((), jnp.float32)), "a float32 carry in a float64 loop"
    )
