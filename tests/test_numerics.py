"""The shared numba helpers (``fdi_bench/numerics.py``); ``spow`` is tested with the kernels."""

import ctypes
import ctypes.util
import math
import platform
from decimal import Decimal, localcontext

import numpy as np
import pytest
from numba import njit

from fdi_bench.numerics import cbrt, spow, spow3

GLIBC = platform.libc_ver()[0] == "glibc"


@njit
def _cbrt_all(a):
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        out[i] = cbrt(a[i])
    return out


def _values() -> np.ndarray:
    rng = np.random.default_rng(7)
    scales = 10.0 ** np.arange(-320, 306, 7)  # subnormal to near the largest double
    a = (rng.uniform(-1.0, 1.0, (scales.size, 4000)) * scales[:, None]).ravel()
    edges = [5e-324, 2.2250738585072014e-308, 2.225073858507201e-308, 1.7976931348623157e308]
    tiny = np.nextafter(1.0, 2.0) - 1.0
    return np.concatenate([a, edges, np.negative(edges), [1.0, 1.0 - tiny / 2, 8.0, 0.125]])


@pytest.mark.skipif(not GLIBC, reason="the reference is glibc's libm, which cbrt copies")
def test_cbrt_equals_glibcs_bit_for_bit():
    """The closed loop and the detectors called libm's cbrt before (numba's np.cbrt does):
    the same bits keep every record. numpy's own np.cbrt is a SIMD one, not libm's."""
    libm_cbrt = ctypes.CDLL(ctypes.util.find_library("m")).cbrt
    libm_cbrt.restype, libm_cbrt.argtypes = ctypes.c_double, [ctypes.c_double]
    a = _values()
    want = np.array([libm_cbrt(float(x)) for x in a])
    assert np.array_equal(_cbrt_all(a).view(np.int64), want.view(np.int64))


def test_cbrt_is_within_four_ulp_of_the_exact_cube_root():
    rng = np.random.default_rng(3)
    for x in np.concatenate([rng.uniform(-1e3, 1e3, 300), 10.0 ** rng.uniform(-300, 300, 300)]):
        with localcontext() as ctx:
            ctx.prec = 40
            exact = math.copysign(float(Decimal(abs(float(x))) ** (Decimal(1) / 3)), x)
        # glibc's algorithm: a polynomial guess and one Halley step (3 ulp seen here)
        assert abs(_cbrt_all(np.array([x]))[0] - exact) <= 4 * math.ulp(exact)


def test_cbrt_keeps_zeros_signs_and_non_finite_values():
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan])
    got = _cbrt_all(special)
    assert got[0] == 0.0 and not np.signbit(got[0]) and np.signbit(got[1]) and got[1] == 0.0
    assert got[2] == np.inf and got[3] == -np.inf and np.isnan(got[4])


def test_spow_one_third_and_two_thirds_use_the_cube_root_and_spow3_equals_them():
    for x in (-27.0, -0.3, 1e-9, 8.0, 123.456, 0.0, -5e-320):
        c = cbrt(abs(x))
        assert spow(x, 1, 3) == spow3(x, 1) == math.copysign(c, x)
        assert spow(x, 2, 3) == spow3(x, 2) == math.copysign(c * c, x)
