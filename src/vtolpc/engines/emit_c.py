"""Portable C99 from a scalarised program (:func:`vtolpc.engines.scalarise.scalarize`): one lane.

The native engine writes the scalar program as C++ over GCC vector types (:mod:`~vtolpc.engines.emit`);
this module writes the **same statements** as plain scalar C99 for a caller outside vtolpc (a
flight stack, a microcontroller): ``V`` and ``I`` become ``double`` / ``int64_t`` (a float64
program) or ``float`` / ``int32_t`` (a float32 program), the lane functions ``v_sqrt``, ``v_tanh``,
... become the ``<math.h>`` functions of that type (``sqrt`` or ``sqrtf``), and the constants
literals of that type (``0x1.8p+1`` or ``0x1.8p+1f``), so a float32 program contains no
double-precision operation. A comparison is a mask of all ones or zero, as in a vector lane.

What cannot be written as portable C (a bit cast between a float and an integer, the inverse
error function) raises :class:`~vtolpc.engines.errors.NativeUnsupported` naming it. Integer
wrapping uses an unsigned left shift and an arithmetic right shift of a signed value (the
latter implementation-defined in C99, arithmetic on GCC, Clang and the ARM compilers).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence

import numpy as np

from vtolpc.engines.errors import NativeUnsupported
from vtolpc.engines.scalarise import _BLOCK, Program, live

__all__ = ["CFunction", "c_types", "emit_c"]

_DIRECT = {  # lane function -> the <math.h> function (the float32 one has the suffix f)
    "v_sqrt": "sqrt",
    "v_exp": "exp",
    "v_log": "log",
    "v_tanh": "tanh",
    "v_sin": "sin",
    "v_cos": "cos",
    "v_tan": "tan",
    "v_asin": "asin",
    "v_acos": "acos",
    "v_atan": "atan",
    "v_sinh": "sinh",
    "v_cosh": "cosh",
    "v_asinh": "asinh",
    "v_acosh": "acosh",
    "v_atanh": "atanh",
    "v_log1p": "log1p",
    "v_expm1": "expm1",
    "v_exp2": "exp2",
    "v_cbrt": "cbrt",
    "v_erf": "erf",
    "v_abs": "fabs",
    "v_floor": "floor",
    "v_ceil": "ceil",
    "v_round": "round",
    "v_rint": "nearbyint",
    "v_atan2": "atan2",
    "v_pow": "pow",
    "v_rem": "fmod",
}
# lane functions with no one <math.h> equivalent: a small static helper, emitted when used
_HELPERS = {
    "v_rsqrt": "static T @P@rsqrt(T a) { return @ONE@ / sqrt@S@(a); }",
    # NaN-propagating, as XLA's max and min; max(-0, +0) = +0 and min(-0, +0) = -0 in either order
    "v_max": "static T @P@max(T a, T b) { return a != a ? a : (b != b ? b : (a > b ? a : (b > a ? b : (signbit(a) ? b : a)))); }",
    "v_min": "static T @P@min(T a, T b) { return a != a ? a : (b != b ? b : (a < b ? a : (b < a ? b : (signbit(a) ? a : b)))); }",
    "v_sign": "static T @P@sign(T a) { return a > @ZERO@ ? @ONE@ : (a < @ZERO@ ? -@ONE@ : a); }",
    "v_logistic": "static T @P@logistic(T a) { return @ONE@ / (@ONE@ + exp@S@(-a)); }",
    "shl": "static TI @P@shl(TI a, TI s) { return (TI)((TU)a << s); } /* wraps, as the lane does */",
}
_REFUSED = {"v_erfinv": "erf_inv (the inverse error function)", "v_threefry": "threefry2x32 (the hash of jax.random)"}
_LANE_FN = re.compile(r"\b(v_\w+)\(")
_VF = re.compile(r"\bvf\(([^()]*(?:\([^()]*\)[^()]*)*)\)")
_VI = re.compile(r"\bvi\(")
_OPERAND = r"(\w+|vi\(-?\d+\))"
_SHL = re.compile(rf"\({_OPERAND} << {_OPERAND}\)")
_BITCAST = re.compile(r"\(\((V|I)\)([tpc]\d+)\)")
_CONVERT = re.compile(r"__builtin_convertvector\(([^,()]+), (V|I)\)")
_INPUTS = re.compile(r"\bc\d+\b")
_TYPE = re.compile(r"\b(V|I|U|T|TI|TU)\b")


@dataclasses.dataclass(frozen=True)
class CFunction:
    """The C99 text of a scalarised program.

    Attributes
    ----------
    helpers : str
        Static helper functions the body calls (file scope), possibly empty.
    body : str
        The statements: reads of the used parameters and inputs, the program, the stores.
    n_statements : int
        The number of scalar statements the outputs need.
    """

    helpers: str
    body: str
    n_statements: int


def c_types(float_dtype) -> tuple[str, str, str]:
    """The C types ``(float, signed, unsigned)`` of a program's lanes: ``double, int64_t,
    uint64_t`` for float64, ``float, int32_t, uint32_t`` for float32."""
    if np.dtype(float_dtype) == np.float32:
        return "float", "int32_t", "uint32_t"
    return "double", "int64_t", "uint64_t"


def _float_literal(text: str, f32: bool) -> str:
    """The C literal of the constant a ``vf(...)`` holds, of the program's float type."""
    text = text.strip()
    if text.startswith("(T)"):
        text = text[3:]
    if text in ("NAN", "INFINITY", "-INFINITY"):
        return text if not text.startswith("-") else "(-INFINITY)"
    value = float.fromhex(text) if "0x" in text.lower() else float(text)
    lit = float.hex(value)
    lit = lit + "f" if f32 else lit
    return f"({lit})" if lit.startswith("-") else lit


def _translate(text: str, prog: Program, prefix: str, used_helpers: set[str]) -> str:
    """One statement (or loop block) of the vector program as scalar C99."""
    f32 = prog.float_dtype == np.float32
    for m in _BITCAST.finditer(text):
        want, name = m.group(1), m.group(2)
        if (want == "V") != (prog.kind.get(name) == "f"):
            raise NativeUnsupported(
                "bitcast_convert_type (a float read as the bits of an integer) has no portable C99 form"
            )
    for fn in _LANE_FN.findall(text):
        if fn in _REFUSED:
            raise NativeUnsupported(f"primitive {_REFUSED[fn]} has no C99 library function")
        if fn not in _DIRECT and fn not in _HELPERS:
            raise NativeUnsupported(f"lane function {fn} has no C99 form")
    text = _SHL.sub(lambda m: f"{prefix}shl({m.group(1)}, {m.group(2)})", text)
    if f"{prefix}shl(" in text:
        used_helpers.add("shl")
    text = _CONVERT.sub(lambda m: f"(({'T' if m.group(2) == 'V' else 'TI'})({m.group(1)}))", text)
    text = _VF.sub(lambda m: _float_literal(m.group(1), f32), text)
    text = _VI.sub("(TI)(", text)

    def lane_fn(m):
        fn = m.group(1)
        if fn in _DIRECT:
            return f"{_DIRECT[fn]}{'f' if f32 else ''}("
        used_helpers.add(fn)
        return f"{prefix}{fn[2:]}("

    text = _LANE_FN.sub(lane_fn, text)
    return text


def _mask(stmt: str) -> str:
    """A mask statement ``const I t = expr;`` normalised to all ones or zero, as a vector lane's."""
    head, expr = stmt.split(" = ", 1)
    return f"{head} = ({expr[:-1]}) ? (TI)-1 : (TI)0;"


def _concrete(text: str, f32: bool) -> str:
    T, TI, TU = c_types(np.float32 if f32 else np.float64)
    names = {"V": T, "T": T, "I": TI, "TI": TI, "U": TU, "TU": TU}
    return _TYPE.sub(lambda m: names[m.group(1)], text)


def emit_c(
    prog: Program,
    outputs: Sequence,
    *,
    inputs: Sequence[str],
    params: Sequence[str],
    targets: Sequence[str],
    prefix: str,
    indent: str = "  ",
) -> CFunction:
    """Scalar C99 of the program ``prog`` computing ``targets[k] = outputs[k]``.

    Parameters
    ----------
    prog : Program
        A scalarised program (:func:`~vtolpc.engines.scalarise.scalarize`).
    outputs : sequence
        The element (a program variable or a constant) of each output.
    inputs : sequence of str
        The C expression of each carry input ``c0, c1, ...`` (e.g. ``in->x[0]``).
    params : sequence of str
        The C expression of each run-time parameter ``p0, p1, ...`` (e.g. ``p->gain[1]``).
    targets : sequence of str
        The C lvalue of each output (e.g. ``out->thrust``).
    prefix : str
        The prefix of the static helper functions (a C identifier ending in ``_``).

    Returns
    -------
    CFunction

    Raises
    ------
    NativeUnsupported
        A statement with no portable C99 form (named).
    """
    if len(outputs) != len(targets):
        raise ValueError(f"outputs and targets differ in length ({len(outputs)} and {len(targets)})")
    f32 = prog.float_dtype == np.float32
    stores = [f"{t} = {prog.ref(o, 'f')};" for t, o in zip(targets, outputs)]
    lines, used = live(prog.lines, "\n".join(stores))
    helpers: set[str] = set()
    body = []
    body += [f"const V p{j} = {e};" for j, e in enumerate(params) if f"p{j}" in used]
    read = set(_INPUTS.findall("\n".join(lines + stores)))  # the carry names are not tracked by live()
    body += [f"const V c{j} = {e};" for j, e in enumerate(inputs) if f"c{j}" in read]
    for line in lines:
        if not line.startswith(_BLOCK):
            name = line.split(" ", 3)[2]
            if prog.kind[name] == "b":
                line = _mask(line)
        body.append(_translate(line, prog, prefix, helpers))
    body += [_translate(s, prog, prefix, helpers) for s in stores]
    text = "\n".join(indent + _concrete(s, f32).replace("\n", "\n" + indent) for s in body)
    suffix = "f" if f32 else ""
    one, zero = ("1.0f", "0.0f") if f32 else ("1.0", "0.0")
    defs = []
    for fn in sorted(helpers):
        src = _HELPERS[fn].replace("@P@", prefix).replace("@S@", suffix).replace("@ONE@", one).replace("@ZERO@", zero)
        defs.append(_concrete(src, f32))
    return CFunction("\n".join(defs), text, len(lines))
