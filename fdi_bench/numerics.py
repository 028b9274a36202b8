"""Numba helpers that several kernels share: signed powers, sign, first-order filters;
and :func:`kernel_input`, the array type the detectors' kernels are called with.

Plain floats and arrays only; ``cache=True`` keeps the compiled code in the user cache
(:func:`fdi_bench.resources.numba_cache_dir`).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core.extending import intrinsic

__all__ = ["spow", "spow3", "cbrt", "sign", "lowpass", "kernel_input"]


def kernel_input(a) -> np.ndarray:
    """``a`` as a read-only C-contiguous float64 array: a view where it is one already, a
    copy otherwise. A contestant's records are read-only maps, so a kernel called with a
    writable array as well (in-process, one sample by ``update``) is compiled twice, once
    per type; called through this it is compiled once (about 7 s saved for sm-uio's
    kernel alone)."""
    v = np.ascontiguousarray(a, dtype=np.float64).view()
    v.flags.writeable = False
    return v


@njit(cache=True, inline="always")
def spow(x, num, den):
    """Signed power |x|^(num/den) sign(x), with fast paths for the exponents in use."""
    if x == 0.0:
        return 0.0
    a = abs(x)
    if num == 0:
        r = 1.0
    elif num == den:
        r = a
    elif den == 2:  # 1/2
        r = math.sqrt(a)
    elif den == 3:
        c = _cbrt(a)
        r = c if num == 1 else c * c
    elif den == 4:
        s = math.sqrt(math.sqrt(a))
        r = s if num == 1 else s * s * s
    else:
        r = a ** (num / den)
    return r if x > 0.0 else -r


@njit(cache=True, inline="always")
def sign(x):
    """sign(x) with sign(0) = 0."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(cache=True, inline="always")
def lowpass(x, u, mu, h):
    """A first-order filter mu x' + x = u ((30), (31)) after one explicit-Euler step of
    length h from x; mu = 0 passes the input through. On floats, for the hot loops."""
    return x + h / mu * (u - x) if mu > 0.0 else u


# glibc's cbrt (sysdeps/ieee754/dbl-64/s_cbrt.c), written out so that numba inlines it: the
# libm call it replaces spills every live float register at each of the closed loop's five
# cube roots per step. Same operations in the same order, so the same bits as libm's cbrt
# on glibc, which numba's np.cbrt calls (numpy's own np.cbrt is a SIMD one; see
# tests/test_numerics.py); the exponent split and the scaling are exact bit operations.
# Inlined only where the exponent is a constant (spow3, in the paper's differentiator and
# control laws): spow, inlined everywhere with exponents known at run time, calls it, as
# each inlined copy costs seconds of compiling (a cold kernel cache: 70 s instead of 46 s).
_CBRT2 = 1.2599210498948731648  # 2^(1/3)
_SQR_CBRT2 = 1.5874010519681994748  # 2^(2/3)
_FACTOR = (1.0 / _SQR_CBRT2, 1.0 / _CBRT2, 1.0, _CBRT2, _SQR_CBRT2)  # a constant tuple
_ABS = 0x7FFFFFFFFFFFFFFF
_MANTISSA = 0x000FFFFFFFFFFFFF
_HALF = 0x3FE0000000000000  # the exponent bits of [0.5, 1)


@intrinsic
def _bits(typingctx, x):
    """The IEEE-754 bits of a float64, as an int64."""

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _from_bits(typingctx, b):
    """The float64 whose IEEE-754 bits are the int64 ``b``."""

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


@njit(cache=True, inline="always")
def cbrt(x):
    """The real cube root of ``x``, bit for bit glibc's ``cbrt``."""
    b = _bits(x) & _ABS
    biased = b >> 52
    if biased == 0 or biased == 0x7FF:  # zero, subnormal, inf or nan: the rare path
        if x == 0.0 or not math.isfinite(x):
            return x + x
        xm, xe = math.frexp(abs(x))
    else:  # frexp on the bits: |x| = xm 2^xe with xm in [0.5, 1)
        xe = biased - 1022
        xm = _from_bits((b & _MANTISSA) | _HALF)
    u = 0.784932344976639262 - 0.145263899385486377 * xm
    u = -1.83469277483613086 + u * xm
    u = 2.44693122563534430 + u * xm
    u = -2.11499494167371287 + u * xm
    u = 1.50819193781584896 + u * xm
    u = 0.354895765043919860 + u * xm
    t2 = u * u * u
    q = xe // 3 if xe >= 0 else -((-xe) // 3)  # C's division and remainder: toward zero
    ym = u * (t2 + 2.0 * xm) / (2.0 * t2 + xm) * _FACTOR[2 + xe - 3 * q]
    ym *= _from_bits((q + 1023) << 52)  # ldexp(ym, q): exact, as 2^q is a normal number
    return ym if x > 0.0 else -ym


@njit(cache=True)
def _cbrt(x):
    """:func:`cbrt` as a call, for :func:`spow`."""
    return cbrt(x)


@njit(cache=True, inline="always")
def spow3(x, num):
    """``spow(x, num, 3)`` (the same bits) with the cube root inlined: for the hot loops,
    whose exponents are constants."""
    if x == 0.0:
        return 0.0
    c = cbrt(abs(x))
    r = c if num == 1 else c * c
    return r if x > 0.0 else -r
