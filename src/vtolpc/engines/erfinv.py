"""``erf_inv`` as XLA computes it on the CPU, written as C++ over the kernel's SIMD lanes.

XLA does not call a library for ``erf_inv``: it expands the operation (``chlo.erf_inv``) into
M. Giles' polynomial approximation ("Approximating the erfinv function", GPU Computing Gems Jade
Edition, 2011) in ``w = -log1p(-y^2)``:

* float64: three polynomials, of degree 22 for ``w < 6.25`` (in ``w - 3.125``), 18 for
  ``w < 16`` and 16 beyond (in ``sqrt(w) - 3.25`` and ``sqrt(w) - 5``);
* float32: two of degree 8, for ``w < 5`` (in ``w - 2.5``) and beyond (in ``sqrt(w) - 3``);

then ``erf_inv(y) = y p(w)``, with ``erf_inv(+-1) = +-inf``. Its ``log1p`` is XLA's too: the
rational approximation ``x + (x^3 P(x) / Q(x) - x^2 / 2)`` below ``|x| = sqrt(2) - 1`` (the
Cephes coefficients), else ``log(1 + x)``, where ``log`` is the C library's in float64 and XLA's
own polynomial in float32 (a Cephes ``logf``: exponent and mantissa in ``[sqrt(1/2), sqrt(2))``,
a degree-8 polynomial, the exponent times ``ln 2`` in two parts).

:func:`source` writes these as the same operations in the same order, every branch computed on
every lane and chosen by a select, so that a normal draw costs a few dozen vector instructions
and no per-lane call except float64's ``log``. The one freedom left to a compiler is which
multiply-add it fuses into an FMA: the kernel is built with contraction on, and where XLA's code
fuses the other product of a sum ``a b + c d`` the source hides one product behind
``v_opaque``. The result is XLA's, bit for bit, on a CPU with FMA (the AVX2 and AVX-512 kernels);
the generic kernel (no FMA in XLA's code either on such a CPU) rounds each product.
"""

from __future__ import annotations

import numpy as np

__all__ = ["source"]

# Giles' float64 coefficients, highest degree first: w < 6.25, w < 16 and beyond (as XLA's
# expansion of chlo.erf_inv holds them)
_SMALL64 = (
    "-3.64441206401782e-21, -1.6850591381820166e-19, 1.28584807152564e-18, 1.1157877678025181e-17, "
    "-1.333171662854621e-16, 2.0972767875968562e-17, 6.637638134358324e-15, -4.054566272975207e-14, "
    "-8.151934197605472e-14, 2.6335093153082323e-12, -1.2975133253453532e-11, -5.415412054294628e-11, "
    "1.0512122733215323e-09, -4.112633980346984e-09, -2.9070369957882005e-08, 4.2347877827932404e-07, "
    "-1.3654692000834679e-06, -1.3882523362786469e-05, 0.00018673420803405714, -0.000740702534166267, "
    "-0.006033670871430149, 0.24015818242558962, 1.6536545626831027"
)
_MEDIUM64 = (
    "2.2137376921775787e-09, 9.075656193888539e-08, -2.7517406297064545e-07, 1.8239629214389228e-08, "
    "1.5027403968909828e-06, -4.013867526981546e-06, 2.9234449089955446e-06, 1.2475304481671779e-05, "
    "-4.7318229009055734e-05, 6.828485145957318e-05, 2.4031110387097894e-05, -0.0003550375203628475, "
    "0.0009532893797373805, -0.0016882755560235047, 0.002491442096107851, -0.003751208507569241, "
    "0.005370914553590064, 1.0052589676941592, 3.0838856104922208"
)
_LARGE64 = (
    "-2.7109920616438573e-11, -2.555641816996525e-10, 1.5076572693500548e-09, -3.789465440126737e-09, "
    "7.61570120807834e-09, -1.496002662714924e-08, 2.914795345090108e-08, -6.771199775845234e-08, "
    "2.2900482228026655e-07, -9.9298272942317e-07, 4.526062597223154e-06, -1.968177810553167e-05, "
    "7.599527703001776e-05, -0.00021503011930044477, -0.00013871931833623122, 1.0103004648645344, "
    "4.849906401408584"
)
# Giles' float32 coefficients: w < 5 and beyond
_SMALL32 = (
    "2.81022636e-08f, 3.43273939e-07f, -3.5233877e-06f, -4.39150654e-06f, 0.00021858087f, "
    "-0.00125372503f, -0.00417768164f, 0.246640727f, 1.50140941f"
)
_LARGE32 = (
    "-0.000200214257f, 0.000100950558f, 0.00134934322f, -0.00367342844f, 0.00573950773f, "
    "-0.0076224613f, 0.00943887047f, 1.00167406f, 2.83297682f"
)

_COMMON = r"""
/* XLA's log1p: x + (x^3 P(x) / Q(x) - x^2 / 2) below |x| = sqrt(2) - 1, else log(1 + x) */
static inline V x_log1p(V x) {
  const V x2 = x * x, zero = x * vf(0);
  V q = zero + vf(1), p = zero + vf((T)0x1.7bc0962b395cap-15);
  q = q * x + vf((T)0x1.e20359e903e37p+3);
  p = p * x + vf((T)0x1.fe818a0fe1a83p-2);
  q = q * x + vf((T)0x1.4c30b52213498p+6);
  p = p * x + vf((T)0x1.a509f46f4fa53p+2);
  q = q * x + vf((T)0x1.bb86590fcfb56p+7);
  p = p * x + vf((T)0x1.de9738b8cb9c9p+4);
  q = q * x + vf((T)0x1.351945dc908a5p+8);
  p = p * x + vf((T)0x1.e798eb86c3351p+5);
  q = q * x + vf((T)0x1.b0db13e48e066p+7);
  p = p * x + vf((T)0x1.c8e7597479a10p+5);
  q = q * x + vf((T)0x1.e0f304466448ep+5);
  p = p * x + vf((T)0x1.40a202d99830ap+4);
  const V small = x + (x2 * vf(-0.5) + v_opaque(x * x2 * (p / q)));
  return x_abs(x) < vf((T)0x1.a827999fcef32p-2) ? small : x_log(x + vf(1));
}
"""

_HELPERS = r"""
/* a value the compiler must take as it is: no multiply is fused into an FMA across it */
static inline V v_opaque(V a) {
#if defined(__AVX512F__)
  __asm__("" : "+v"(a));
#elif defined(__AVX__)
  __asm__("" : "+x"(a));
#else
  __asm__("" : "+m"(a));
#endif
  return a;
}
static inline V x_abs(V a) { return (V)((I)a & vi((TI)(~(TU)0 >> 1))); }
static inline V x_sqrt(V a) { V r = {}; for (int l = 0; l < L; ++l) r[l] = std::sqrt(a[l]); return r; }
"""

_LOG64 = r"""
/* XLA calls the C library's log in float64 */
static inline V x_log(V a) { V r = {}; for (int l = 0; l < L; ++l) r[l] = std::log(a[l]); return r; }
"""

_LOG32 = r"""
/* XLA's float32 log: a = 2^e m, m in [sqrt(1/2), sqrt(2)), log m by a degree-8 polynomial in
   m - 1 (Cephes logf), e ln 2 added in two parts; log 0 = -inf, log inf = inf, NaN below 0 */
static inline V x_log(V a) {
  const I nonpos = ~(a > vf(0)), nonzero = a != vf(0), finite = a != vf(INFINITY);
  const I bits = (I)(a > vf(0x1p-126f) ? a : vf(0x1p-126f));
  const V m = (V)((bits & vi((TI)0x807fffff)) | vi(0x3f000000));
  const I below = m < vf(0x1.6a09e6p-1f);
  const V e = __builtin_convertvector((I)((U)bits >> 23) - vi(127), V) + vf(1) - (below ? vf(1) : vf(0));
  const V x = (m - vf(1)) + (below ? m : vf(0));
  const V z = x * x, x3 = z * x;
  const V a0 = (x * vf(0x1.204376p-4f) + vf(-0x1.d7a370p-4f)) * x + vf(0x1.de4a34p-4f);
  const V a1 = (x * vf(-0x1.fcba9ep-4f) + vf(0x1.23d37ep-3f)) * x + vf(-0x1.555ca0p-3f);
  const V a2 = (x * vf(0x1.999d58p-3f) + vf(-0x1.fffff8p-3f)) * x + vf(0x1.555554p-2f);
  const V y = (a0 * x3 + a1) * x3 + a2;
  const V r = (x - z * vf(0.5f)) + (y * x3 + v_opaque(e * vf(-0x1.bd0106p-13f))) + e * vf(0x1.63p-1f);
  const I special = finite ? vi(0) : vi(0x7f800000);
  const I zero_or_not = nonzero ? special : vi((TI)0xff800000);
  return (V)(zero_or_not | ((nonzero & finite) ? (nonpos ? vi(-1) : (I)r) : vi(0)));
}
"""

_ERFINV64 = r"""
/* erf_inv: Giles' float64 approximation in w = -log1p(-y^2), as XLA expands it */
static const double kErfInvS[23] = {@S@};
static const double kErfInvM[19] = {@M@};
static const double kErfInvG[17] = {@G@};
static inline V v_erfinv(V y) {
  const V l = x_log1p(y * -y);  /* -w */
  const I lt6 = l > vf(-6.25), lt16 = l > vf(-16);
  const V t = lt6 ? vf(-3.125) - l : x_sqrt(-l) - (lt16 ? vf(3.25) : vf(5));
  V p = lt16 ? (lt6 ? vf(kErfInvS[0]) : vf(kErfInvM[0])) : vf(kErfInvG[0]);
#pragma GCC unroll 16
  for (int i = 1; i < 17; ++i) p = (lt16 ? (lt6 ? vf(kErfInvS[i]) : vf(kErfInvM[i])) : vf(kErfInvG[i])) + p * t;
#pragma GCC unroll 2
  for (int i = 17; i < 19; ++i) p = lt16 ? (lt6 ? vf(kErfInvS[i]) : vf(kErfInvM[i])) + p * t : p;
#pragma GCC unroll 4
  for (int i = 19; i < 23; ++i) p = lt6 ? vf(kErfInvS[i]) + p * t : p;
  return y * (x_abs(y) == vf(1) ? vf(INFINITY) : p);
}
"""

_ERFINV32 = r"""
/* erf_inv: Giles' float32 approximation in w = -log1p(-y^2), as XLA expands it */
static const float kErfInvS[9] = {@S@};
static const float kErfInvG[9] = {@G@};
static inline V v_erfinv(V y) {
  const V l = x_log1p(y * -y);  /* -w */
  const I lt5 = l > vf(-5);
  const V t = lt5 ? vf(-2.5f) - l : x_sqrt(-l) + vf(-3);
  V p = lt5 ? vf(kErfInvS[0]) : vf(kErfInvG[0]);
#pragma GCC unroll 8
  for (int i = 1; i < 9; ++i) p = (lt5 ? vf(kErfInvS[i]) : vf(kErfInvG[i])) + p * t;
  return y * (x_abs(y) == vf(1) ? vf(INFINITY) : p);
}
"""


def source(float_dtype) -> str:
    """The C++ of ``v_erfinv(V)`` and its helpers for kernels of ``float_dtype``, written after the
    prelude's types ``T``, ``V``, ``I``, ``U`` and ``vf``, ``vi``."""
    if np.dtype(float_dtype) == np.float32:
        tail = _ERFINV32.replace("@S@", _SMALL32).replace("@G@", _LARGE32)
        return _HELPERS + _LOG32 + _COMMON + tail
    tail = _ERFINV64.replace("@S@", _SMALL64).replace("@M@", _MEDIUM64).replace("@G@", _LARGE64)
    return _HELPERS + _LOG64 + _COMMON + tail
