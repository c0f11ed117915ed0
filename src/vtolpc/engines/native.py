"""Native engine: a traced loop body compiled to SIMD C++ (``engine="native"``).

Used by the batched loop of ``vtolpc verify`` (:func:`vtolpc.sim.batch.batch_summaries`), by
:func:`vtolpc.simulate` (unperturbed runs, with per-step logs) and by
:func:`vtolpc.compile_feedback`.

XLA on the CPU runs the vmapped closed loop as a few dozen array kernels per step, each a pass
over memory that recomputes shared sub-expressions; about 1 us per vehicle-step on one core. The
loop body of one vehicle, however, is a straight-line program of some 3,000 scalar operations
(the eq. (6) feedback with its autodiff reference jet, four RK4 stages and the running
summaries) that fits in registers. This module compiles **that program** into C++ and runs it
over the batch, ``L`` vehicles per SIMD vector (8 in float32, 4 in float64 on AVX2):

1. the body is traced by JAX (``jax.make_jaxpr``), so autodiff, the plugged-in modules and the
   summaries are exactly those of the XLA loop: the native engine does not re-implement any of
   the mathematics, it only executes the jaxpr;
2. :func:`scalarize` evaluates the jaxpr symbolically, one C++ variable per array element
   (structural operations such as slices, broadcasts and stacks cost nothing; ``pjit``,
   ``custom_jvp_call`` and the RK stage ``scan`` are inlined; constants are folded, including
   the structural zeros of the tangents);
3. :func:`emit` writes a kernel that loads the carry of ``L`` vehicles, applies the body
   ``n_iter`` times in registers and stores it back; GCC's vector extensions give one SIMD
   instruction per scalar operation; the vector math library of glibc (libmvec) supplies
   ``tanh``, ``exp``, ``log``, ``sin``, ``cos`` where it exists;
   the parameters (the float leaves of the controller and the plant: gains, inertia, target)
   are read by the kernel at run time, exact zeros folded, so one kernel serves every gain
   with the same zero pattern (:func:`structure_key`);
4. :class:`NativeLoop` compiles it once with the system's C++ compiler (``$CXX``, else ``g++``
   or ``c++``) into a cache directory keyed by the source, and runs it through :mod:`ctypes`
   (which releases the GIL, so threads run chunks side by side).

Rounding differs from XLA's (FMA contraction, libmvec's ``tanh``), by a few units in the last
place per operation; tests compare the two engines. A body that uses a primitive this module
does not know (random-number generation, ``while`` loops, linear-algebra calls) raises
:class:`NativeUnsupported`, and :func:`vtolpc.sim.batch.batch_summaries` with ``engine="auto"``
then runs the XLA loop.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import itertools
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import jax
import jax.extend.core as jex
import numpy as np

__all__ = ["NativeUnsupported", "NativeLoop", "native_available", "scalarize", "emit", "cached_loop", "clear_loop_cache", "build_cache_disabled", "packed_call"]


class NativeUnsupported(Exception):
    """The loop body cannot be compiled natively (the reason is the message)."""


# ---------------------------------------------------------------------------------------------
# Symbolic evaluation of a jaxpr, one C++ variable per array element
# ---------------------------------------------------------------------------------------------
# An element is either a NumPy scalar (a constant, of the jaxpr variable's dtype) or a ``str``:
# the name of a C++ variable, whose kind ('f' float, 'i' integer, 'b' mask) is in ``_Program.kind``.

_UNARY_F = {  # primitive -> lane-wise C++ function (emitted in the prelude)
    "sqrt": "v_sqrt", "rsqrt": "v_rsqrt", "exp": "v_exp", "log": "v_log", "tanh": "v_tanh",
    "sin": "v_sin", "cos": "v_cos", "tan": "v_tan", "asin": "v_asin", "acos": "v_acos", "atan": "v_atan",
    "sinh": "v_sinh", "cosh": "v_cosh", "asinh": "v_asinh", "acosh": "v_acosh", "atanh": "v_atanh",
    "log1p": "v_log1p", "expm1": "v_expm1", "exp2": "v_exp2", "cbrt": "v_cbrt", "erf": "v_erf",
    "abs": "v_abs", "floor": "v_floor", "ceil": "v_ceil", "logistic": "v_logistic", "sign": "v_sign",
}
_NUMPY_UNARY = {
    "sqrt": np.sqrt, "rsqrt": lambda a: 1 / np.sqrt(a), "exp": np.exp, "log": np.log, "tanh": np.tanh,
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos, "atan": np.arctan,
    "sinh": np.sinh, "cosh": np.cosh, "asinh": np.arcsinh, "acosh": np.arccosh, "atanh": np.arctanh,
    "log1p": np.log1p, "expm1": np.expm1, "exp2": np.exp2, "cbrt": np.cbrt, "abs": np.abs, "floor": np.floor,
    "ceil": np.ceil, "logistic": lambda a: 1 / (1 + np.exp(-a)), "sign": np.sign, "neg": np.negative,
    "not": lambda a: np.logical_not(a) if a.dtype == bool else np.invert(a), "is_finite": np.isfinite,
    "square": np.square,
}
_BINARY = {  # primitive -> (C++ operator or function, NumPy function)
    "add": ("+", np.add), "add_any": ("+", np.add), "sub": ("-", np.subtract), "mul": ("*", np.multiply),
    "div": ("/", None), "max": ("v_max", np.maximum), "min": ("v_min", np.minimum),
    "and": ("&", None), "or": ("|", None), "xor": ("^", None),
    "eq": ("==", np.equal), "ne": ("!=", np.not_equal), "lt": ("<", np.less), "le": ("<=", np.less_equal),
    "gt": (">", np.greater), "ge": (">=", np.greater_equal),
    "atan2": ("v_atan2", np.arctan2), "pow": ("v_pow", np.power), "rem": ("v_rem", None),
}
_COMPARISONS = {"eq", "ne", "lt", "le", "gt", "ge"}
_MAX_UNROLL = 64  # longest scan that is unrolled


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


class _Program:
    """The straight-line program being built: statements, the kind of each variable."""

    def __init__(self, float_dtype):
        self.float_dtype = np.dtype(float_dtype)
        self.lines: list[str] = []
        self.kind: dict[str, str] = {}
        self.count = 0
        self.n_params = 0

    def new(self, expr: str, kind: str) -> str:
        name = f"t{self.count}"
        self.count += 1
        ctype = "V" if kind == "f" else "I"
        self.lines.append(f"const {ctype} {name} = {expr};")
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
        return f"vi({int(c)})"

    def ref(self, a, kind: str) -> str:
        return a if _is_sym(a) else self.lit(a, kind)


def _const(value, dtype):
    return np.asarray(value, dtype=dtype)[()]


class _Scalarizer:
    def __init__(self, prog: _Program):
        self.p = prog

    # -- elementwise --------------------------------------------------------------------------
    def unary(self, name, a, out_dtype, params):
        p = self.p
        kind = _kind(out_dtype)
        if not _is_sym(a):
            if name == "integer_pow":
                return _const(np.power(a, params["y"]), out_dtype)
            if name == "round":
                return _const(np.round(a) if params.get("rounding_method", 0) == 1 else np.trunc(a + np.copysign(0.5, a)), out_dtype)
            if name == "convert_element_type":
                return _const(a, out_dtype)
            return _const(_NUMPY_UNARY[name](np.asarray(a)), out_dtype)
        in_kind = p.kind[a]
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
                if name == "abs":
                    return p.new(f"({a} < vi(0) ? -{a} : {a})", kind)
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
        sq = self.p.new(f"{half} * {half}", kind)
        return self.p.new(f"{sq} * {a}", kind) if y % 2 else sq

    def convert(self, a, in_kind, out_dtype):
        p = self.p
        out_kind = _kind(out_dtype)
        if out_kind == "f" and np.dtype(out_dtype) != p.float_dtype:
            raise NativeUnsupported(f"a {np.dtype(out_dtype)} value in a {p.float_dtype} loop")
        if in_kind == out_kind:
            return a
        if out_kind == "b":
            zero = "vf(0)" if in_kind == "f" else "vi(0)"
            return p.new(f"({a} != {zero})", "b")
        if in_kind == "b":
            return p.new(f"({a} ? vf(1) : vf(0))" if out_kind == "f" else f"({a} & vi(1))", out_kind)
        return p.new(f"__builtin_convertvector({a}, {'V' if out_kind == 'f' else 'I'})", out_kind)

    def binary(self, name, a, b, out_dtype):
        p = self.p
        kind = _kind(out_dtype)
        sa, sb = _is_sym(a), _is_sym(b)
        if not sa and not sb:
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
        op = _BINARY[name][0]
        ra, rb = p.ref(a, in_kind), p.ref(b, in_kind)
        if op.startswith("v_"):
            if in_kind != "f":
                if name in ("max", "min"):
                    cmp = ">" if name == "max" else "<"
                    return p.new(f"({ra} {cmp} {rb} ? {ra} : {rb})", kind)
                if name == "rem":
                    return p.new(f"({ra} % {rb})", kind)
                raise NativeUnsupported(f"{name} of integers")
            return p.new(f"{op}({ra}, {rb})", kind)
        return p.new(f"({ra} {op} {rb})", "b" if name in _COMPARISONS else kind)

    def select(self, pred, cases, out_dtype):
        p = self.p
        kind = _kind(out_dtype)
        if len(cases) == 1:
            return cases[0]
        if not _is_sym(pred):
            return cases[int(pred)]
        if all((_is_sym(c) and c == cases[0]) or (not _is_sym(c) and not _is_sym(cases[0]) and c == cases[0]) for c in cases):
            return cases[0]
        if p.kind[pred] == "b":
            return p.new(f"({pred} ? {p.ref(cases[1], kind)} : {p.ref(cases[0], kind)})", kind)
        r = cases[0]
        for i in range(1, len(cases)):
            r = p.new(f"(({pred} == vi({i})) ? {p.ref(cases[i], kind)} : {p.ref(r, kind)})", kind)
        return r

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
                o = np.asarray(o, dtype=object).reshape(v.aval.shape)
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
        if name in ("pjit", "jit", "closed_call", "core_call", "custom_jvp_call", "custom_vjp_call",
                    "custom_vjp_call_jaxpr", "remat", "checkpoint", "custom_lin"):
            sub = prm.get("jaxpr") or prm.get("call_jaxpr") or prm.get("fun_jaxpr")
            if sub is None:
                raise NativeUnsupported(f"primitive {name}")
            if hasattr(sub, "consts"):
                return self.call(sub, ins[: len(sub.jaxpr.invars)] if name.startswith("custom") else ins)
            return self.run(sub, [], ins)
        if name in _BINARY:
            a, b = ins
            return [_elementwise(lambda x, y: self.binary(name, x, y, out_dtype), shape, a, b)]
        if name in _UNARY_F or name in ("neg", "not", "is_finite", "integer_pow", "round", "convert_element_type", "square"):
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
            return [ins[0].reshape(prm["new_sizes"])]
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
            op = {"reduce_sum": "add", "reduce_max": "max", "reduce_min": "min", "reduce_prod": "mul",
                  "reduce_and": "and", "reduce_or": "or"}[name]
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
                _elementwise(lambda pr, *cs, dt=o.aval.dtype: self.select(pr, cs, dt), o.aval.shape,
                             np.broadcast_to(idx, o.aval.shape), *[r[j] for r in results])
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
        bind = lambda op, *rest: np.asarray(eqn.primitive.bind(jax.numpy.asarray(op), jax.numpy.asarray(idx), *map(jax.numpy.asarray, rest), **eqn.params))  # noqa: E731
        out_dtype = eqn.outvars[0].aval.dtype
        n = operand.size
        flat = operand.reshape(-1)
        if name == "gather":
            ids = bind(np.arange(n, dtype=np.float64).reshape(operand.shape))
            if not np.all(np.isfinite(ids)):
                raise NativeUnsupported("gather out of bounds (a fill value)")
            return flat[ids.astype(np.int64)].reshape(ids.shape)
        updates = ins[2]
        m = updates.size
        if name == "scatter":
            ids = bind(np.arange(n, dtype=np.float64).reshape(operand.shape), np.arange(n, n + m, dtype=np.float64).reshape(updates.shape))
            src = np.concatenate([flat, updates.reshape(-1)])
            return src[ids.astype(np.int64)].reshape(operand.shape)
        out = operand.copy().reshape(-1)
        zero = np.zeros(operand.shape, np.float64)
        for j in range(m):
            one_hot = np.zeros(m, np.float64)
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
            bi, li, ri = idx[:nb], idx[nb: nb + nlf], idx[nb + nlf:]
            acc = None
            for k in range(csize):
                t = self.binary("mul", A[bi + li + (k,)], B[bi + ri + (k,)], out_dtype)
                acc = t if acc is None else self.binary("add", acc, t, out_dtype)
            out[idx] = acc if acc is not None else _const(0, out_dtype)
        return out

    def scan(self, prm, ins):
        length = prm["length"]
        if length > _MAX_UNROLL:
            raise NativeUnsupported(f"a scan of length {length} (> {_MAX_UNROLL}) inside the loop body")
        nc, ncarry = prm["num_consts"], prm["num_carry"]
        consts, carry, xs = ins[:nc], ins[nc: nc + ncarry], ins[nc + ncarry:]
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
        layout.append((tuple(a.shape), np.dtype(a.dtype), count))
        count += int(np.prod(a.shape))
    return layout


def scalarize(closed_jaxpr, float_dtype, params=()):
    """Scalarise a loop body ``carry -> (carry, logs)``: a closed jaxpr whose first outputs match
    its inputs (the new carry) and whose other outputs, if any, are logged at every iteration.

    Returns ``(program, carry_names, outputs, layout, log_layout)``: the statements, the C++ names
    of the carry's scalars (``c0, c1, ...``), the element (a name or a constant) of each output
    scalar (the carry's, then the logs'), and for each carry leaf and each log leaf
    ``(shape, dtype, first index)``.

    ``params`` are the values of the jaxpr's first inputs (the parameters: gains, inertia, ...),
    which are not part of the carry. A float parameter is read by the kernel at run time (C++
    ``p0, p1, ...``, from :func:`param_vector`), except an exact zero, which is folded (a diagonal
    gain's zeros cost nothing); integer and boolean parameters are folded. So one kernel serves
    every value of the gains with the same zero pattern (:func:`structure_key`).
    """
    prog = _Program(float_dtype)
    jaxpr = closed_jaxpr.jaxpr
    n_par = len(params)
    env_params = []
    count = 0
    for v, value in zip(jaxpr.invars[:n_par], params):
        arr = np.asarray(value, dtype=v.aval.dtype)
        elems = np.empty(arr.size, dtype=object)
        for j, x in enumerate(arr.reshape(-1)):
            if arr.dtype == prog.float_dtype and x != 0:
                name = f"p{count}"
                count += 1
                prog.kind[name] = "f"
                elems[j] = name
            else:
                elems[j] = x
        env_params.append(elems.reshape(arr.shape))
    carry_vars = jaxpr.invars[n_par:]
    layout = _leaf_layout([v.aval for v in carry_vars], float_dtype, "carry")
    log_layout = _leaf_layout([v.aval for v in jaxpr.outvars[len(carry_vars):]], float_dtype, "log")
    args, names = list(env_params), []
    for (shape, dtype, _), v in zip(layout, carry_vars):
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


# ---------------------------------------------------------------------------------------------
# C++ source
# ---------------------------------------------------------------------------------------------

_PRELUDE = r"""
#include <cmath>
#include <cstdint>
#include <cstring>
#if defined(__x86_64__) && defined(__SSE__)
#include <xmmintrin.h>
#endif
typedef @T@ T;
typedef @TI@ TI;
#define L @L@
typedef T V __attribute__((vector_size(sizeof(T) * L)));
typedef TI I __attribute__((vector_size(sizeof(TI) * L)));
static inline V vf(T x) { V r = {}; return r + x; }
static inline I vi(TI x) { I r = {}; return r + x; }
#define LANEWISE1(name, fn) static inline V name(V a) { V r; for (int l = 0; l < L; ++l) r[l] = fn(a[l]); return r; }
#define LANEWISE2(name, fn) static inline V name(V a, V b) { V r; for (int l = 0; l < L; ++l) r[l] = fn(a[l], b[l]); return r; }
LANEWISE1(v_sqrt, std::sqrt)
static inline V v_rsqrt(V a) { return vf(1) / v_sqrt(a); }
LANEWISE1(v_abs, std::fabs)
LANEWISE1(v_floor, std::floor)
LANEWISE1(v_ceil, std::ceil)
LANEWISE1(v_round, std::round)
LANEWISE1(v_rint, std::nearbyint)
LANEWISE1(v_tan, std::tan)
LANEWISE1(v_asin, std::asin)
LANEWISE1(v_acos, std::acos)
LANEWISE1(v_atan, std::atan)
LANEWISE1(v_sinh, std::sinh)
LANEWISE1(v_cosh, std::cosh)
LANEWISE1(v_asinh, std::asinh)
LANEWISE1(v_acosh, std::acosh)
LANEWISE1(v_atanh, std::atanh)
LANEWISE1(v_log1p, std::log1p)
LANEWISE1(v_expm1, std::expm1)
LANEWISE1(v_exp2, std::exp2)
LANEWISE1(v_cbrt, std::cbrt)
LANEWISE1(v_erf, std::erf)
LANEWISE2(v_atan2, std::atan2)
LANEWISE2(v_pow, std::pow)
LANEWISE2(v_rem, std::fmod)
#if @MVEC@
extern "C" {
@MVEC_DECLS@
}
static inline V v_tanh(V a) { return @MV@v_tanh@S@(a); }
static inline V v_exp(V a) { return @MV@v_exp@S@(a); }
static inline V v_log(V a) { return @MV@v_log@S@(a); }
static inline V v_sin(V a) { return @MV@v_sin@S@(a); }
static inline V v_cos(V a) { return @MV@v_cos@S@(a); }
#else
LANEWISE1(v_tanh, std::tanh)
LANEWISE1(v_exp, std::exp)
LANEWISE1(v_log, std::log)
LANEWISE1(v_sin, std::sin)
LANEWISE1(v_cos, std::cos)
#endif
static inline V v_logistic(V a) { return vf(1) / (vf(1) + v_exp(-a)); }
static inline V v_sign(V a) { return a > vf(0) ? vf(1) : (a < vf(0) ? vf(-1) : a); }
/* NaN-propagating, as XLA's max and min */
static inline V v_max(V a, V b) { return (a != a) ? a : ((b != b) ? b : (a > b ? a : b)); }
static inline V v_min(V a, V b) { return (a != a) ? a : ((b != b) ? b : (a < b ? a : b)); }
"""

_KERNEL = r"""
extern "C" void vtolpc_run(T* fs, TI* is, long stride, long b0, long b1, long n_iter, T* flog, TI* ilog, const T* P) {
@PARAMS@
#if defined(__x86_64__) && defined(__SSE__)
  const unsigned int csr = _mm_getcsr();
  _mm_setcsr(csr | 0x8040); /* flush denormals to zero, as XLA does */
#endif
  for (long b = b0; b < b1; ++b) {
    T* f = fs + b * L;
    TI* ii = is + b * L;
@LOAD@
    for (long it = 0; it < n_iter; ++it) {
@BODY@
@ASSIGN@
    }
@STORE@
  }
#if defined(__x86_64__) && defined(__SSE__)
  _mm_setcsr(csr);
#endif
}
"""


def emit(prog: _Program, names, outputs, *, lanes: int, mvec: bool, log_layout=()) -> str:
    """C++ source of the kernel ``vtolpc_run`` for a scalarised body (see :func:`scalarize`).

    ``vtolpc_run(fs, is, stride, b0, b1, n_iter, flog, ilog)`` runs SIMD blocks ``b0 .. b1 - 1``
    of ``L`` vehicles: the float and integer carry scalars are rows of ``fs`` and ``is`` (row
    length ``stride``), and iteration ``it`` writes its float and integer log scalars ``j`` at
    ``flog[(it * nf + j) * stride + b L]`` (and so for ``ilog``); ``P`` holds the run-time
    parameters ``p0, p1, ...``.
    """
    f32 = prog.float_dtype == np.float32
    T, TI = ("float", "int32_t") if f32 else ("double", "int64_t")
    fslot, islot = {}, {}
    for n in names:
        (fslot if prog.kind[n] == "f" else islot)[n] = len(fslot if prog.kind[n] == "f" else islot)
    load, store, assign, finals = [], [], [], []
    for n in names:
        kind = prog.kind[n]
        if kind == "f":
            load.append(f"    V {n}; std::memcpy(&{n}, f + {fslot[n]} * stride, sizeof(V));")
            store.append(f"    std::memcpy(f + {fslot[n]} * stride, &{n}, sizeof(V));")
        else:
            load.append(f"    I {n}; std::memcpy(&{n}, ii + {islot[n]} * stride, sizeof(I));")
            if kind == "b":
                load.append(f"    {n} = ({n} != vi(0));")
                store.append(f"    {{ I s_ = {n} & vi(1); std::memcpy(ii + {islot[n]} * stride, &s_, sizeof(I)); }}")
            else:
                store.append(f"    std::memcpy(ii + {islot[n]} * stride, &{n}, sizeof(I));")
    for j, (n, o) in enumerate(zip(names, outputs)):
        ctype = "V" if prog.kind[n] == "f" else "I"
        finals.append(f"      const {ctype} o{j} = {prog.ref(o, prog.kind[n])};")
        assign.append(f"      {n} = o{j};")
    logs = outputs[len(names):]
    kinds = _scalar_kinds(log_layout)
    nlf = sum(k == "f" for k in kinds)
    nli = len(kinds) - nlf
    jf = ji = 0
    for e, kind in zip(logs, kinds):
        if kind == "f":
            finals.append(f"      {{ const V l_ = {prog.ref(e, kind)}; std::memcpy(flog + (it * {nlf} + {jf}) * stride + b * L, &l_, sizeof(V)); }}")
            jf += 1
        else:
            val = f"({prog.ref(e, kind)} & vi(1))" if kind == "b" else prog.ref(e, kind)
            finals.append(f"      {{ const I l_ = {val}; std::memcpy(ilog + (it * {nli} + {ji}) * stride + b * L, &l_, sizeof(I)); }}")
            ji += 1
    body = "\n".join("      " + s for s in prog.lines)
    params = "\n".join(f"  const V p{j} = vf(P[{j}]);" for j in range(prog.n_params))
    suffix = "f" if f32 else ""
    mv = f"_ZGVdN{lanes}v_"  # glibc's AVX2 vector functions (libmvec), e.g. _ZGVdN8v_tanhf
    decls = "\n".join(f"V {mv}{fn}{suffix}(V);" for fn in ("tanh", "exp", "log", "sin", "cos"))
    prelude = (
        _PRELUDE.replace("@T@", T).replace("@TI@", TI).replace("@L@", str(lanes)).replace("@MVEC@", "1" if mvec else "0")
        .replace("@MVEC_DECLS@", decls).replace("@MV@v_", mv).replace("@S@", suffix)
    )
    kernel = (
        _KERNEL.replace("@LOAD@", "\n".join(load)).replace("@STORE@", "\n".join(store))
        .replace("@BODY@", body + "\n" + "\n".join(finals)).replace("@ASSIGN@", "\n".join(assign))
        .replace("@PARAMS@", params)
    )
    return prelude + kernel


# ---------------------------------------------------------------------------------------------
# Compiling and running
# ---------------------------------------------------------------------------------------------

_CXXFLAGS = ("-O2", "-std=c++17", "-shared", "-fPIC", "-fno-math-errno", "-march=native", "-w")
_lock = threading.Lock()
_toolchain: dict = {}


def _compiler() -> str | None:
    for cand in (os.environ.get("CXX", ""), "g++", "c++", "clang++"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    return None


def _cache_root() -> Path:
    from vtolpc.cache import native_cache_dir

    root = native_cache_dir()
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError:  # an unwritable cache: build in a fresh temporary directory instead
        root = Path(tempfile.mkdtemp(prefix="vtolpc-native-"))
    return root


def _cpu_signature() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    return hashlib.sha256(line.encode()).hexdigest()[:16]
    except OSError:  # pragma: no cover - not Linux
        pass
    import platform

    return platform.processor() or platform.machine()


_DISK_CACHE = [True]


@contextlib.contextmanager
def build_cache_disabled():
    """Build kernels afresh (not from the disk cache) inside this context (``vtolpc bench``'s cold compile)."""
    _DISK_CACHE[0] = False
    try:
        yield
    finally:
        _DISK_CACHE[0] = True


def _build(source: str, out: Path, extra=()) -> tuple[bool, str]:
    cxx = _compiler()
    if cxx is None:
        return False, "no C++ compiler found (set $CXX, or install g++)"
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "k.cpp"
        src.write_text(source)
        lib = Path(tmp) / "k.so"
        r = subprocess.run([cxx, *_CXXFLAGS, str(src), "-o", str(lib), *extra], capture_output=True, text=True)
        if r.returncode != 0:
            return False, r.stderr[-2000:]
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp_out = out.with_name(out.name + f".{os.getpid()}.{threading.get_ident()}.tmp")
        shutil.copyfile(lib, tmp_out)
        os.replace(tmp_out, out)
    return True, ""


def _toolchain_info() -> dict:
    """Compiler, and whether glibc's AVX2 vector math (libmvec) links; probed once per process."""
    with _lock:
        if _toolchain:
            return _toolchain
        cxx = _compiler()
        info = {"cxx": cxx, "mvec": False, "ok": False, "why": ""}
        if cxx is None:
            info["why"] = "no C++ compiler found (set $CXX, or install g++)"
        else:
            with tempfile.TemporaryDirectory() as tmp:
                ok, why = _build("extern \"C\" int vtolpc_probe() { return 1; }\n", Path(tmp) / "p.so")
                info["ok"], info["why"] = ok, why
                if ok:
                    probe = (
                        "#ifndef __AVX2__\n#error no AVX2\n#endif\n"
                        "typedef float V __attribute__((vector_size(32)));\n"
                        "extern \"C\" V _ZGVdN8v_tanhf(V);\n"
                        "extern \"C\" float vtolpc_probe(float x) { V v = {x}; return _ZGVdN8v_tanhf(v)[0]; }\n"
                    )
                    ok2, _ = _build(probe, Path(tmp) / "m.so", ("-lmvec",))
                    if ok2:
                        try:
                            lib = ctypes.CDLL(str(Path(tmp) / "m.so"))
                            lib.vtolpc_probe.restype = ctypes.c_float
                            lib.vtolpc_probe.argtypes = [ctypes.c_float]
                            info["mvec"] = abs(lib.vtolpc_probe(0.5) - np.tanh(0.5)) < 1e-6
                        except OSError:
                            info["mvec"] = False
        _toolchain.update(info)
        return _toolchain


def native_available() -> tuple[bool, str]:
    """Whether the native engine can compile here, and if not why."""
    info = _toolchain_info()
    return bool(info["ok"]), info["why"]


class NativeLoop:
    """A loop body ``carry -> carry`` (one vehicle) compiled to a SIMD kernel over a batch.

    Parameters
    ----------
    body : callable
        Pure function of a pytree ``carry`` returning a pytree of the same structure, shapes and
        dtypes (the body of the ``lax.scan`` of one sample).
    carry : pytree
        An example carry of **one** vehicle (only shapes and dtypes are used).
    float_dtype : ``numpy.float32`` or ``numpy.float64``, the floating-point type of the loop.

    Raises
    ------
    NativeUnsupported
        If the body uses a primitive the scalariser does not know, or no compiler works.
    """

    def __init__(self, body, carry, float_dtype, *, logged: bool = False, params=None):
        ok, why = native_available()
        if not ok:  # before tracing: nothing to build with
            raise NativeUnsupported(why)
        self.float_dtype = np.dtype(float_dtype)
        self.logged = bool(logged)
        self.has_params = params is not None
        param_leaves, self.param_treedef = jax.tree_util.tree_flatten(params if self.has_params else ())
        param_leaves = [np.asarray(a) for a in param_leaves]
        self.param_key = structure_key(params, self.float_dtype) if self.has_params else None
        leaves, self.treedef = jax.tree_util.tree_flatten(carry)
        self.log_treedef = None
        n_par = len(param_leaves)

        def flat(*xs):
            c = jax.tree_util.tree_unflatten(self.treedef, list(xs[n_par:]))
            if self.has_params:
                new = body(jax.tree_util.tree_unflatten(self.param_treedef, list(xs[:n_par])), c)
            else:
                new = body(c)
            new, logs = new if self.logged else (new, ())
            new_leaves, new_def = jax.tree_util.tree_flatten(new)
            if new_def != self.treedef:
                raise NativeUnsupported("the loop body must return a carry of the same structure")
            log_leaves, self.log_treedef = jax.tree_util.tree_flatten(logs)
            return new_leaves + log_leaves

        closed = jax.make_jaxpr(flat)(*param_leaves, *leaves)
        prog, names, outputs, self.layout, self.log_layout = scalarize(closed, self.float_dtype, param_leaves)
        self.n_params = prog.n_params
        self._slots = _slots(_scalar_kinds(self.layout))
        self._log_slots = _slots(_scalar_kinds(self.log_layout))
        self.lanes = 8 if self.float_dtype == np.float32 else 4
        self.n_ops = len(prog.lines)
        self.mvec = bool(_toolchain_info()["mvec"])
        self.source = emit(prog, names, outputs, lanes=self.lanes, mvec=self.mvec, log_layout=self.log_layout)
        key = hashlib.sha256(
            "\n".join([self.source, " ".join(_CXXFLAGS), str(_toolchain_info()["cxx"]), _cpu_signature()]).encode()
        ).hexdigest()[:24]
        path = _cache_root() / f"loop-{key}.so"
        if not _DISK_CACHE[0]:
            path = Path(tempfile.mkdtemp(prefix="vtolpc-cold-")) / path.name
        if not path.exists():
            ok, why = _build(self.source, path, ("-lmvec",) if self.mvec else ())
            if not ok:
                raise NativeUnsupported(f"the C++ compiler failed: {why}")
        self.path = path
        self._lib = ctypes.CDLL(str(path))
        fn = self._lib.vtolpc_run
        fn.restype = None
        fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_long, ctypes.c_long,
                       ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self._fn = fn
        self._int = np.int32 if self.float_dtype == np.float32 else np.int64

    def __call__(self, carry, n_iter: int, *, threads: int = 1, params=None):
        """Apply the body ``n_iter`` times to every vehicle of a batched ``carry`` (leading axis).

        ``params``: the parameters (for a loop built with ``params``), any values with the
        structure and zero pattern of those it was built with. Returns the new carry, and with
        ``logged=True`` also the logs, each leaf of shape ``(B, n_iter) + shape`` (as ``vmap`` of
        a ``lax.scan`` stacks them).
        """
        if self.has_params:
            if params is None or structure_key(params, self.float_dtype) != self.param_key:
                raise ValueError("this native loop was built for parameters of another structure or zero pattern")
            P = param_vector(params, self.float_dtype)
        else:
            P = np.zeros(1, self.float_dtype)
        assert P.size >= self.n_params
        leaves = [np.asarray(a) for a in jax.tree_util.tree_leaves(carry)]
        B = leaves[0].shape[0]
        L = self.lanes
        Bp = max(L, -(-B // L) * L)
        slots = self._slots
        nf = sum(k == "f" for k, _ in slots)
        fs = np.empty((max(nf, 1), Bp), self.float_dtype)
        iis = np.empty((max(len(slots) - nf, 1), Bp), self._int)
        pad = np.minimum(np.arange(Bp), B - 1)  # padded lanes repeat the last vehicle
        for a, (shape, dtype, start) in zip(leaves, self.layout):
            cols = a.reshape(B, -1)[pad]
            for j in range(cols.shape[1]):
                kind, s = slots[start + j]
                (fs if kind == "f" else iis)[s] = cols[:, j]
        log_slots = self._log_slots
        nlf = sum(k == "f" for k, _ in log_slots)
        n_iter = int(n_iter)
        flog = np.empty((n_iter, max(nlf, 1), Bp) if self.logged else (1, 1, 1), self.float_dtype)
        ilog = np.empty((n_iter, max(len(log_slots) - nlf, 1), Bp) if self.logged else (1, 1, 1), self._int)
        nb = Bp // L
        threads = max(1, min(int(threads), nb))
        edges = np.linspace(0, nb, threads + 1).astype(int)
        calls = [
            (fs.ctypes.data, iis.ctypes.data, Bp, int(edges[i]), int(edges[i + 1]), n_iter, flog.ctypes.data, ilog.ctypes.data,
             P.ctypes.data)
            for i in range(threads)
        ]
        if threads == 1:
            self._fn(*calls[0])
        else:
            ts = [threading.Thread(target=self._fn, args=c) for c in calls]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
        out = jax.tree_util.tree_unflatten(self.treedef, _unpack(self.layout, slots, (fs, iis), B, ()))
        if not self.logged:
            return out
        logs = _unpack(self.log_layout, log_slots, (flog, ilog), B, (n_iter,))
        return out, jax.tree_util.tree_unflatten(self.log_treedef, logs)


def packed_call(loop: "NativeLoop", params=None):
    """A fast ``f(column) -> column`` over one iteration of ``loop`` for **one** vehicle whose carry
    is all floats: the first ``len(column)`` scalars of the carry in (in leaf order; the rest keep
    what the last call left), the new carry's scalars out.

    For calling a compiled feedback from Python (:func:`vtolpc.compile_feedback`): the buffers
    are allocated once, so a call is a copy in, the kernel, a copy out (microseconds). Calls are
    serialised by a lock (the buffers are shared).
    """
    kinds = _scalar_kinds(loop.layout)
    if any(k != "f" for k in kinds) or loop.logged:
        raise NativeUnsupported("packed_call needs an all-float carry and no logs")
    if loop.has_params and structure_key(params, loop.float_dtype) != loop.param_key:
        raise ValueError("this native loop was built for parameters of another structure or zero pattern")
    L = loop.lanes
    fs = np.zeros((len(kinds), L), loop.float_dtype)
    spare = np.zeros((1, 1, 1), loop._int)
    flog = np.zeros((1, 1, 1), loop.float_dtype)
    P = param_vector(params, loop.float_dtype) if loop.has_params else np.zeros(1, loop.float_dtype)
    args = (fs.ctypes.data, spare.ctypes.data, L, 0, 1, 1, flog.ctypes.data, spare.ctypes.data, P.ctypes.data)
    fn, lock = loop._fn, threading.Lock()

    def call(column):
        with lock:
            column = np.asarray(column, loop.float_dtype)
            fs[: column.size] = column[:, None]
            fn(*args)
            return fs[:, 0].copy()

    call.buffers = (fs, spare, flog, P)  # alive as long as the callable
    return call


def structure_key(params, float_dtype):
    """What a kernel built for ``params`` depends on: the pytree structure, each leaf's shape and
    dtype, where its floats of the loop's type are exactly zero (folded), and the values of its
    other leaves (integers, booleans, floats of another type: folded); not the other float
    values, which the kernel reads at run time."""
    leaves, treedef = jax.tree_util.tree_flatten(params)
    parts = [str(treedef)]
    for a in leaves:
        a = np.asarray(a)
        if a.dtype == np.dtype(float_dtype):
            parts.append((a.shape, a.dtype.str, np.packbits(a.reshape(-1) == 0).tobytes()))
        else:
            parts.append((a.shape, a.dtype.str, a.tobytes()))
    return tuple(parts)


def param_vector(params, float_dtype):
    """The run-time parameters ``p0, p1, ...`` of :func:`scalarize`: the non-zero floats of the
    leaves, in order."""
    vals = [np.asarray(a).reshape(-1) for a in jax.tree_util.tree_leaves(params)
            if np.asarray(a).dtype == np.dtype(float_dtype)]
    flat = np.concatenate(vals) if vals else np.zeros(0, float_dtype)
    flat = flat[flat != 0]
    return np.ascontiguousarray(flat if flat.size else np.zeros(1, float_dtype))


def _scalar_kinds(layout):
    """The kind of every scalar of the leaves of ``layout``, in order."""
    return [_kind(dtype) for shape, dtype, _ in layout for _ in range(int(np.prod(shape)))]


def _slots(kinds):
    """``(kind, row)`` of each scalar: floats and integers (and masks) numbered separately."""
    out, nf, ni = [], 0, 0
    for k in kinds:
        if k == "f":
            out.append(("f", nf))
            nf += 1
        else:
            out.append(("i", ni))
            ni += 1
    return out


def _unpack(layout, slots, buffers, B, lead):
    """Leaves of shape ``(B,) + lead + shape`` from the rows of the kernel's buffers (``lead``:
    the iteration axis of the logs, which comes first in the buffers)."""
    fbuf, ibuf = buffers
    leaves = []
    for shape, dtype, start in layout:
        size = int(np.prod(shape))
        cols = np.empty((B,) + lead + (size,), dtype)
        for j in range(size):
            kind, s = slots[start + j]
            rows = (fbuf if kind == "f" else ibuf)[..., s, :B]  # lead + (B,)
            cols[..., j] = np.moveaxis(rows, -1, 0)
        leaves.append(cols.reshape((B,) + lead + shape))
    return leaves


# ---------------------------------------------------------------------------------------------
# One compiled loop per controller and settings, shared by calls and threads
# ---------------------------------------------------------------------------------------------
_LOOPS: dict = {}  # key -> (NativeLoop or the NativeUnsupported it raised, objects the key's ids name)
_LOOPS_LOCK = threading.Lock()
_KEY_LOCKS: dict = {}
_LOOP_CACHE_SIZE = 16


def _unwrap(loop):
    if isinstance(loop, Exception):
        raise loop
    return loop


def cached_loop(key, keep, build):
    """The loop ``build()`` makes for ``key``, built once (also when threads ask at once).

    ``key`` may hold ``id()`` of objects: ``keep`` (those objects) is stored with the entry so the
    ids cannot be reused while it lives. A :class:`NativeUnsupported` from ``build`` is cached
    too, so the next chunk of a run does not trace the body again only to fail again.
    """
    with _LOOPS_LOCK:
        hit = _LOOPS.get(key)
        if hit is not None:
            return _unwrap(hit[0])
        lock = _KEY_LOCKS.setdefault(key, threading.Lock())
    with lock:
        with _LOOPS_LOCK:
            hit = _LOOPS.get(key)
        if hit is not None:
            return _unwrap(hit[0])
        try:
            loop = build()
        except NativeUnsupported as e:
            loop = e
        with _LOOPS_LOCK:
            while len(_LOOPS) >= _LOOP_CACHE_SIZE:
                _LOOPS.pop(next(iter(_LOOPS)))
            _LOOPS[key] = (loop, keep)
            _KEY_LOCKS.pop(key, None)
    return _unwrap(loop)


def clear_loop_cache() -> None:
    """Forget the compiled loops of this process (the disk cache stays)."""
    with _LOOPS_LOCK:
        _LOOPS.clear()
