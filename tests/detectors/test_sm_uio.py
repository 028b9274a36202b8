import numpy as np
import pytest
from fdi_bench.detectors.sm_uio import design, smo_update

import fdi_bench
from fdi_bench.sim.plant import PlantParams, elevation_subsystem, pitch_travel_subsystem

from .expected import assert_paper_levels, kf_offset


def test_observer_estimates_a_known_additive_input_fault_on_a_linear_plant():
    p, h = PlantParams(), 1e-4
    M1, K1, M2, K2, _ = design(p, h)
    for sys, M, K, f_true in (
        (elevation_subsystem(p, C=[[1.0, 1.0]]), M1, K1, 2.0),
        (pitch_travel_subsystem(p, C=[[1, 0, 1, 0], [0, 1, 0, 0]]), M2, K2, -1.5),
    ):
        A, B, Cm = (np.asarray(m) for m in (sys.A, sys.B, sys.C))
        n, q = A.shape[0], Cm.shape[0]
        x = np.zeros(n)
        x[0] = 0.01
        xh = np.zeros(n)
        S = np.zeros((8, 4))
        fbar, mu_f = 0.0, 1e-3
        est = []
        for _ in range(60000):
            u = -0.5 * x[0]  # any known input
            S[3, :q] = Cm @ x
            f = smo_update(xh, u, M, K, S, 0)
            fbar += h / mu_f * (f - fbar)
            est.append(fbar)
            x = x + h * (A @ x + B[:, 0] * (u + f_true))  # the fault enters with the input
        assert np.mean(est[-20000:]) == pytest.approx(f_true, rel=0.02)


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
