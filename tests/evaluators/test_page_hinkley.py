import sys

import numpy as np
import pytest

from fdi_bench.evaluate.registry import get_evaluator

DT = 1e-3


@pytest.fixture(scope="module")
def cal():
    return [np.random.default_rng(51).standard_normal((20_000, 2)) * 2.0 + 1.0]


def test_signals_where_river_itself_does_on_the_normalized_residual(cal):
    from river import drift

    ev = get_evaluator("page-hinkley[hold=0]").calibrate(cal, DT)
    x = np.random.default_rng(52).standard_normal((6000, 2)) * 2.0 + 1.0
    x[3000:, 1] += 6.0  # a 3-deviation step on the back motor
    res = ev.run(x)
    ph = drift.PageHinkley(threshold=50.0, delta=0.5)
    hits = []
    for k, v in enumerate((x[:, 1] - ev.mean_[1]) / ev.std_[1]):
        ph.update(float(v))
        if ph.drift_detected:
            hits.append(k)
    assert np.flatnonzero(res.statistic[:, 1]).tolist() == hits
    assert hits and 3000 <= hits[0] < 3100  # the first signal within 0.1 s of the step
    assert np.array_equal(res.alarms[:, 1], res.statistic[:, 1] > 0)  # hold = 0


def test_alarm_is_held_after_a_signal(cal):
    ev = get_evaluator("page-hinkley[hold=0.05]").calibrate(cal, DT)
    x = np.full((2000, 2), 1.0)
    x[500:, 0] += 20.0
    res = ev.run(x)
    k = int(np.argmax(res.statistic[:, 0]))
    assert res.alarms[k : k + 51, 0].all() and not res.alarms[k + 51 : k + 60, 0].any()


def test_without_river_the_error_says_how_to_install_it(cal, monkeypatch):
    monkeypatch.setitem(sys.modules, "river", None)
    with pytest.raises(ValueError, match=r'pip install "\.\[river\]"'):
        get_evaluator("page-hinkley").calibrate(cal, DT)
