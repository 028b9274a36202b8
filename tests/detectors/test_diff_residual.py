import numpy as np
import pytest

import fdi_bench

from .expected import assert_paper_levels, faulted_level, kf_offset


def test_paper_levels_follow_table_3(paper_trace):
    res = fdi_bench.get_detector("diff-residual").run(paper_trace)
    assert_paper_levels(paper_trace, res.scores)
    est = res.estimates
    w = paper_trace.window(80, 100)
    # dV = applied - commanded voltage of the back motor: (gamma - 1) V_b.
    truth = (paper_trace.applied - paper_trace.inputs)[w, 1].mean()
    assert est["dV_back"][w].mean() == pytest.approx(truth, rel=0.1)


@pytest.mark.parametrize("k", ["0.4", "0.3", "0.2"])
def test_kf_mismatch_offsets_both_residuals(kf_traces, k):
    tr = kf_traces[k]
    expected = kf_offset(0.2, float(k))
    r = fdi_bench.get_detector("diff-residual").run(tr).scores[tr.window(20, 100)].mean(axis=0)
    assert r == pytest.approx([expected, expected], abs=0.15)
    if k == "0.4":
        assert expected == pytest.approx(4.46, abs=0.01)
    if k == "0.3":
        assert expected == pytest.approx(2.97, abs=0.01)


def test_explicit_K_f_overrides_the_traces_model(kf_traces):
    tr = kf_traces["0.4"]  # designed with 0.4; tell the detector the truth instead
    r = fdi_bench.get_detector("diff-residual", K_f=0.2).run(tr).scores
    assert np.abs(r[tr.window(20, 100)].mean(axis=0)).max() < 0.15


def test_simultaneous_equal_faults_hide_in_R_rho_but_not_R_eps():
    tr = fdi_bench.simulate("simultaneous-equal")
    r = fdi_bench.get_detector("diff-residual").run(tr).scores[tr.window(50, 100)].mean(axis=0)
    R_eps, R_rho = (r[0] + r[1]) / 2, (r[0] - r[1]) / 2  # invert (18)
    assert abs(R_rho) < 0.3  # (38b) with gamma_f = gamma_b
    assert R_eps == pytest.approx(faulted_level(0.7), rel=0.1)  # (38a): 2 (1/gamma - 1) V*


def test_unfiltered_residual_is_noisier_but_centred_the_same(paper_trace):
    raw = fdi_bench.get_detector("diff-residual[mu_F=0]").run(paper_trace).scores
    filt = fdi_bench.get_detector("diff-residual").run(paper_trace).scores
    w = paper_trace.window(80, 100)
    assert np.all(filt[w].std(axis=0) < raw[w].std(axis=0))
    assert raw[w, 1].mean() == pytest.approx(filt[w, 1].mean(), rel=0.05)
