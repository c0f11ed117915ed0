"""Symbolic evaluation of a loop body's jaxpr: a straight-line program of scalar statements.

:func:`scalarize` evaluates the jaxpr of one vehicle's loop body element by element, one C++
variable per array element. Structural operations (slices, broadcasts, stacks, transposes)
cost nothing; ``pjit``, ``custom_jvp_call`` and short ``scan`` loops (the RK4 stages of the
RKMK4 step) are inlined, a long one (more than 64 steps: the plant steps of a slow digital
control period) becomes a C loop over its body; constants are folded, including the structural zeros and ones of the
autodiff tangents of the eq. (6) reference jet. The program is then written out as C++ by
:func:`vtolpc.engines.emit.emit`.

An element is either a NumPy scalar (a constant of the jaxpr variable's dtype) or a ``str``:
the name of a C++ variable, whose kind (``'f'`` float, ``'i'`` integer, ``'b'`` mask) is in
:attr:`Program.kind`. A primitive this module does not know raises
:class:`~vtolpc.engines.errors.NativeUnsupported`.
"""

from __future__ import annotations

import itertools
import re

import jax
import jax.extend.core as jex
import numpy as np

from vtolpc.engines import integers, random
from vtolpc.engines.errors import NativeUnsupported

__all__ = ["Program", "live", "scalar_kinds", "scalarize"]

_UNARY_F = {  # primitive -> lane-wise C++ function (emitted in the prelude)
    "sqrt": "v_sqrt",
    "rsqrt": "v_rsqrt",
    "exp": "v_exp",
    "log": "v_log",
    "tanh": "v_tanh",
    "sin": "v_sin",
    "cos": "v_cos",
    "tan": "v_tan",
    "asin": "v_asin",
    "acos": "v_acos",
    "atan": "v_atan",
    "sinh": "v_sinh",
    "cosh": "v_cosh",
    "asinh": "v_asinh",
    "acosh": "v_acosh",
    "atanh": "v_atanh",
    "log1p": "v_log1p",
    "expm1": "v_expm1",
    "exp2": "v_exp2",
    "cbrt": "v_cbrt",
    "erf": "v_erf",
    "erf_inv": "v_erfinv",
    "abs": "v_abs",
    "floor": "v_floor",
    "ceil": "v_ceil",
    "logistic": "v_logistic",
    "sign": "v_sign",
}
_NUMPY_UNARY = {
    "sqrt": np.sqrt,
    "rsqrt": lambda a: 1 / np.sqrt(a),
    "exp": np.exp,
    "log": np.log,
    "tanh": np.tanh,
    "sin": np.sin,
    "cos": np.cos,
    "tan": np.tan,
    "asin": np.arcsin,
    "acos": np.arccos,
    "atan": np.arctan,
    "sinh": np.sinh,
    "cosh": np.cosh,
    "asinh": np.arcsinh,
    "acosh": np.arccosh,
    "atanh": np.arctanh,
    "log1p": np.log1p,
    "expm1": np.expm1,
    "exp2": np.exp2,
    "cbrt": np.cbrt,
    "abs": np.abs,
    "floor": np.floor,
    "ceil": np.ceil,
    "logistic": lambda a: 1 / (1 + np.exp(-a)),
    "sign": np.sign,
    "erf_inv": lambda a: np.asarray(jax.scipy.special.erfinv(a)),
    "neg": np.negative,
    "not": lambda a: np.logical_not(a) if a.dtype == bool else np.invert(a),
    "is_finite": np.isfinite,
    "square": np.square,
}
_BINARY = {  # primitive -> (C++ operator or function, NumPy function)
    "add": ("+", np.add),
    "add_any": ("+", np.add),
    "sub": ("-", np.subtract),
    "mul": ("*", np.multiply),
    "div": ("/", None),
    "max": ("v_max", np.maximum),
    "min": ("v_min", np.minimum),
    "and": ("&", None),
    "or": ("|", None),
    "xor": ("^", None),
    "eq": ("==", np.equal),
    "ne": ("!=", np.not_equal),
    "lt": ("<", np.less),
    "le": ("<=", np.less_equal),
    "gt": (">", np.greater),
    "ge": (">=", np.greater_equal),
    "atan2": ("v_atan2", np.arctan2),
    "pow": ("v_pow", np.power),
    "rem": ("v_rem", None),
}
_COMPARISONS = {"eq", "ne", "lt", "le", "gt", "ge"}
# Primitives that may take PRNG keys (held as arrays with the key's words on a last axis) besides
# those of :mod:`vtolpc.engines.random`: they move whole keys along the leading axes.
_KEY_STRUCTURAL = {"slice", "squeeze", "reshape", "copy", "copy_p", "optimization_barrier"}
_MAX_UNROLL = 64  # longest scan that is unrolled; a longer one becomes a C loop over its body
_NAMES = re.compile(r"\b[tp]\d+\b")  # the program's variables and parameters (not hex-float digits)
_BLOCK = "// defines:"  # the first line of a compound statement (a loop) and the names it sets


def live(lines, roots: str):
    """The statements of ``lines`` whose values reach the C++ text ``roots``, in order, and the
    names they and ``roots`` read (a dead statement would be a ``-Wunused-variable`` warning).

    A statement is ``const V t7 = expr;`` or a compound statement (a loop) whose first line is
    ``// defines: t3 t4`` (the names it sets), kept whole when one of them is read."""
    used = set(_NAMES.findall(roots))
    keep = []
    for line in reversed(lines):
        if line.startswith(_BLOCK):
            head, expr = line.split("\n", 1)
            defined = head[len(_BLOCK) :].split()
        else:
            name, expr = line.split(" ", 2)[2].split(" = ", 1)  # "const V t7 = expr;"
            defined = [name]
        if used.intersection(defined):
            keep.append(line)
            used.update(_NAMES.findall(expr))
    return keep[::-1], used


def _kind(dtype) -> str:
    dtype = np.dtype(dtype)
    if dtype == np.bool_:
        return "b"
    if np.issubdtype(dtype, np.integer):
        return "i"
    if np.issubdtype(dtype, np.floating):
        return "f"
    raise NativeUnsupported(f"dtype {dtype} is not supported")


def _is_sym(a) -> bool:
    return isinstance(a, str)


class Program:
    """The straight-line program being built: statements, the kind of each variable."""

    def __init__(self, float_dtype):
        self.float_dtype = np.dtype(float_dtype)
        self.lines: list[str] = []
        self.kind: dict[str, str] = {}
        self.bounds: dict[str, tuple[int, int]] = {}  # the known range of integer variables
        self.count = 0
        self.n_params = 0
        # Every line is a pure `const` definition, so an expression already written in this scope
        # is not written again (the nested jets of a reference repeat its sin and cos many times;
        # the C++ compiler cannot merge calls into the vector math library, which it sees as opaque).
        self.memo: dict[tuple[str, str], str] = {}

    @property
    def int_bits(self) -> int:
        """The width of the integer lanes (``TI``): 32 in a float32 loop, 64 in a float64 loop."""
        return 32 if self.float_dtype == np.float32 else 64

    def new(self, expr: str, kind: str) -> str:
        """A variable holding ``expr`` (an existing one when this scope already computed it)."""
        key = (expr, kind)
        if key in self.memo:
            return self.memo[key]
        name = self.name(kind)
        self.lines.append(f"const {'V' if kind == 'f' else 'I'} {name} = {expr};")
        self.memo[key] = name
        return name

    def name(self, kind: str) -> str:
        """A fresh variable name of ``kind`` (declared by the caller)."""
        name = f"t{self.count}"
        self.count += 1
        self.kind[name] = kind
        return name

    def lit(self, c, kind: str) -> str:
        """A C++ expression of the constant ``c`` broadcast to a vector of ``kind``."""
        if kind == "f":
            x = float(c)
            if np.isnan(x):
                s = "NAN"
            elif np.isinf(x):
                s = "INFINITY" if x > 0 else "-INFINITY"
            else:
                s = f"(T){float.hex(x)}"
            return f"vf({s})"
        if kind == "b":
            return "vi(-1)" if bool(c) else "vi(0)"
        return f"vi({integers.int_literal(int(c), self.int_bits)})"

    def ref(self, a, kind: str) -> str:
        return a if _is_sym(a) else self.lit(a, kind)


def _const(value, dtype):
    return np.asarray(value, dtype=dtype)[()]


class _Scalarizer:
    def __init__(self, prog: Program):
        self.p = prog

    # -- elementwise --------------------------------------------------------------------------
    def unary(self, name, a, out_dtype, params):
        p = self.p
        kind = _kind(out_dtype)
        if not _is_sym(a):
            if name in ("integer_pow", "square") and kind == "i":
                return integers.fold("mul", 1, int(a) ** (2 if name == "square" else int(params["y"])), out_dtype)
            if name == "neg" and kind == "i":
                return integers.fold("sub", 0, a, out_dtype)
            if name == "integer_pow":
                return _const(np.power(a, params["y"]), out_dtype)
            if name == "round":
                return _const(
                    np.round(a) if params.get("rounding_method", 0) == 1 else np.trunc(a + np.copysign(0.5, a)),
                    out_dtype,
                )
            if name == "convert_element_type" and kind == "i":
                if np.issubdtype(np.asarray(a).dtype, np.floating):
                    return integers.fold_from_float(a, out_dtype)
                return integers.fold("add", 0, a, out_dtype)
            if name == "convert_element_type":
                return _const(a, out_dtype)
            with np.errstate(all="ignore"):  # IEEE results (log 0 = -inf, sqrt -1 = NaN), unannounced
                return _const(_NUMPY_UNARY[name](np.asarray(a)), out_dtype)
        in_kind = p.kind[a]
        if kind == "i" and name in ("neg", "not", "square", "abs"):  # results wrapped to the type
            expr = {"neg": f"-{a}", "not": f"~{a}", "square": f"{a} * {a}", "abs": f"({a} < vi(0) ? -{a} : {a})"}[name]
            return integers.wrap(p, p.new(expr, kind), out_dtype)
        if name == "neg":
            return p.new(f"-{a}", kind)
        if name == "not":
            return p.new(f"~{a}", kind)
        if name == "square":
            return p.new(f"{a} * {a}", kind)
        if name == "is_finite":
            return p.new(f"(({a} - {a}) == vf(0))", "b")
        if name == "integer_pow":
            y = int(params["y"])
            r = self._pow(a, abs(y), kind, out_dtype)
            return self.binary("div", _const(1, out_dtype), r, out_dtype) if y < 0 else r
        if name == "round":
            fn = "v_rint" if params.get("rounding_method", 0) == 1 else "v_round"
            return p.new(f"{fn}({a})", kind)
        if name == "convert_element_type":
            return self.convert(a, in_kind, out_dtype)
        if name in _UNARY_F:
            if kind != "f":
                if name == "sign":
                    return p.new(f"(({a} > vi(0)) & vi(1)) - (({a} < vi(0)) & vi(1))", kind)
                raise NativeUnsupported(f"{name} of integers")
            return p.new(f"{_UNARY_F[name]}({a})", kind)
        raise NativeUnsupported(f"primitive {name}")

    def _pow(self, a, y, kind, out_dtype):
        """``a ** y`` for an integer ``y >= 0`` by repeated squaring."""
        if y == 0:
            return _const(1, out_dtype)
        if y == 1:
            return a
        half = self._pow(a, y // 2, kind, out_dtype)
        sq = self._wrapped(self.p.new(f"{half} * {half}", kind), kind, out_dtype)
        return self._wrapped(self.p.new(f"{sq} * {a}", kind), kind, out_dtype) if y % 2 else sq

    def _wrapped(self, x, kind, out_dtype):
        return integers.wrap(self.p, x, out_dtype) if kind == "i" else x

    def convert(self, a, in_kind, out_dtype):
        p = self.p
        out_kind = _kind(out_dtype)
        if out_kind == "f" and np.dtype(out_dtype) != p.float_dtype:
            raise NativeUnsupported(f"a {np.dtype(out_dtype)} value in a {p.float_dtype} loop")
        if in_kind == out_kind == "i":
            info, rng = np.iinfo(out_dtype), integers.bounds(p, a)
            if rng is not None and info.min <= rng[0] and rng[1] <= info.max:
                return a  # a known range inside the new type: nothing to wrap
            return integers.wrap(p, a, out_dtype)
        if in_kind == out_kind:
            return a
        if out_kind == "b":
            zero = "vf(0)" if in_kind == "f" else "vi(0)"
            return p.new(f"({a} != {zero})", "b")
        if in_kind == "b":
            return integers.with_bounds(
                p, p.new(f"({a} ? vf(1) : vf(0))" if out_kind == "f" else f"({a} & vi(1))", out_kind), (0, 1)
            )
        if out_kind == "i":
            return integers.from_float(p, a, out_dtype)
        return p.new(f"__builtin_convertvector({a}, {'V' if out_kind == 'f' else 'I'})", out_kind)

    def bitcast(self, a, in_dtype, out_dtype):
        """``bitcast_convert_type`` between types of one width: the same bits read as ``out_dtype``
        (an integer narrower than the lane is wrapped to its type; a float must be the loop's)."""
        p = self.p
        in_dtype, out_dtype = np.dtype(in_dtype), np.dtype(out_dtype)
        if in_dtype.itemsize != out_dtype.itemsize or np.bool_ in (in_dtype, out_dtype):
            raise NativeUnsupported(f"bitcast_convert_type from {in_dtype} to {out_dtype}")
        if not _is_sym(a):
            return np.asarray(a, in_dtype).view(out_dtype)[()]
        in_kind, out_kind = p.kind[a], _kind(out_dtype)
        if in_kind == out_kind == "i":
            return integers.wrap(p, a, out_dtype)
        for dt in (in_dtype, out_dtype):
            if dt.itemsize * 8 != p.int_bits:
                raise NativeUnsupported(
                    f"bitcast_convert_type from {in_dtype} to {out_dtype} in a {p.float_dtype} loop"
                )
        return p.new(f"(({'V' if out_kind == 'f' else 'I'}){a})", out_kind)

    def binary(self, name, a, b, out_dtype):
        p = self.p
        kind = _kind(out_dtype)
        sa, sb = _is_sym(a), _is_sym(b)
        if not sa and not sb:
            if kind == "i" and name in ("add", "add_any", "sub", "mul", *integers.INT_BINARY):
                return integers.fold(name, a, b, out_dtype)
            with np.errstate(all="ignore"):  # IEEE results (1/0 = inf, 0/0 = NaN), as XLA's, unannounced
                if name == "div":
                    r = np.trunc(np.divide(a, b)) if kind == "i" else np.divide(a, b)
                elif name in ("and", "or", "xor"):
                    r = {"and": np.bitwise_and, "or": np.bitwise_or, "xor": np.bitwise_xor}[name](a, b)
                elif name == "rem":
                    r = np.fmod(a, b)
                else:
                    r = _BINARY[name][1](a, b)
            return _const(r, out_dtype)
        in_kind = p.kind[a] if sa else p.kind[b]
        # algebraic identities (structural zeros and ones of the tangents)
        if in_kind == "f" and name in ("add", "add_any", "sub", "mul", "div"):
            za, zb = (not sa and a == 0), (not sb and b == 0)
            oa, ob = (not sa and a == 1), (not sb and b == 1)
            if name in ("add", "add_any"):
                if za:
                    return b
                if zb:
                    return a
            elif name == "sub":
                if zb:
                    return a
                if za:
                    return p.new(f"-{b}", kind)
            elif name == "mul":
                if za or zb:
                    return _const(0, out_dtype)
                if oa:
                    return b
                if ob:
                    return a
                if not sa and a == -1:
                    return p.new(f"-{b}", kind)
                if not sb and b == -1:
                    return p.new(f"-{a}", kind)
            elif name == "div" and ob:
                return a
        if name in ("and", "or") and in_kind == "b":
            for x, y in ((a, b), (b, a)):
                if not _is_sym(x):
                    if name == "and":
                        return y if bool(x) else _const(False, out_dtype)
                    return _const(True, out_dtype) if bool(x) else y
        ra, rb = p.ref(a, in_kind), p.ref(b, in_kind)
        if kind == "i" and name in integers.INT_BINARY:
            return integers.lowered(p, name, ra, rb, out_dtype)
        if kind == "i" and name in ("add", "add_any", "sub", "mul", "max", "min"):
            return integers.with_bounds(
                p, self._int_binary(name, ra, rb, out_dtype), _bounds2(name, p, a, b, out_dtype)
            )
        op = _BINARY[name][0]
        if op.startswith("v_"):
            if in_kind != "f":
                if in_kind == "b" and name in ("max", "min"):  # of masks (true is all bits set): or, and
                    return self.binary("or" if name == "max" else "and", a, b, out_dtype)
                raise NativeUnsupported(f"{name} of integers")
            return p.new(f"{op}({ra}, {rb})", kind)
        return p.new(f"({ra} {op} {rb})", "b" if name in _COMPARISONS else kind)

    def _int_binary(self, name, ra, rb, out_dtype):
        p = self.p
        if name in ("max", "min"):
            return p.new(f"({ra} {'>' if name == 'max' else '<'} {rb} ? {ra} : {rb})", "i")
        return integers.wrap(p, p.new(f"({ra} {_BINARY[name][0]} {rb})", "i"), out_dtype)

    def select(self, pred, cases, out_dtype):
        p = self.p
        kind = _kind(out_dtype)
        if len(cases) == 1:
            return cases[0]
        if not _is_sym(pred):
            return cases[int(pred)]
        if all(
            (_is_sym(c) and c == cases[0]) or (not _is_sym(c) and not _is_sym(cases[0]) and c == cases[0])
            for c in cases
        ):
            return cases[0]
        rng = None
        if kind == "i":
            rs = [integers.bounds(p, c) for c in cases]
            rng = None if None in rs else (min(r[0] for r in rs), max(r[1] for r in rs))
        if p.kind[pred] == "b":
            return integers.with_bounds(
                p, p.new(f"({pred} ? {p.ref(cases[1], kind)} : {p.ref(cases[0], kind)})", kind), rng
            )
        r = cases[0]
        for i in range(1, len(cases)):
            r = p.new(f"(({pred} == vi({i})) ? {p.ref(cases[i], kind)} : {p.ref(r, kind)})", kind)
        return integers.with_bounds(p, r, rng)

    def threefry(self, ins, shape):
        """The hash ``threefry2x32(k0, k1, x0, x1)`` of elements some of which are variables: one
        call of the prelude's ``v_threefry`` per element (on 32-bit lanes, the same bits as JAX's
        rounds, :mod:`vtolpc.engines.random`), its two words a compound statement's outputs.
        Constant elements are folded through JAX's own rounds instead (:func:`random.expansion`)."""
        p = self.p
        k0, k1, x0, x1 = (np.broadcast_to(np.asarray(a, dtype=object), shape) for a in ins)
        y0, y1 = np.empty(shape, dtype=object), np.empty(shape, dtype=object)
        for idx in np.ndindex(shape):
            args = ", ".join(p.ref(a[idx], "i") for a in (k0, k1, x0, x1))
            key = (f"v_threefry({args})", "i i")
            if key not in p.memo:
                a, b = p.name("i"), p.name("i")
                p.lines.append(f"{_BLOCK} {a} {b}\nI {a}, {b};\nv_threefry({args}, {a}, {b});")
                p.memo[key] = f"{a} {b}"
            y0[idx], y1[idx] = p.memo[key].split()
        return [y0, y1]

    # -- evaluation of a jaxpr ----------------------------------------------------------------
    def read(self, env, v):
        if isinstance(v, jex.Literal):
            return _to_elements(v.val, v.aval.dtype)
        return env[v]

    def run(self, jaxpr, consts, args):
        env = {}
        for v, c in zip(jaxpr.constvars, consts):
            env[v] = _to_elements(c, v.aval.dtype)
        for v, a in zip(jaxpr.invars, args):
            env[v] = a
        for eqn in jaxpr.eqns:
            ins = [self.read(env, v) for v in eqn.invars]
            outs = self.eqn(eqn, ins)
            for v, o in zip(eqn.outvars, outs):
                o = np.asarray(o, dtype=object).reshape(random.physical_shape(v.aval))
                if not random.is_key(v.aval.dtype) and np.issubdtype(v.aval.dtype, np.integer):
                    integers.check_held(self.p, v.aval.dtype, o.reshape(-1))
                env[v] = o
        return [self.read(env, v) for v in jaxpr.outvars]

    def call(self, closed, ins):
        return self.run(closed.jaxpr, closed.consts, ins)

    def eqn(self, eqn, ins):
        name = eqn.primitive.name
        prm = eqn.params
        outs = eqn.outvars
        out_dtype = outs[0].aval.dtype if outs else None
        shape = outs[0].aval.shape if outs else None
        if name in (
            "pjit",
            "jit",
            "closed_call",
            "core_call",
            "custom_jvp_call",
            "custom_vjp_call",
            "custom_vjp_call_jaxpr",
            "remat",
            "checkpoint",
            "custom_lin",
        ):
            sub = prm.get("jaxpr") or prm.get("call_jaxpr") or prm.get("fun_jaxpr")
            if sub is None:
                raise NativeUnsupported(f"primitive {name}")
            if hasattr(sub, "consts"):
                return self.call(sub, ins[: len(sub.jaxpr.invars)] if name.startswith("custom") else ins)
            return self.run(sub, [], ins)
        if name == "threefry2x32" and any(_is_sym(e) for a in ins for e in np.asarray(a).reshape(-1)):
            return self.threefry(ins, shape)
        if name in random.PRIMITIVES:
            sub = random.expansion(eqn)
            return ins if sub is None else self.call(sub, ins)
        if any(random.is_key(v.aval.dtype) for v in eqn.invars):
            if name not in _KEY_STRUCTURAL:
                raise NativeUnsupported(f"{name} of PRNG keys")
            shape = random.physical_shape(outs[0].aval)  # a key is held as its words, the last axis
        if name == "bitcast_convert_type":
            return [_elementwise(lambda x: self.bitcast(x, eqn.invars[0].aval.dtype, out_dtype), shape, ins[0])]
        if eqn.invars and name in integers.SIGNED_ONLY:
            integers.check_signedness(name, eqn.invars[0].aval.dtype, out_dtype, self.p.int_bits)
        if name in _BINARY or name in integers.SHIFTS:
            a, b = ins
            return [_elementwise(lambda x, y: self.binary(name, x, y, out_dtype), shape, a, b)]
        if name in _UNARY_F or name in (
            "neg",
            "not",
            "is_finite",
            "integer_pow",
            "round",
            "convert_element_type",
            "square",
        ):
            return [_elementwise(lambda x: self.unary(name, x, out_dtype, prm), shape, ins[0])]
        if name in ("copy", "copy_p", "optimization_barrier", "reduce_precision"):
            if name == "reduce_precision":
                fi = np.finfo(out_dtype)
                if (prm["exponent_bits"], prm["mantissa_bits"]) != (fi.nexp, fi.nmant):
                    raise NativeUnsupported("reduce_precision to a narrower type")
            return ins
        if name == "select_n":
            pred, *cases = ins
            return [_elementwise(lambda pr, *cs: self.select(pr, cs, out_dtype), shape, pred, *cases)]
        if name == "clamp":
            lo, x, hi = ins
            m = _elementwise(lambda a, b: self.binary("max", a, b, out_dtype), shape, x, lo)
            return [_elementwise(lambda a, b: self.binary("min", a, b, out_dtype), shape, m, hi)]
        if name == "broadcast_in_dim":
            a = ins[0]
            dims = prm["broadcast_dimensions"]
            tmp_shape = [1] * len(shape)
            for d, s in zip(dims, a.shape):
                tmp_shape[d] = s
            return [np.broadcast_to(a.reshape(tmp_shape), shape).copy()]
        if name == "reshape":
            return [ins[0].reshape(shape)]
        if name == "squeeze":
            return [ins[0].reshape(shape)]
        if name == "expand_dims":
            return [ins[0].reshape(shape)]
        if name == "slice":
            strides = prm["strides"] or (1,) * len(prm["start_indices"])
            idx = tuple(slice(s, e, st) for s, e, st in zip(prm["start_indices"], prm["limit_indices"], strides))
            return [ins[0][idx]]
        if name == "concatenate":
            return [np.concatenate(ins, axis=prm["dimension"])]
        if name == "stack":
            return [np.stack(ins, axis=prm["axis"])]
        if name == "split":
            bounds = np.cumsum(prm["sizes"])[:-1]
            return list(np.split(ins[0], bounds, axis=prm["axis"]))
        if name == "transpose":
            return [np.transpose(ins[0], prm["permutation"])]
        if name == "rev":
            return [np.flip(ins[0], axis=prm["dimensions"])]
        if name == "iota":
            ar = np.arange(shape[prm["dimension"]]).astype(out_dtype)
            tmp = [1] * len(shape)
            tmp[prm["dimension"]] = shape[prm["dimension"]]
            return [np.broadcast_to(ar.reshape(tmp), shape).astype(object)]
        if name in ("reduce_sum", "reduce_max", "reduce_min", "reduce_prod", "reduce_and", "reduce_or"):
            op = {
                "reduce_sum": "add",
                "reduce_max": "max",
                "reduce_min": "min",
                "reduce_prod": "mul",
                "reduce_and": "and",
                "reduce_or": "or",
            }[name]
            a = ins[0]
            axes = tuple(prm["axes"])
            keep = [d for d in range(a.ndim) if d not in axes]
            moved = np.transpose(a, keep + list(axes)).reshape(tuple(a.shape[d] for d in keep) + (-1,))
            out = np.empty(moved.shape[:-1], dtype=object)
            for idx in np.ndindex(out.shape):
                terms = list(moved[idx])
                if not terms:  # an empty axis: the identity of the reduction
                    ident = {"add": 0, "mul": 1, "max": -np.inf, "min": np.inf, "and": True, "or": False}[op]
                    out[idx] = _const(ident, out_dtype)
                    continue
                acc = terms[0]
                for t in terms[1:]:
                    acc = self.binary(op, acc, t, out_dtype)
                if op == "add" and _kind(out_dtype) == "f":  # XLA's sum starts from +0.0: -0.0 terms sum to +0.0
                    acc = self.p.new(f"({self.p.ref(acc, 'f')} + vf(0))", "f") if _is_sym(acc) else acc + 0.0
                out[idx] = acc
            return [out]
        if name in ("gather", "scatter", "scatter-add", "scatter_add"):
            return [self.indexed(eqn, ins)]
        if name in ("argmax", "argmin"):
            return [self.arg_reduce(name, ins[0], tuple(prm["axes"]), prm["index_dtype"], eqn.invars[0].aval.dtype)]
        if name in ("dynamic_slice", "dynamic_update_slice"):
            return [self.dynamic_slice(name, ins, prm, eqn)]
        if name == "dot_general":
            return [self.dot_general(ins[0], ins[1], prm["dimension_numbers"], out_dtype, shape)]
        if name == "scan":
            return self.scan(prm, ins)
        if name == "cond":
            idx, *ops = ins
            results = [self.call(br, ops) for br in prm["branches"]]
            return [
                _elementwise(
                    lambda pr, *cs, dt=o.aval.dtype: self.select(pr, cs, dt),
                    o.aval.shape,
                    np.broadcast_to(idx, o.aval.shape),
                    *[r[j] for r in results],
                )
                for j, o in enumerate(outs)
            ]
        raise NativeUnsupported(f"primitive {name}")

    def indexed(self, eqn, ins):
        """``gather``, ``scatter`` and ``scatter-add`` at constant indices (NumPy-style indexing and
        ``.at[...]`` in the modules): the index map is found by running the primitive itself on
        element numbers, so every mode and dimension layout means what it means to XLA."""
        name = eqn.primitive.name
        operand, indices = ins[0], ins[1]
        if any(_is_sym(i) for i in indices.reshape(-1)):
            raise NativeUnsupported(f"{name} at indices computed in the loop")
        idx = np.asarray(list(indices.reshape(-1)), dtype=eqn.invars[1].aval.dtype).reshape(indices.shape)

        def bind(op, *rest, **changed):
            params = {**eqn.params, **changed}
            args = (jax.numpy.asarray(op), jax.numpy.asarray(idx), *map(jax.numpy.asarray, rest))
            return np.asarray(eqn.primitive.bind(*args, **params))

        out_dtype = eqn.outvars[0].aval.dtype
        n = operand.size
        flat = operand.reshape(-1)
        if name == "gather":
            # element numbers, NaN where an index out of bounds takes the fill value (mode="fill")
            ids = bind(np.arange(n, dtype=np.float64).reshape(operand.shape), fill_value=np.nan)
            filled = ~np.isfinite(ids)
            out = np.empty(ids.shape, dtype=object)
            out[~filled] = flat[ids[~filled].astype(np.int64)]
            if filled.any():  # the fill values themselves: the primitive on an operand of zeros
                out[filled] = list(bind(np.zeros(operand.shape, out_dtype))[filled])
            return out
        updates = ins[2]
        m = updates.size
        if name == "scatter":
            ids = bind(
                np.arange(n, dtype=np.float64).reshape(operand.shape),
                np.arange(n, n + m, dtype=np.float64).reshape(updates.shape),
            )
            src = np.concatenate([flat, updates.reshape(-1)])
            return src[ids.astype(np.int64)].reshape(operand.shape)
        out = operand.copy().reshape(-1)
        # scatter-add carries its addition as a typed jaxpr: count the hits in the operand's own type
        # (small whole numbers, exact in any of them)
        count_dtype = eqn.invars[0].aval.dtype
        zero = np.zeros(operand.shape, count_dtype)
        for j in range(m):
            one_hot = np.zeros(m, count_dtype)
            one_hot[j] = 1.0
            hits = bind(zero, one_hot.reshape(updates.shape)).reshape(-1)
            u = updates.reshape(-1)[j]
            for pos in np.nonzero(hits)[0]:
                for _ in range(int(round(hits[pos]))):
                    out[pos] = self.binary("add", out[pos], u, out_dtype)
        return out.reshape(operand.shape)

    def dynamic_slice(self, name, ins, prm, eqn):
        """``dynamic_slice`` / ``dynamic_update_slice``; an index computed in the loop becomes a
        chain of selects over its possible values (clamped as XLA clamps it)."""
        operand = ins[0]
        upd = ins[1] if name == "dynamic_update_slice" else None
        idx_in = ins[2:] if upd is not None else ins[1:]
        idx_vars = eqn.invars[2:] if upd is not None else eqn.invars[1:]
        sizes = tuple(upd.shape) if upd is not None else tuple(prm["slice_sizes"])
        out_dtype = eqn.outvars[0].aval.dtype
        choices, syms = [], []
        for d, (ix, var) in enumerate(zip(idx_in, idx_vars)):
            ix = ix[()] if isinstance(ix, np.ndarray) else ix
            top = operand.shape[d] - sizes[d]
            if _is_sym(ix):
                dt = var.aval.dtype
                ix = self.binary("max", self.binary("min", ix, _const(top, dt), dt), _const(0, dt), dt)
                choices.append(range(top + 1))
                syms.append((d, ix, dt))
            else:
                choices.append((int(np.clip(int(ix), 0, top)),))

        def at(starts):
            sl = tuple(slice(s0, s0 + n) for s0, n in zip(starts, sizes))
            if upd is None:
                return operand[sl]
            out = operand.copy()
            out[sl] = upd
            return out

        combos = list(itertools.product(*choices))
        result = at(combos[0])
        for starts in combos[1:]:
            cond = None
            for d, ix, dt in syms:
                c = self.binary("eq", ix, _const(starts[d], dt), np.bool_)
                cond = c if cond is None else self.binary("and", cond, c, np.bool_)
            cand = at(starts)
            result = _elementwise(lambda r, c: self.select(cond, (r, c), out_dtype), result.shape, result, cand)
        return result

    def arg_reduce(self, name, a, axes, index_dtype, dtype):
        """``argmax``/``argmin`` as XLA computes them: the first extremal index, a NaN counting as extremal."""
        (axis,) = axes
        moved = np.moveaxis(a, axis, -1)
        out = np.empty(moved.shape[:-1], dtype=object)
        cmp = "gt" if name == "argmax" else "lt"
        floating = _kind(dtype) == "f"
        for idx in np.ndindex(out.shape):
            terms = list(moved[idx])
            best, best_i = terms[0], _const(0, index_dtype)
            for j, t in enumerate(terms[1:], start=1):
                better = self.binary(cmp, t, best, np.bool_)
                if floating:
                    t_nan = self.binary("ne", t, t, np.bool_)
                    best_ok = self.binary("eq", best, best, np.bool_)
                    better = self.binary("or", better, self.binary("and", t_nan, best_ok, np.bool_), np.bool_)
                best = self.select(better, (best, t), dtype)
                best_i = self.select(better, (best_i, _const(j, index_dtype)), index_dtype)
            out[idx] = best_i
        return out

    def dot_general(self, a, b, dimension_numbers, out_dtype, shape):
        (lc, rc), (lb, rb) = dimension_numbers
        lf = [d for d in range(a.ndim) if d not in lc and d not in lb]
        rf = [d for d in range(b.ndim) if d not in rc and d not in rb]
        A = np.transpose(a, list(lb) + lf + list(lc))
        B = np.transpose(b, list(rb) + rf + list(rc))
        nb, nlf, nrf = len(lb), len(lf), len(rf)
        csize = int(np.prod([a.shape[d] for d in lc])) if lc else 1
        A = A.reshape(A.shape[: nb + nlf] + (csize,))
        B = B.reshape(B.shape[: nb + nrf] + (csize,))
        out = np.empty(shape, dtype=object)
        for idx in np.ndindex(shape):
            bi, li, ri = idx[:nb], idx[nb : nb + nlf], idx[nb + nlf :]
            acc = None
            for k in range(csize):
                t = self.binary("mul", A[bi + li + (k,)], B[bi + ri + (k,)], out_dtype)
                acc = t if acc is None else self.binary("add", acc, t, out_dtype)
            out[idx] = acc if acc is not None else _const(0, out_dtype)
        return out

    def scan(self, prm, ins):
        length = prm["length"]
        nc, ncarry = prm["num_consts"], prm["num_carry"]
        if length > _MAX_UNROLL:
            return self.scan_loop(prm, ins[:nc], ins[nc : nc + ncarry], ins[nc + ncarry :])
        consts, carry, xs = ins[:nc], ins[nc : nc + ncarry], ins[nc + ncarry :]
        ys = []
        order = range(length - 1, -1, -1) if prm["reverse"] else range(length)
        for i in order:
            res = self.call(prm["jaxpr"], list(consts) + list(carry) + [x[i] for x in xs])
            carry, y = res[:ncarry], res[ncarry:]
            ys.append(y)
        if prm["reverse"]:
            ys = ys[::-1]
        n_y = len(prm["jaxpr"].jaxpr.outvars) - ncarry
        stacked = [np.stack([y[j] for y in ys]) if ys else np.empty((0,), object) for j in range(n_y)]
        return list(carry) + stacked

    def scan_loop(self, prm, consts, carry, xs):
        """A long ``scan`` as a C loop over its body, its carry in mutable variables.

        Carry elements that the body maps to the same constant (a structural zero) stay
        constants; the others are loop variables. Per-iteration inputs or outputs (``xs``,
        ``ys``) of a long scan are refused."""
        p = self.p
        length, ncarry = prm["length"], prm["num_carry"]
        if xs or len(prm["jaxpr"].jaxpr.outvars) > ncarry:
            raise NativeUnsupported(
                f"a scan of length {length} (> {_MAX_UNROLL}) with per-iteration inputs or outputs inside the loop body"
            )
        avals = [v.aval for v in prm["jaxpr"].jaxpr.invars[len(consts) :]]
        flat = [e for c in carry for e in np.asarray(c, dtype=object).reshape(-1)]
        kinds = [_kind(a.dtype) for a in avals for _ in range(int(np.prod(a.shape)))]
        variable = [_is_sym(e) for e in flat]
        while True:
            names = [p.name(k) if v else None for k, v in zip(kinds, variable)]
            outer, p.lines = p.lines, []
            outer_memo, p.memo = p.memo, dict(p.memo)  # the body sees what precedes the loop, not the reverse
            args, start = [], 0
            for a in avals:
                n = int(np.prod(a.shape))
                part = [names[j] if variable[j] else flat[j] for j in range(start, start + n)]
                args.append(np.asarray(part, dtype=object).reshape(a.shape))
                start += n
            res = self.call(prm["jaxpr"], list(consts) + args)
            body, p.lines = p.lines, outer
            p.memo = outer_memo
            new = [e for r in res for e in np.asarray(r, dtype=object).reshape(-1)]
            changed = [
                j
                for j, (v, e) in enumerate(zip(variable, new))
                if not v and (_is_sym(e) or not np.array_equal(e, flat[j], equal_nan=True))
            ]
            if not changed:
                break
            for j in changed:
                variable[j] = True
        loop_vars = [j for j, v in enumerate(variable) if v]
        nexts = {j: p.name(kinds[j]) for j in loop_vars}
        finals = [
            f"  const {'V' if kinds[j] == 'f' else 'I'} {nexts[j]} = {p.ref(new[j], kinds[j])};" for j in loop_vars
        ]
        kept, _ = live(body, "\n".join(finals))
        counter = p.name("i")
        block = [f"{_BLOCK} {' '.join(names[j] for j in loop_vars)}"]
        block += [f"{'V' if kinds[j] == 'f' else 'I'} {names[j]} = {p.ref(flat[j], kinds[j])};" for j in loop_vars]
        block.append(f"for (long {counter} = 0; {counter} < {length}; ++{counter}) {{")
        block += ["  " + line.replace("\n", "\n  ") for line in kept] + finals
        block += [f"  {names[j]} = {nexts[j]};" for j in loop_vars]
        block.append("}")
        p.lines.append("\n".join(block))
        out = [names[j] if variable[j] else flat[j] for j in range(len(flat))]
        results, start = [], 0
        for a in avals:
            n = int(np.prod(a.shape))
            results.append(np.asarray(out[start : start + n], dtype=object).reshape(a.shape))
            start += n
        return results


def _bounds2(name, p, a, b, out_dtype):
    """The range of the integer ``name`` (add, sub, mul, max, min) of ``a`` and ``b`` when both are
    known and the result cannot wrap in ``out_dtype``; else ``None``."""
    ra, rb = integers.bounds(p, a), integers.bounds(p, b)
    if ra is None or rb is None:
        return None
    if name in ("max", "min"):
        f = max if name == "max" else min
        return (f(ra[0], rb[0]), f(ra[1], rb[1]))
    if name == "mul":
        ends = [x * y for x in ra for y in rb]
    else:
        ends = [x + y for x in ra for y in rb] if name != "sub" else [x - y for x in ra for y in rb]
    lo, hi = min(ends), max(ends)
    info = np.iinfo(out_dtype)
    return (lo, hi) if info.min <= lo and hi <= info.max else None


def _to_elements(value, dtype):
    arr = np.asarray(value, dtype=dtype)
    out = np.empty(arr.shape, dtype=object)
    for idx in np.ndindex(arr.shape):
        out[idx] = arr[idx]
    return out


def _elementwise(fn, shape, *arrays):
    arrays = [np.broadcast_to(a, shape) for a in arrays]
    out = np.empty(shape, dtype=object)
    for idx in np.ndindex(shape):
        out[idx] = fn(*(a[idx] for a in arrays))
    return out


def _leaf_layout(avals, float_dtype, what):
    layout, count = [], 0
    for a in avals:
        kind = _kind(a.dtype)
        if kind == "f" and np.dtype(a.dtype) != np.dtype(float_dtype):
            raise NativeUnsupported(f"a {a.dtype} {what} in a {np.dtype(float_dtype)} loop")
        if kind == "i":
            integers.check_int(a.dtype, 32 if np.dtype(float_dtype) == np.float32 else 64)
        layout.append((tuple(a.shape), np.dtype(a.dtype), count))
        count += int(np.prod(a.shape))
    return layout


def scalarize(closed_jaxpr, float_dtype, params=(), *, fold_zero_params: bool = True):
    """Scalarise a loop body ``carry -> (carry, logs)``: a closed jaxpr whose first outputs match
    its inputs (the new carry) and whose other outputs, if any, are logged at every iteration.

    Returns ``(program, carry_names, outputs, layout, log_layout)``: the statements, the C++ names
    of the carry's scalars (``c0, c1, ...``), the element (a name or a constant) of each output
    scalar (the carry's, then the logs'), and for each carry leaf and each log leaf
    ``(shape, dtype, first index)``.

    ``params`` are the values of the jaxpr's first inputs (the parameters: gains, inertia, ...),
    which are not part of the carry. A float parameter is read by the kernel at run time (C++
    ``p0, p1, ...``, from :func:`vtolpc.engines.native.param_vector`), except an exact zero, which is folded (a diagonal
    gain's zeros cost nothing); integer and boolean parameters are folded. So one kernel serves
    every value of the gains with the same zero pattern (:func:`vtolpc.engines.native.structure_key`).
    With ``fold_zero_params=False`` every float parameter is read at run time, zeros included
    (the C99 export, whose parameters are tuned after it is generated: :mod:`vtolpc.engines.emit_c`).
    """
    prog = Program(float_dtype)
    jaxpr = closed_jaxpr.jaxpr
    n_par = len(params)
    env_params = []
    count = 0
    for v, value in zip(jaxpr.invars[:n_par], params):
        arr = np.asarray(value, dtype=v.aval.dtype)
        elems = np.empty(arr.size, dtype=object)
        for j, x in enumerate(arr.reshape(-1)):
            if arr.dtype == prog.float_dtype and (x != 0 or not fold_zero_params):
                name = f"p{count}"
                count += 1
                prog.kind[name] = "f"
                elems[j] = name
            else:
                elems[j] = x
        env_params.append(elems.reshape(arr.shape))
    carry_vars = jaxpr.invars[n_par:]
    layout = _leaf_layout([v.aval for v in carry_vars], float_dtype, "carry")
    log_layout = _leaf_layout([v.aval for v in jaxpr.outvars[len(carry_vars) :]], float_dtype, "log")
    args, names = list(env_params), []
    for (shape, dtype, _), _v in zip(layout, carry_vars):
        size = int(np.prod(shape))
        elems = np.empty(size, dtype=object)
        for j in range(size):
            n = f"c{len(names)}"
            prog.kind[n] = _kind(dtype)
            names.append(n)
            elems[j] = n
        args.append(elems.reshape(shape))
    outs = _Scalarizer(prog).call(closed_jaxpr, args)
    flat = []
    for o, v in zip(outs, carry_vars):
        if tuple(o.shape) != tuple(v.aval.shape):
            raise NativeUnsupported("the loop body must map the carry to a carry of the same shapes")
    prog.n_params = count
    for o in outs:
        flat.extend(np.asarray(o, dtype=object).reshape(-1))
    return prog, names, flat, layout, log_layout


def scalar_kinds(layout):
    """The kind (``'f'``, ``'i'``, ``'b'``) of every scalar of the leaves of ``layout``, in order."""
    return [_kind(dtype) for shape, dtype, _ in layout for _ in range(int(np.prod(shape)))]
