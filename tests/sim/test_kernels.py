import numpy as np

from fdi_bench.numerics import spow
from fdi_bench.sim.differentiator import levant3_update, levant_coefficients, levant_update


def test_spow_fast_paths_equal_the_definition():
    xs = np.array([-2.7, -1e-3, 0.0, 4e-6, 0.5, 3.0])
    for num, den in [(0, 1), (1, 2), (1, 3), (2, 3), (1, 4), (3, 4), (2, 5), (4, 5)]:
        expected = np.sign(xs) * np.abs(xs) ** (num / den)
        expected[xs == 0] = 0.0
        got = np.array([spow(x, num, den) for x in xs])
        assert np.allclose(got, expected, rtol=1e-14, atol=0)


def test_unrolled_order_3_step_is_bit_identical_to_the_generic_one():
    coef = levant_coefficients(3, 300.0)
    rng = np.random.default_rng(0)
    za, zb, work = np.zeros(4), np.zeros(4), np.empty(4)
    for y in rng.normal(size=2000) * 1e-2:
        levant_update(za, y, coef, 3, 1e-4, work)
        levant3_update(zb, y, coef, 1e-4)
        assert np.array_equal(za, zb)
