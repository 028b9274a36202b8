import math

import numpy as np
import pytest

from fdi_bench.bench.metrics import median_ci, wilson_ci
from fdi_bench.bench.scoring import event_metrics, roc_auc, sample_metrics
from fdi_bench.sim.faults import FaultEvent

DT = 0.1
T = np.arange(0, 100, DT)


def _truth(front=(), back=()):
    tr = np.zeros((T.size, 2), dtype=bool)
    for m, ivs in enumerate((front, back)):
        for a, b in ivs:
            tr[(T >= a) & (T < b), m] = True
    return tr


def test_delay_isolation_and_clearing_of_an_intermittent_event():
    truth = _truth(front=[(30, 60)])
    alarm = np.zeros_like(truth)
    alarm[(T >= 31.5) & (T < 62.0), 0] = True  # detected 1.5 s late, clears 2 s late
    alarm[(T >= 31.0) & (T < 31.5), 1] = True  # the wrong motor blinks first
    (ev,) = event_metrics(
        T, alarm, truth, [FaultEvent("front", "intermittent", 30, 60)], 20.0, 100.0
    )
    assert ev["detected"] and ev["delay"] == pytest.approx(1.5)
    assert ev["isolated"] and ev["isolation_delay"] == pytest.approx(1.5)
    assert ev["clearing_delay"] == pytest.approx(2.0)
    assert ev["toggles"] == 1


def test_missed_event_and_event_before_settling_is_not_scored():
    truth = _truth(back=[(10, 15), (40, 100)])
    alarm = np.zeros_like(truth)
    evs = [
        FaultEvent("back", "intermittent", 10, 15),
        FaultEvent("back", "persistent", 40, math.inf),
    ]
    out = event_metrics(T, alarm, truth, evs, 20.0, 100.0)
    assert len(out) == 1 and not out[0]["detected"] and out[0]["delay"] is None


def test_confusion_and_false_alarms_per_minute():
    truth = _truth(back=[(60, 100)])
    alarm = np.zeros_like(truth)
    alarm[(T >= 30) & (T < 31), 0] = True  # two false alarms in fault-free time
    alarm[(T >= 40) & (T < 40.5), 1] = True
    alarm[T >= 62, 1] = True
    rec = sample_metrics(T, alarm, truth, settling=20.0, transition=5.0, dt=DT)
    healthy_min = (60 - 20) / 60  # 20-60 s, no transition inside
    assert rec["healthy_minutes"] == pytest.approx(healthy_min)
    assert rec["false_alarms"] == 2
    assert rec["false_alarms_per_min"] == pytest.approx(2 / healthy_min)
    assert rec["false_alarm_fraction"] == pytest.approx(1.5 / 40)
    # 65-100 s is scored (after the 5 s transition): all "back" correctly.
    assert rec["conf_back_back"] == round(35 / DT)
    assert rec["conf_none_front"] == round(1 / DT)
    assert rec["conf_back_none"] == 0


def test_an_alarm_on_through_the_whole_healthy_time_counts_once():
    truth = _truth()
    alarm = np.ones_like(truth)
    rec = sample_metrics(T, alarm, truth, 20.0, 5.0, DT)
    assert rec["false_alarms"] == 1 and rec["false_alarm_fraction"] == 1.0


def test_auc_is_the_mann_whitney_probability():
    score = np.array([0.1, 0.4, 0.35, 0.8])
    label = np.array([False, False, True, True])
    # positives 0.35, 0.8 vs negatives 0.1, 0.4: 3 of 4 pairs ordered right
    assert roc_auc(score, label) == pytest.approx(0.75)
    assert roc_auc(score, np.zeros(4, bool)) is None


def test_wilson_interval_matches_the_formula():
    p, lo, hi, n = wilson_ci(8, 10)
    z = 1.959963984540054
    c = (0.8 + z * z / 20) / (1 + z * z / 10)
    h = z * math.sqrt(0.8 * 0.2 / 10 + z * z / 400) / (1 + z * z / 10)
    assert (p, n) == (0.8, 10) and lo == pytest.approx(c - h) and hi == pytest.approx(c + h)


def test_median_interval_contains_the_median_and_ignores_missing():
    med, lo, hi, n = median_ci([1.0, None, 2.0, 3.0, float("nan"), 10.0])
    assert n == 4 and med == 2.5 and lo <= med <= hi
