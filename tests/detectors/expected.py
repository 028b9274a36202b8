"""Expected residual levels, from Table 3 and the Appendix (not from program output)."""

import math

import numpy as np
import pytest

from fdi_bench.plants.helicopter.model import PlantParams

P = PlantParams()
V_STAR = P.tau_g * math.cos(0.0) / (2 * P.K_f * P.L_a)  # (32) without the sign, ~7.5 V


def faulted_level(gamma: float) -> float:
    """Isolation residual of the faulty motor: -2 (1 - 1/gamma) V_eq = 2 (1/gamma - 1) V*."""
    return 2.0 * (1.0 / gamma - 1.0) * V_STAR


def kf_offset(K_f_true: float, K_f_model: float) -> float:
    """Fault-free offset of both residuals: (tau_g / L_a)(1/K_f - 1/K_f_hat)."""
    return P.tau_g / P.L_a * (1.0 / K_f_true - 1.0 / K_f_model)


def assert_paper_levels(trace, scores):
    level = faulted_level(0.7)
    assert level == pytest.approx(6.43, abs=0.01)

    def mean(t0, t1, i):
        return float(np.mean(scores[trace.window(t0, t1), i]))

    assert mean(45, 60, 0) == pytest.approx(level, rel=0.10)
    assert mean(45, 60, 1) == pytest.approx(level, rel=0.10)
    assert mean(80, 100, 1) == pytest.approx(level, rel=0.10)
    assert abs(mean(80, 100, 0)) < 0.5
    assert abs(mean(20, 30, 0)) < 0.5 and abs(mean(20, 30, 1)) < 0.5
