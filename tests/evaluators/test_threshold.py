import numpy as np
import pytest

from fdi_bench.evaluate.decision import Decision, alarms, calibrate
from fdi_bench.evaluate.registry import get_evaluator


@pytest.mark.parametrize(
    "params",
    [{}, {"confirm": 0.003, "hold": 0.01}, {"rule": "quantile", "quantile": 0.99, "margin": 1.0}],
)
def test_threshold_evaluator_is_the_suites_decision_rule(params):
    rng = np.random.default_rng(31)
    cal = [rng.standard_normal((5000, 2)), rng.standard_normal((3000, 2))]
    rec = rng.standard_normal((4000, 2)) * 1.3
    dt = 1e-3
    spec = "threshold[" + ",".join(f"{k}={v!r}" for k, v in params.items()) + "]"
    ev = get_evaluator(spec if params else "threshold").calibrate(cal, dt)
    d = Decision(**params)
    for i in range(2):
        thr = calibrate([c[:, i] for c in cal], d)
        assert ev.thresholds_[i] == thr
        assert np.array_equal(ev.run(rec).alarms[:, i], alarms(rec[:, i], thr, dt, d))


def test_bad_rule_is_refused_naming_the_evaluator():
    with pytest.raises(ValueError, match=r"threshold\[rule='mean'\]: decision rule"):
        get_evaluator("threshold[rule='mean']").calibrate([np.zeros((10, 2))], 1e-3)
