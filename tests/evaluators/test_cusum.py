import numpy as np
import pytest

from fdi_bench.evaluate.calibration import poisson_interval
from fdi_bench.evaluate.registry import get_evaluator

DT = 0.01  # any period: the rates below are per hour of samples at this period


@pytest.fixture(scope="module")
def noise_cal():
    return [np.random.default_rng(1).standard_normal((1_000_000, 2))]


@pytest.mark.parametrize("delta", [2.0, 3.0])
def test_mean_delay_matches_siegmunds_approximation(noise_cal, delta):
    # Gaussian residual, unit variance, mean step delta from the first sample; k = 0.5,
    # h = 5: Siegmund's corrected boundary gives a mean delay of (h + 1.166) / (delta - k)
    # samples (the plain h / (delta - k) is 15-20 % short here).
    h, k = 5.0, 0.5
    ev = get_evaluator(f"cusum[k={k},h={h}]").calibrate(noise_cal, DT)
    delays = []
    for s in range(300):
        r = np.random.default_rng(1000 + s).standard_normal((200, 2)) + delta
        delays.append(np.argmax(ev.run(r).alarms[:, 0]) + 1)
    siegmund = (h + 1.166) / (delta - k)
    assert np.mean(delays) == pytest.approx(siegmund, rel=0.10)
    assert abs(np.mean(delays) - h / (delta - k)) > 0.1 * siegmund  # the plain one misses


def test_false_alarm_rate_on_long_noise_meets_the_target_within_its_poisson_interval():
    target = 20.0
    cal = [np.random.default_rng(2).standard_normal((7_200_000, 2))]  # 20 hours
    ev = get_evaluator(f"cusum[per_hour={target}]").calibrate(cal, DT)
    assert ev.calibration_["method"] == "empirical"
    test = np.random.default_rng(3).standard_normal((3_600_000, 2))  # 10 new hours
    onsets = (np.diff(ev.run(test).alarms.astype(np.int8), axis=0) == 1).sum(axis=0)
    for count in onsets:
        lo, hi = poisson_interval(int(count), 10.0)
        assert lo <= target <= hi


def test_alarm_clears_only_when_the_statistic_returns_to_zero(noise_cal):
    ev = get_evaluator("cusum[k=0.5,h=4]").calibrate(noise_cal, DT)
    r = np.zeros((60, 2))
    r[5:15, 0] = 2.0  # g climbs by 1.5 a sample, then falls by 0.5 a sample
    res = ev.run(r)
    g, on = res.statistic[:, 0], res.alarms[:, 0]
    first = np.argmax(on)
    assert g[first] > 4.0 >= g[first - 1]
    off = first + np.argmax(~on[first:])
    assert g[off] == 0.0 and np.all(g[first:off] > 0.0)


def test_the_batch_run_equals_the_streaming_update_sample_by_sample():
    # The compiled batch path keeps its state in scalars; the streaming path steps the
    # state array: both must give the same alarms, statistic and final state, bit for bit.
    rng = np.random.default_rng(4)
    scores = rng.standard_normal((3000, 2)) + 1.2 * (np.arange(3000)[:, None] > 1800)
    cal = [rng.standard_normal((20_000, 2))]
    ev = get_evaluator("cusum[per_hour=30]").calibrate(cal, DT)
    batch = ev.run(scores)
    ev.reset()
    alarms = np.array([ev.update(row) for row in scores])
    assert np.array_equal(batch.alarms, alarms)
    ev.reset()
    stats = []
    for row in scores:
        ev.update(row)
        stats.append(ev.last_statistic())
    assert np.array_equal(batch.statistic, np.array(stats))
    assert batch.alarms.any() and not batch.alarms[:1800].all()


def test_a_cap_bounds_the_clearing_after_a_long_fault(noise_cal):
    """g rises by 1.5 a sample during the fault and falls by about k = 0.5 after it: from
    its peak (1.5 x 495 = 742) it takes ~1,500 samples to clear; capped at c h = 2 x 4 it
    takes 8 / 0.5 = 16."""
    r = np.zeros((3000, 2))
    r[5:500, 0] = 2.0
    cleared = {}
    for cap in ("None", "2"):
        ev = get_evaluator(f"cusum[k=0.5,h=4,cap={cap}]").calibrate(noise_cal, DT)
        on = ev.run(r).alarms[:, 0]
        assert on[500 - 1] and not on[:5].any()
        cleared[cap] = int(np.argmax(~on[500:]))
        assert ev.run(r).statistic[:, 0].max() <= (8.0 if cap == "2" else np.inf)
    assert 1400 < cleared["None"] < 1600
    assert 15 <= cleared["2"] <= 17


def test_a_restarted_cusum_holds_its_alarm_through_a_fault_and_clears_a_hold_after(noise_cal):
    """Page's restart: at each signal S+ and S- go back to 0, and the alarm is held 5
    samples (0.05 s); with z = 2 the statistic signals again every 3 samples, so the
    alarm stays on from the first signal to the fault's end and falls within a hold (and
    the 3 samples to the last signal) after it."""
    ev = get_evaluator("cusum[k=0.5,h=4,restart=True,hold=0.05]").calibrate(noise_cal, DT)
    r = np.zeros((300, 2))
    r[50:150, 0] = 2.0
    res = ev.run(r)
    on, g = res.alarms[:, 0], res.statistic[:, 0]
    first = int(np.argmax(on))
    assert 50 < first <= 54 and on[first:150].all()
    assert not on[150 + 5 + 3 :].any() and not on[:50].any()
    assert g[first] > 4.0 and g[first + 1] < 4.0  # it restarted at the signal
    assert not ev.level_free and get_evaluator("cusum").level_free


@pytest.mark.slow
def test_a_restarted_cusum_is_calibrated_at_the_twentieth_largest_excursion_for_20_alarms():
    """10 per hour on 2 hours: 20 allowed alarms; the unbiased level is the 20th largest
    excursion (found by bisection): 19 onsets on the calibration data at it, more just
    below."""
    rng = np.random.default_rng(7)
    cal = [rng.standard_normal((720_000, 2))]  # 2 hours at DT
    ev = get_evaluator("cusum[per_hour=10,restart=True,hold=0.05]").calibrate(cal, DT)
    assert ev.calibration_["method"] == "bisection"
    for motor in (0, 1):
        level = ev.thresholds_[motor]

        def onsets(h, motor=motor):
            probe = ev.clone()
            probe.calibrate(cal, DT)
            probe.thresholds_ = np.full(2, h)
            a = probe.run(cal[0]).alarms[:, motor].astype(np.int8)
            return int(a[0]) + int((np.diff(a) == 1).sum())

        assert onsets(level) == ev.calibration_[f"alarms_{motor}"] <= 19
        assert onsets(level * 0.999) > 19  # a little lower and it is over
