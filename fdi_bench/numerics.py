"""Numba helpers that several kernels share: signed powers, sign, first-order filters.

Plain floats and arrays only; ``cache=True`` writes the compiled code beside this file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["spow", "sign", "lowpass"]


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
        c = np.cbrt(a)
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
