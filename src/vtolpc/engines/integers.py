"""XLA's integer semantics in the native kernel: wrap-around, division, shifts, float-to-integer.

The kernel holds every integer of a loop in one lane type ``TI`` (``int64_t`` in a float64
loop, ``int32_t`` in a float32 loop, :mod:`vtolpc.engines.emit`). A narrower integer type
(``int32`` or ``uint32`` in a float64 loop, ``int8`` ...) is held *normalised*: sign-extended
(signed) or zero-extended (unsigned) from its own width, and every operation that can leave
that range wraps its result back (two's complement, as XLA does). An unsigned type as wide as
the lane (``uint32`` in a float32 loop, ``uint64`` in a float64 loop: the random bits of
:mod:`vtolpc.engines.random`) is held as its bit pattern: addition, multiplication, the bitwise
operations, the shifts, equality and bitcasts are those of the unsigned type, and the operations
that read the pattern's order or value (:data:`SIGNED_ONLY`: ``lt``, ``max``, ``div``, a float
conversion, ...) are refused (:func:`check_signedness`). A type wider than the lane (``int64``
in a float32 loop) is refused with :class:`~vtolpc.engines.errors.NativeUnsupported`, unless the
scalariser knows the value's range and it fits the lane (:func:`check_held`: an ``argmax``
index, a count).

Where C++ is undefined or traps XLA (on the CPU) defines a value, and the kernel computes it:

* ``div(a, 0)`` is ``-1`` (all bits set: ``UINT_MAX`` unsigned), ``rem(a, 0)`` is ``a``;
  ``div(INT_MIN, -1)`` is ``INT_MIN`` and ``rem(INT_MIN, -1)`` is ``0`` (never a SIGFPE);
* a shift by a negative amount or by at least the bit width gives ``0`` (``shift_left``,
  ``shift_right_logical``) or the sign fill (``shift_right_arithmetic``, on the bit pattern,
  also of an unsigned type);
* float-to-integer conversion truncates, maps NaN to ``0`` and saturates ``+-inf`` and every
  out-of-range value to the type's bounds.

:func:`fold` and :func:`fold_from_float` are the same rules on constants (Python integers),
for the scalariser's constant folding.
"""

from __future__ import annotations

import math

import numpy as np

from vtolpc.engines.errors import NativeUnsupported

__all__ = [
    "INT_BINARY",
    "SHIFTS",
    "SIGNED_ONLY",
    "bit_pattern",
    "bounds",
    "check_signedness",
    "check_held",
    "check_int",
    "with_bounds",
    "fold",
    "fold_from_float",
    "from_float",
    "int_literal",
    "lowered",
    "wrap",
]

SHIFTS = ("shift_left", "shift_right_logical", "shift_right_arithmetic")
INT_BINARY = ("div", "rem", *SHIFTS)  # the integer operations with XLA-defined edge cases
SIGNED_ONLY = (  # the operations whose result depends on more than an integer's bit pattern
    *("lt", "le", "gt", "ge", "max", "min", "clamp", "div", "rem", "sign", "abs"),
    *("argmax", "argmin", "reduce_max", "reduce_min", "convert_element_type"),
)


def _fits(dtype, lane_bits: int) -> bool:
    return np.iinfo(dtype).bits <= lane_bits


def bit_pattern(dtype, lane_bits: int) -> bool:
    """Whether ``dtype`` is an unsigned type as wide as the lanes (held as its bit pattern)."""
    dtype = np.dtype(dtype)
    return np.issubdtype(dtype, np.unsignedinteger) and dtype.itemsize * 8 == lane_bits


def check_signedness(name: str, in_dtype, out_dtype, lane_bits: int) -> None:
    """``NativeUnsupported`` if the primitive ``name`` of :data:`SIGNED_ONLY` reads or makes an
    unsigned integer held as its bit pattern (a conversion between integer types is exact)."""
    dts = [np.dtype(d) for d in (in_dtype, out_dtype)]
    held = [d for d in dts if np.issubdtype(d, np.integer) and bit_pattern(d, lane_bits)]
    if not held or (name == "convert_element_type" and not any(np.issubdtype(d, np.floating) for d in dts)):
        return
    loop = "float32" if lane_bits == 32 else "float64"
    raise NativeUnsupported(
        f"{name} of {held[0].name} in a {loop} loop (its int{lane_bits} lanes hold the bits of a "
        f"{held[0].name}, not its order); use a narrower unsigned type"
    )


def _refuse(dtype, lane_bits: int):
    loop = "float32" if lane_bits == 32 else "float64"
    return NativeUnsupported(
        f"{np.dtype(dtype).name} integers in a {loop} loop (its integer lanes are int{lane_bits}); "
        f"use a narrower integer type or the float64 loop"
    )


def check_int(dtype, lane_bits: int) -> None:
    """``NativeUnsupported`` unless integers of ``dtype`` are held exactly by ``lane_bits``-bit lanes."""
    if not _fits(dtype, lane_bits):
        raise _refuse(dtype, lane_bits)


def bounds(p, x):
    """The known range ``(lo, hi)`` of the integer element ``x`` (a constant or a name), or ``None``."""
    return p.bounds.get(x) if isinstance(x, str) else (int(x), int(x))


def with_bounds(p, x, rng):
    """``x``, with its range ``rng`` recorded (when known and ``x`` is a name)."""
    if rng is not None and isinstance(x, str):
        p.bounds[x] = (int(rng[0]), int(rng[1]))
    return x


def check_held(p, dtype, elements) -> None:
    """``NativeUnsupported`` unless every element of ``dtype`` is held exactly by the lanes: always
    for a type that fits them; for a wider one (``int64`` in a float32 loop: the indices of
    ``argmax``, counts of a mask) only elements whose known range fits the lanes."""
    if _fits(dtype, p.int_bits):
        return
    lo, hi = -(1 << (p.int_bits - 1)), (1 << (p.int_bits - 1)) - 1
    for e in elements:
        if isinstance(e, str):
            rng = bounds(p, e)
            if rng is None or rng[0] < lo or rng[1] > hi:
                raise _refuse(dtype, p.int_bits)


def _narrow(dtype, lane_bits: int) -> bool:
    return np.iinfo(dtype).bits < lane_bits


def wrap(p, x: str, dtype) -> str:
    """``x`` (a lane expression or name) wrapped to the range of ``dtype`` (a new variable),
    or ``x`` itself when ``dtype`` fills the lane."""
    info = np.iinfo(dtype)
    lane = p.int_bits
    if info.bits >= lane:
        return x
    if info.min == 0:
        return p.new(f"({x} & vi({(1 << info.bits) - 1}))", "i")
    k = lane - info.bits
    return p.new(f"(({x} << vi({k})) >> vi({k}))", "i")


def _signed_pattern(p, x: str, dtype) -> str:
    """The bit pattern of ``x`` read as a signed integer of the width of ``dtype``."""
    info = np.iinfo(dtype)
    return x if info.min < 0 else wrap(p, x, np.dtype(f"int{info.bits}"))


def lowered(p, name: str, a: str, b: str, dtype) -> str:
    """``div``, ``rem`` or a shift of the integer lanes ``a`` and ``b`` (references) of ``dtype``."""
    info = np.iinfo(dtype)
    lane = p.int_bits
    if name in ("div", "rem"):
        zero = p.new(f"({b} == vi(0))", "b")
        bad = zero
        if info.bits == lane and info.min < 0:  # INT_MIN / -1 overflows the lane
            ovf = p.new(f"(({a} == vi({_lit_min(lane)})) & ({b} == vi(-1)))", "b")
            bad = p.new(f"({zero} | {ovf})", "b")
        safe = p.new(f"({bad} ? vi(1) : {b})", "i")
        if name == "rem":
            return p.new(f"({zero} ? {a} : ({a} % {safe}))", "i")
        q = wrap(p, p.new(f"({a} / {safe})", "i"), dtype)
        all_ones = -1 if info.min < 0 else (1 << info.bits) - 1
        return p.new(f"({zero} ? vi({all_ones}) : {q})", "i")
    ok = p.new(f"(({b} >= vi(0)) & ({b} < vi({info.bits})))", "b")
    s = p.new(f"({ok} ? {b} : vi(0))", "i")
    if name == "shift_left":
        r = wrap(p, p.new(f"({a} << {s})", "i"), dtype)
        return p.new(f"({ok} ? {r} : vi(0))", "i")
    if name == "shift_right_logical":
        if info.bits < lane:
            r = p.new(f"(({a} & vi({(1 << info.bits) - 1})) >> {s})", "i")
        else:
            r = p.new(f"((I)((U){a} >> (U){s}))", "i")
        r = wrap(p, r, dtype)
        return p.new(f"({ok} ? {r} : vi(0))", "i")
    x = _signed_pattern(p, a, dtype)
    r = wrap(p, p.new(f"({x} >> {s})", "i"), dtype)
    fill = wrap(p, p.new(f"({x} < vi(0) ? vi(-1) : vi(0))", "i"), dtype)
    return p.new(f"({ok} ? {r} : {fill})", "i")


def _lit_min(bits: int) -> str:
    return f"(TI)(-{(1 << (bits - 1)) - 1} - 1)"


def from_float(p, x: str, dtype) -> str:
    """The float lanes ``x`` converted to integers of ``dtype`` as XLA converts them."""
    info = np.iinfo(dtype)
    hi1 = float(2 ** (info.bits - (1 if info.min < 0 else 0)))  # a power of two: exact in float and double
    lo = float(info.min)
    over = p.new(f"({x} >= vf({hi1!r}))", "b")
    under = p.new(f"({x} <= vf({lo!r}))", "b")
    inside = p.new(f"(({over} | {under} | ({x} != {x})) ? vf(0) : {x})", "f")
    r = p.new(f"__builtin_convertvector({inside}, I)", "i")
    return p.new(
        f"({over} ? vi({int_literal(info.max, p.int_bits)}) : ({under} ? vi({int_literal(info.min, p.int_bits)}) : {r}))",
        "i",
    )


def int_literal(v: int, lane: int) -> str:
    """The C++ text of the integer ``v`` in ``lane``-bit lanes (the lane minimum has no literal; an
    unsigned value above the lane's maximum is written as its bit pattern)."""
    if v >= 1 << (lane - 1):
        v -= 1 << lane
    return _lit_min(lane) if v == -(1 << (lane - 1)) else str(v)


# ---------------------------------------------------------------------------------------------
# The same rules on constants
# ---------------------------------------------------------------------------------------------
def _wrap_int(v: int, dtype) -> int:
    info = np.iinfo(dtype)
    v &= (1 << info.bits) - 1
    return v - (1 << info.bits) if info.min < 0 and v > info.max else v


def fold(name: str, a, b, dtype):
    """``name`` (``add``, ``sub``, ``mul``, ``neg``, ``div``, ``rem``, a shift) of the integer
    constants ``a`` and ``b`` of ``dtype``, as XLA computes it."""
    info = np.iinfo(dtype)
    a, b = int(a), int(b)
    if name in ("add", "add_any"):
        r = a + b
    elif name == "sub":
        r = a - b
    elif name == "mul":
        r = a * b
    elif name == "div":  # C's truncating division
        r = (-1 if info.min < 0 else info.max) if b == 0 else (abs(a) // abs(b)) * (1 if (a < 0) == (b < 0) else -1)
    elif name == "rem":
        r = a if b == 0 else (abs(a) % abs(b)) * (-1 if a < 0 else 1)
    elif not 0 <= b < info.bits:
        r = -1 if name == "shift_right_arithmetic" and _wrap_int(a, np.dtype(f"int{info.bits}")) < 0 else 0
    elif name == "shift_left":
        r = a << b
    elif name == "shift_right_logical":
        r = (a & ((1 << info.bits) - 1)) >> b
    else:
        r = _wrap_int(a, np.dtype(f"int{info.bits}")) >> b
    return np.asarray(_wrap_int(r, dtype), dtype)[()]


def fold_from_float(x, dtype):
    """The float constant ``x`` converted to ``dtype`` as XLA converts it."""
    info = np.iinfo(dtype)
    x = float(x)
    if math.isnan(x):
        return np.asarray(0, dtype)[()]
    v = info.max if x >= info.max + 1 else (info.min if x <= info.min else int(x))
    return np.asarray(min(max(v, info.min), info.max), dtype)[()]
