"""The evaluate layer on any number of channels: the width comes from the records."""

from __future__ import annotations

import numpy as np
import pytest

from fdi_bench.evaluate.decision import Decision, motor_alarms
from fdi_bench.evaluate.evaluator import as_score_records
from fdi_bench.evaluate.registry import get_evaluator

DT = 1e-3
SPECS = [
    "threshold",
    "threshold[confirm=0.003, hold=0.01]",
    "far",
    "far[confirm=0.004, hold=0.02]",
    "cusum",
    "cusum[restart=True, per_hour=30]",
    "glr[window=20]",
    "page-hinkley",
]


def _records(k: int):
    rng = np.random.default_rng(7)
    cal = [rng.standard_normal((20_000, k)) * 1.5 + 0.2, rng.standard_normal((5_000, k))]
    rec = rng.standard_normal((3_000, k))
    rec[1_200:, 0] += 12.0  # above any level of the noise
    if k > 1:
        rec[2_000:2_500, 1] -= 5.0
    return cal, rec


def _evaluator(spec: str):
    if spec == "page-hinkley":
        pytest.importorskip("river")
    return get_evaluator(spec)


@pytest.mark.parametrize("spec", SPECS)
def test_one_channel_gives_the_first_column_of_two(spec):
    cal, rec = _records(2)
    two = _evaluator(spec).calibrate(cal, DT)
    one = _evaluator(spec).calibrate([c[:, :1] for c in cal], DT)
    assert np.shape(one.thresholds_) == (1,) and one.channels == 1
    got, ref = one.run(rec[:, :1].copy()), two.run(rec)
    assert got.alarms.shape == (len(rec), 1) and got.alarms.dtype == np.bool_
    assert got.statistic.shape == (len(rec), 1)
    # The channels are evaluated independently: the first one's as alone.
    assert one.thresholds_[0] == two.thresholds_[0]
    assert np.array_equal(got.alarms[:, 0], ref.alarms[:, 0])
    assert np.array_equal(got.statistic[:, 0], ref.statistic[:, 0])
    assert got.alarms.any()  # the step is seen
    # Stepping update gives the same as the batch run, on one channel too.
    one.reset()
    stepped = np.array([one.update(row) for row in rec[:500, :1]])
    assert np.array_equal(stepped, got.alarms[:500])


@pytest.mark.parametrize("spec", ["threshold", "far", "cusum", "glr[window=20]"])
def test_three_channels_give_the_columns_of_one_each(spec):
    cal, rec = _records(3)
    three = _evaluator(spec).calibrate(cal, DT).run(rec)
    assert three.alarms.shape == (len(rec), 3)
    for j in range(3):
        alone = _evaluator(spec).calibrate([c[:, j : j + 1] for c in cal], DT)
        res = alone.run(rec[:, j : j + 1].copy())
        assert np.array_equal(res.alarms[:, 0], three.alarms[:, j])
        assert np.array_equal(res.statistic[:, 0], three.statistic[:, j])


def test_a_run_on_other_channels_than_the_calibrations_is_a_clear_error():
    cal, rec = _records(2)
    ev = get_evaluator("cusum").calibrate(cal, DT)
    with pytest.raises(ValueError, match="channels"):
        ev.run(rec[:, :1].copy())
    ev.run(rec[:100])
    with pytest.raises(ValueError, match="channels"):
        ev.resume(np.zeros((10, 3)))
    ev.reset()
    with pytest.raises(ValueError, match="channels"):
        ev.update(np.zeros(1))


def test_calibration_records_of_different_widths_are_refused():
    with pytest.raises(ValueError, match="channels"):
        get_evaluator("far").calibrate([np.zeros((100, 2)), np.zeros((100, 1))], DT)
    with pytest.raises(ValueError, match="channels"):
        as_score_records([np.zeros((10, 0))])


def test_the_decision_rule_needs_one_threshold_per_channel():
    scores = np.zeros((10, 1))
    scores[5:] = 2.0
    al = motor_alarms(scores, (1.0,), DT, Decision())
    assert al.shape == (10, 1) and al[5:, 0].all() and not al[:5].any()
    with pytest.raises(ValueError, match="threshold per column"):
        motor_alarms(np.zeros((10, 2)), (1.0,), DT, Decision())
