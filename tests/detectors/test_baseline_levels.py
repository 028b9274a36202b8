"""The three baselines against Table 3 and the K_f offset, each as shipped and with the
motor lag modelled (the specs of the `paper` suite)."""

import numpy as np
import pytest

import fdi_bench
from fdi_bench.bench.suite import load_suite

from .expected import faulted_level, kf_offset

PAPER_SCHEMES = ("diff-residual", "sm-uio")
BASELINES = [d for d in load_suite("paper").detectors if d.split("[")[0] not in PAPER_SCHEMES]


@pytest.mark.parametrize("spec", BASELINES)
@pytest.mark.parametrize("motor", ["front", "back"])
def test_persistent_fault_level_is_table_3_on_the_faulty_motor_and_zero_on_the_other(
    persistent_traces, spec, motor
):
    tr = persistent_traces[motor]
    res = fdi_bench.get_detector(spec).run(tr)
    w = tr.window(80, 100)  # the last 20 s
    faulty, healthy = (0, 1) if motor == "front" else (1, 0)
    level = faulted_level(0.7)  # 2 (1/gamma - 1) |V_eq| = 6.43 V
    r = res.scores[w].mean(axis=0)
    assert r[faulty] == pytest.approx(level, rel=0.05)
    assert abs(r[healthy]) < 0.3
    dV = res.estimates[f"dV_{motor}"][w].mean()
    assert dV == pytest.approx(level / 2, rel=0.05)  # 3.21 V


@pytest.mark.parametrize("spec", BASELINES)
@pytest.mark.parametrize("k", ["0.4", "0.3"])
def test_kf_mismatch_offset_is_tau_g_over_L_a_times_the_inverse_gain_error(kf_traces, spec, k):
    # Linear channels: steady state u_s + f_s = 0 with u_s = V_f + V_b - u_seq(K_f_hat) and
    # V_f + V_b = -tau_g / (K_f L_a), so f_s = (tau_g / L_a)(1/K_f - 1/K_f_hat) and f_d = 0.
    # The super-twisting observer: xi = -f(x, u) at rest, the same f_s (cos terms ~ 1).
    tr = kf_traces[k]
    r = fdi_bench.get_detector(spec).run(tr).scores[tr.window(20, 100)].mean(axis=0)
    assert r == pytest.approx([kf_offset(0.2, float(k))] * 2, rel=0.05)


@pytest.mark.parametrize("spec", BASELINES)
def test_scores_rise_on_the_faulty_motor_within_a_second_of_the_onset(persistent_traces, spec):
    tr = persistent_traces["back"]
    r = fdi_bench.get_detector(spec).run(tr).scores
    before = np.abs(r[tr.window(25, 30), 1]).max()
    after = r[tr.window(30.0, 31.0), 1].max()
    assert after > 0.5 * faulted_level(0.7) > 2 * before
