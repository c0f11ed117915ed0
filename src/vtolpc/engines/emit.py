"""C++ source of a native kernel from a scalarised loop body (:func:`vtolpc.engines.scalarise.scalarize`).

:func:`emit` writes a kernel ``vtolpc_run`` that loads the carry of ``L`` vehicles, applies the
body ``n_iter`` times in registers and stores it back. GCC's vector extensions give one SIMD
instruction per scalar statement (``L`` lanes: the machine's width, see
:func:`vtolpc.engines.toolchain.kernel_target`); the vector math library of glibc (libmvec)
supplies ``tanh``, ``exp``, ``log``, ``sin`` and ``cos`` on AVX2 and AVX-512 where it links
(the generic path calls the scalar libm per lane). The run-time parameters ``p0, p1, ...`` (the non-zero float leaves of the controller
and the plant) are read from an array, so one kernel serves every gain with the same zero
pattern.
"""

from __future__ import annotations

import numpy as np

from vtolpc.engines import erfinv
from vtolpc.engines.scalarise import Program, live, scalar_kinds

__all__ = ["emit"]

_PRELUDE = r"""
#include <cmath>
#include <cstdint>
#include <cstring>
#if defined(__x86_64__) && defined(__SSE__)
#include <xmmintrin.h>
#endif
typedef @T@ T;
typedef @TI@ TI;
typedef @TU@ TU;
#define L @L@
typedef T V __attribute__((vector_size(sizeof(T) * L)));
typedef TI I __attribute__((vector_size(sizeof(TI) * L)));
typedef TU U __attribute__((vector_size(sizeof(TU) * L)));
typedef uint32_t W __attribute__((vector_size(sizeof(uint32_t) * L)));
static inline V vf(T x) { V r = {}; return r + x; }
static inline I vi(TI x) { I r = {}; return r + x; }
/* the scalar libm reads a subnormal argument bit by bit: flush it first, as the vector unit
   (denormals-are-zero) and XLA do */
static inline T s_daz(T x) { return std::fabs(x) < (T)@TINY@ ? x * (T)0 : x; }
#define LANEWISE1(name, fn) static inline V name(V a) { V r = {}; for (int l = 0; l < L; ++l) r[l] = fn(s_daz(a[l])); return r; }
#define LANEWISE2(name, fn) static inline V name(V a, V b) { V r = {}; for (int l = 0; l < L; ++l) r[l] = fn(s_daz(a[l]), s_daz(b[l])); return r; }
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
static inline V v_atan2(V a, V b) { V r = {}; for (int l = 0; l < L; ++l) r[l] = std::atan2(a[l], b[l]); return r; }
/* pow and atan2 read subnormals as they are, as XLA does (pow(nan, 5e-324) = nan, atan2(5e-324, 0) = pi/2) */
static inline V v_pow(V a, V b) { V r = {}; for (int l = 0; l < L; ++l) r[l] = std::pow(a[l], b[l]); return r; }
LANEWISE2(v_rem, std::fmod)
#if @MVEC@
extern "C" {
@MVEC_DECLS@
}
/* glibc's vector math, like the scalar libm, reads a subnormal argument as a number: flush it */
static inline V v_daz(V a) { return ((a < vf((T)@TINY@)) & (a > vf(-(T)@TINY@))) ? a * vf(0) : a; }
static inline V v_tanh(V a) { return @MV@v_tanh@S@(v_daz(a)); }
static inline V v_exp(V a) { return @MV@v_exp@S@(v_daz(a)); }
static inline V v_log(V a) { return @MV@v_log@S@(v_daz(a)); }
static inline V v_sin(V a) { return @MV@v_sin@S@(v_daz(a)); }
static inline V v_cos(V a) { return @MV@v_cos@S@(v_daz(a)); }
#else
LANEWISE1(v_tanh, std::tanh)
LANEWISE1(v_exp, std::exp)
LANEWISE1(v_log, std::log)
LANEWISE1(v_sin, std::sin)
LANEWISE1(v_cos, std::cos)
#endif
@ERFINV@
/* Threefry-2x32 with 20 rounds (Salmon, Moraes, Dror & Shaw, SC 2011), the hash of JAX's
   threefry2x32 primitive, on native 32-bit lanes: their addition wraps and a rotation is one
   instruction (vprold on AVX-512), where the integer lanes I would mask every sum to 32 bits */
#define TF_ROUND(r) a += b; b = (b << (r)) | (b >> (32 - (r))); b ^= a;
#define TF_ROUNDS(r0, r1, r2, r3) TF_ROUND(r0) TF_ROUND(r1) TF_ROUND(r2) TF_ROUND(r3)
static inline void v_threefry(I k0_, I k1_, I x0_, I x1_, I& y0, I& y1) {
  const W k0 = __builtin_convertvector(k0_, W), k1 = __builtin_convertvector(k1_, W);
  const W k2 = k0 ^ k1 ^ 0x1BD11BDAu;
  W a = __builtin_convertvector(x0_, W) + k0, b = __builtin_convertvector(x1_, W) + k1;
  TF_ROUNDS(13, 15, 26, 6) a += k1; b += k2 + 1u;
  TF_ROUNDS(17, 29, 16, 24) a += k2; b += k0 + 2u;
  TF_ROUNDS(13, 15, 26, 6) a += k0; b += k1 + 3u;
  TF_ROUNDS(17, 29, 16, 24) a += k1; b += k2 + 4u;
  TF_ROUNDS(13, 15, 26, 6) a += k2; b += k0 + 5u;
  y0 = __builtin_convertvector(a, I);
  y1 = __builtin_convertvector(b, I);
}
static inline V v_logistic(V a) { return vf(1) / (vf(1) + v_exp(-a)); }
/* a subnormal compares equal to zero (denormals-are-zero); a * 0 turns it into the signed zero XLA gives */
static inline V v_sign(V a) { return a > vf(0) ? vf(1) : (a < vf(0) ? vf(-1) : a * vf(0)); }
/* NaN-propagating, as XLA's max and min; of equal values the bitwise AND (max) or OR (min),
   so that max(-0, +0) = +0 and min(-0, +0) = -0 in either order */
static inline V v_max(V a, V b) { return (a != a) ? a : ((b != b) ? b : (a > b ? a : (b > a ? b : (V)((I)a & (I)b)))); }
static inline V v_min(V a, V b) { return (a != a) ? a : ((b != b) ? b : (a < b ? a : (b < a ? b : (V)((I)a | (I)b)))); }
"""

_KERNEL = r"""
extern "C" void vtolpc_run(T* fs, TI* is, long stride, long b0, long b1, long n_iter, T* flog, TI* ilog, const T* P) {
@PARAMS@
#if defined(__x86_64__) && defined(__SSE__)
  const unsigned int csr = _mm_getcsr();
  _mm_setcsr(csr | 0x8040); /* flush denormals to zero, as XLA does */
#endif
  for (long b = b0; b < b1; ++b) {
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


def emit(prog: Program, names, outputs, *, lanes: int, mvec: str | None, log_layout=()) -> str:
    """C++ source of the kernel ``vtolpc_run`` for a scalarised body (see :func:`vtolpc.engines.scalarise.scalarize`).

    ``vtolpc_run(fs, is, stride, b0, b1, n_iter, flog, ilog)`` runs SIMD blocks ``b0 .. b1 - 1``
    of ``L`` vehicles: the float and integer carry scalars are rows of ``fs`` and ``is`` (row
    length ``stride``), and iteration ``it`` writes its float and integer log scalars ``j`` at
    ``flog[(it * nf + j) * stride + b L]`` (and so for ``ilog``); ``P`` holds the run-time
    parameters ``p0, p1, ...``. Statements and parameters that no output needs are left out.

    ``lanes`` is ``L``; ``mvec`` the ISA letter of glibc's vector-function names (``"d"``: AVX2,
    ``_ZGVdN4v_tanh``; ``"e"``: AVX-512, ``_ZGVeN8v_tanh``), or ``None`` for the scalar libm.
    """
    f32 = prog.float_dtype == np.float32
    T, TI, TU = ("float", "int32_t", "uint32_t") if f32 else ("double", "int64_t", "uint64_t")
    fslot, islot = {}, {}
    for n in names:
        (fslot if prog.kind[n] == "f" else islot)[n] = len(fslot if prog.kind[n] == "f" else islot)
    load, store, assign, finals = [], [], [], []
    if fslot:
        load.append("    T* f = fs + b * L;")
    if islot:
        load.append("    TI* ii = is + b * L;")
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
    logs = outputs[len(names) :]
    kinds = scalar_kinds(log_layout)
    nlf = sum(k == "f" for k in kinds)
    nli = len(kinds) - nlf
    jf = ji = 0
    for e, kind in zip(logs, kinds):
        if kind == "f":
            finals.append(
                f"      {{ const V l_ = {prog.ref(e, kind)}; std::memcpy(flog + (it * {nlf} + {jf}) * stride + b * L, &l_, sizeof(V)); }}"
            )
            jf += 1
        else:
            val = f"({prog.ref(e, kind)} & vi(1))" if kind == "b" else prog.ref(e, kind)
            finals.append(
                f"      {{ const I l_ = {val}; std::memcpy(ilog + (it * {nli} + {ji}) * stride + b * L, &l_, sizeof(I)); }}"
            )
            ji += 1
    lines, used = live(prog.lines, "\n".join(finals))
    body = "\n".join("      " + s.replace("\n", "\n      ") for s in lines)
    params = "\n".join(f"  const V p{j} = vf(P[{j}]);" for j in range(prog.n_params) if f"p{j}" in used)
    suffix = "f" if f32 else ""
    mv = f"_ZGV{mvec}N{lanes}v_" if mvec else ""  # glibc's vector functions (libmvec), e.g. _ZGVdN8v_tanhf
    decls = "\n".join(f"V {mv}{fn}{suffix}(V);" for fn in ("tanh", "exp", "log", "sin", "cos")) if mvec else ""
    prelude = (
        _PRELUDE.replace("@T@", T)
        .replace("@TI@", TI)
        .replace("@TU@", TU)
        .replace("@L@", str(lanes))
        .replace("@TINY@", float.hex(float(np.finfo(prog.float_dtype).tiny)))
        .replace("@MVEC@", "1" if mvec else "0")
        .replace("@MVEC_DECLS@", decls)
        .replace("@MV@v_", mv)
        .replace("@S@", suffix)
        .replace("@ERFINV@", erfinv.source(prog.float_dtype))
    )
    kernel = (
        _KERNEL.replace("@LOAD@", "\n".join(load))
        .replace("@STORE@", "\n".join(store))
        .replace("@BODY@", body + "\n" + "\n".join(finals))
        .replace("@ASSIGN@", "\n".join(assign))
        .replace("@PARAMS@", params)
    )
    return prelude + kernel
