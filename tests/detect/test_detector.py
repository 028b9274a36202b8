import numpy as np
import pandas as pd
import pytest

import fdi_bench
from fdi_bench.detect.detector import MeasurementError, NotResetError, as_measurements
from fdi_bench.plants.helicopter.model import PlantParams


def _table(n=2000, dt=1e-3):
    t = np.arange(n) * dt
    return pd.DataFrame(
        {
            "t": t,
            "eps_meas": 0.0,
            "rho_meas": 0.0,
            "theta_meas": 0.0,
            "V_f": -7.5,
            "V_b": -7.5,
        }
    )


def test_run_on_a_trace_reads_its_model_and_on_a_table_table_2(kf_traces):
    tr = kf_traces["0.4"]
    assert as_measurements(tr).model.K_f == 0.4  # the designer's belief, not the true 0.2
    assert as_measurements(_table()).model == PlantParams()


def test_measured_table_gives_the_same_result_as_the_trace(paper_trace):
    det = fdi_bench.get_detector("diff-residual")
    a = det.run(paper_trace).to_frame()
    b = det.run(paper_trace.measured_frame()).to_frame()  # Table 2 model = scenario's here
    assert list(a.columns) == ["t", "r_front", "r_back", "dV_front", "dV_back"]
    pd.testing.assert_frame_equal(a, b)


def test_a_table_missing_a_column_is_named():
    with pytest.raises(MeasurementError, match="missing column.*V_b"):
        as_measurements(_table().drop(columns="V_b"))


def test_uneven_time_steps_are_rejected():
    df = _table()
    df.loc[500:, "t"] += 0.0005
    with pytest.raises(MeasurementError, match="evenly spaced"):
        as_measurements(df)


def test_non_finite_values_are_rejected_with_their_row():
    df = _table()
    df.loc[7, "rho_meas"] = np.nan
    with pytest.raises(MeasurementError, match="rho_meas: non-finite value at row 7"):
        as_measurements(df)


def test_update_before_reset_raises():
    with pytest.raises(NotResetError):
        fdi_bench.get_detector("diff-residual").update(0.0, [0, 0, 0], [-7.5, -7.5])


def test_name_shows_only_non_default_parameters():
    assert fdi_bench.get_detector("diff-residual").display_name == "diff-residual"
    d = fdi_bench.get_detector("diff-residual", mu_F=0.1, K_f=0.3)
    assert d.display_name == "diff-residual[mu_F=0.1,K_f=0.3]"
    assert d.get_params() == {"mu_F": 0.1, "L": 300.0, "order": 3, "discretization": "euler",
                              "K_f": 0.3, "model": None}  # fmt: skip


def test_unknown_model_override_is_named():
    det = fdi_bench.get_detector("diff-residual", model={"K_F": 0.3})
    with pytest.raises(ValueError, match="unknown model parameter.*K_F"):
        det.run(_table())


# -- kept designs ---------------------------------------------------------------------

_DESIGNED = {  # detector spec -> the function its reset designs with
    "pi-observer[omega=10,mu=0.2]": "_observers",
    "kalman": "_observers",
    "sm-uio": None,  # the module's design()
}


def _count_designs(monkeypatch, spec: str) -> tuple[object, list]:
    """The detector ``spec`` and the list its every design appends to."""
    det = fdi_bench.get_detector(spec)
    calls: list = []
    name = _DESIGNED[spec]
    if name is None:
        module = __import__(type(det).__module__, fromlist=["design"])
        real = module.design
        monkeypatch.setattr(module, "design", lambda *a, **k: calls.append(1) or real(*a, **k))
    else:
        real = getattr(det, name)
        monkeypatch.setattr(det, name, lambda *a, **k: calls.append(1) or real(*a, **k))
    return det, calls


@pytest.mark.parametrize("spec", sorted(_DESIGNED))
def test_a_detector_reset_between_two_models_designs_each_once(monkeypatch, spec):
    det, calls = _count_designs(monkeypatch, spec)
    nominal, other = PlantParams(), PlantParams().replace(K_f=0.2)
    for model in (nominal, other, nominal, other, nominal):
        det.run(_table(200), model=model)
    assert len(calls) == 2


@pytest.mark.parametrize("spec", sorted(_DESIGNED))
def test_a_changed_parameter_or_period_is_designed_anew(monkeypatch, spec):
    det, calls = _count_designs(monkeypatch, spec)
    det.run(_table(200))
    det.run(_table(200, dt=2e-3))
    det.K_f = 0.3  # a parameter set after construction counts too
    det.run(_table(200))
    assert len(calls) == 3


def test_only_the_last_designs_kept_are_kept(monkeypatch):
    det, calls = _count_designs(monkeypatch, "kalman")
    monkeypatch.setattr(type(det), "DESIGNS_KEPT", 2)
    models = [PlantParams().replace(K_f=k) for k in (0.1, 0.2, 0.3)]
    for model in (*models, models[2], models[0]):  # the first was dropped for the third
        det.run(_table(200), model=model)
    assert len(calls) == 4


@pytest.mark.parametrize("spec", sorted(_DESIGNED))
def test_a_kept_design_scores_as_a_new_detectors_design(kf_traces, spec):
    a, b = (as_measurements(kf_traces[k]).slice(100_000) for k in ("0.4", "0.2"))  # 10 s
    det = fdi_bench.get_detector(spec)
    det.run(a)
    det.run(b)
    again = det.run(a).values  # on the design kept from the first run
    np.testing.assert_array_equal(again, fdi_bench.get_detector(spec).run(a).values)


class _SlottedKalman(type(fdi_bench.get_detector("kalman"))):  # a plug-in may add slots
    __slots__ = ("note",)


def test_a_pickled_detector_leaves_its_kept_designs_behind():
    import pickle

    slotted = _SlottedKalman()
    slotted.note = "kept"
    for det in (fdi_bench.get_detector("kalman"), slotted):
        first = det.run(_table(200)).values
        copy = pickle.loads(pickle.dumps(det))
        assert "_designs" in vars(det) and "_designs" not in vars(copy)
        np.testing.assert_array_equal(copy.run(_table(200)).values, first)
    assert copy.note == "kept"
