import numpy as np
import pytest
from fdi_bench.detectors.sm_uio import design, sm_uio_run

import fdi_bench
from fdi_bench.numerics import kernel_input
from fdi_bench.plants.helicopter.model import (
    PlantParams,
    elevation_subsystem,
    pitch_travel_subsystem,
)

from .expected import assert_paper_levels, kf_offset


def test_observer_estimates_a_known_additive_input_fault_on_a_linear_plant():
    # Both linear subsystems driven by a known input plus a constant input fault, their
    # outputs fed to the kernel exactly (angles and rates as gyros would give them): the
    # filtered equivalent injections must converge to the faults.
    p, h, mu_f, n = PlantParams(), 1e-4, 1e-3, 60000
    M1, K1, M2, K2, _ = design(p, h)
    angles, rates, inputs = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 2))
    f_true = (2.0, -1.5)  # f_s, f_d
    subsystems = (elevation_subsystem(p), pitch_travel_subsystem(p))
    xs = [np.zeros(2), np.zeros(4)]
    xs[0][0], xs[1][0] = 0.01, 0.01
    for k in range(n):
        u = [-0.5 * xs[0][0], -0.5 * xs[1][0]]  # any known inputs u_s, u_d
        angles[k] = xs[0][0], xs[1][0], xs[1][1]
        rates[k, :2] = xs[0][1], xs[1][2]
        inputs[k] = 0.5 * (u[0] + u[1]), 0.5 * (u[0] - u[1])  # (5) with u_seq = 0
        for c, sys in enumerate(subsystems):
            A, B = np.asarray(sys.A), np.asarray(sys.B)
            xs[c] = xs[c] + h * (A @ xs[c] + B[:, 0] * (u[c] + f_true[c]))
    st = (np.zeros((2, 4)), np.zeros(2), np.zeros(4), np.zeros(5), np.empty(4))
    scalars = np.array([h, 0.0, mu_f, 0.0, 1.0, 0.0])  # gyros on, Euler
    ins = [kernel_input(a) for a in (angles, rates, inputs)]  # as the detector calls it
    out = sm_uio_run(*ins, st, (np.zeros((2, 4)), M1, K1, M2, K2), scalars)
    R_f, R_b = out[-20000:, 0], out[-20000:, 1]
    assert np.mean(R_f + R_b) / 2 == pytest.approx(f_true[0], rel=0.02)  # (29)
    assert np.mean(R_f - R_b) / 2 == pytest.approx(f_true[1], rel=0.02)


def test_the_kernel_refuses_a_design_of_other_sizes_than_c1_and_c2():
    # The kernel's loops run over the sizes of (21) and (25) as constants.
    M1, K1, M2, K2, _ = design(PlantParams(), 1e-4)
    st = (np.zeros((2, 4)), np.zeros(2), np.zeros(4), np.zeros(5), np.empty(4))
    scalars = np.array([1e-4, 0.0, 1e-3, 0.0, 0.0, 0.0])
    y, u = np.zeros((3, 3)), np.zeros((3, 2))
    wide = (np.zeros((2, 4)), M2, K2, M2, K2)  # the pitch-travel design in the elevation's place
    with pytest.raises(ValueError, match="sizes"):
        sm_uio_run(*map(kernel_input, (y, np.zeros((0, 3)), u)), st, wide, scalars)


def test_paper_levels_follow_table_3(paper_trace):
    res = fdi_bench.get_detector("sm-uio[mu_F=0.2]").run(paper_trace)
    assert_paper_levels(paper_trace, res.scores)


def test_fault_estimate_has_the_sign_of_the_residual_17(paper_trace):
    a = fdi_bench.get_detector("sm-uio").run(paper_trace).scores
    b = fdi_bench.get_detector("diff-residual").run(paper_trace).scores
    w = paper_trace.window(45, 60)
    assert np.sign(a[w].mean(axis=0)).tolist() == np.sign(b[w].mean(axis=0)).tolist() == [1, 1]


@pytest.mark.parametrize("k", ["0.4", "0.3", "0.2"])
def test_kf_mismatch_offsets_both_residuals(kf_traces, k):
    tr = kf_traces[k]
    r = fdi_bench.get_detector("sm-uio").run(tr).scores[tr.window(20, 100)].mean(axis=0)
    assert r == pytest.approx([kf_offset(0.2, float(k))] * 2, abs=0.15)


def test_gyros_are_used_when_present():
    sc = fdi_bench.load_scenario("back-persistent").with_changes(
        {"duration": 45.0, "sensors.gyros": True, "sensors.gyro_noise": 1e-4}
    )
    tr = fdi_bench.simulate(sc)
    det = fdi_bench.get_detector("sm-uio[mu_F=0.2]")
    r_gyro = det.run(tr).scores
    r_diff = fdi_bench.get_detector("sm-uio[mu_F=0.2,rates='differentiator']").run(tr).scores
    assert not np.array_equal(r_gyro, r_diff)
    w = tr.window(38, 45)
    level = 2 * (1 / 0.7 - 1) * 7.5
    assert r_gyro[w, 1].mean() == pytest.approx(level, rel=0.1)
    assert abs(r_gyro[w, 0].mean()) < 0.5
