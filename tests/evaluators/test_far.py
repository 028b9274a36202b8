import numpy as np
import pytest
from scipy.signal import lfilter

from fdi_bench.evaluate.calibration import poisson_interval
from fdi_bench.evaluate.registry import get_evaluator

DT = 0.01


def _ar1(seed: int, n: int, a: float = 0.9) -> np.ndarray:
    """Correlated fault-free residuals: x_t = a x_(t-1) + e_t, like a filtered residual."""
    e = np.random.default_rng(seed).standard_normal((n, 2))
    return lfilter([1.0], [1.0, -a], e, axis=0)


@pytest.mark.parametrize("confirm", [0.0, 0.3])
def test_target_rate_is_met_on_evaluation_fault_free_time_within_the_poisson_interval(confirm):
    # White noise at 10 Hz: 100 hours to calibrate (3000 allowed alarms, so the level's own
    # error is small) and 50 other hours to count on (1500 expected).
    target, dt = 30.0, 0.1
    ev = get_evaluator(f"far[per_hour={target},confirm={confirm}]")
    ev.calibrate([np.random.default_rng(10).standard_normal((3_600_000, 2))], dt)
    assert ev.calibration_["method"] == "empirical"
    res = ev.run(np.random.default_rng(11).standard_normal((1_800_000, 2)))
    onsets = (np.diff(res.alarms.astype(np.int8), axis=0) == 1).sum(axis=0)
    for count in onsets:
        lo, hi = poisson_interval(int(count), 50.0)
        assert lo <= target <= hi


def test_confirmation_means_the_window_minimum_exceeds_the_threshold():
    ev = get_evaluator("far[per_hour=30,confirm=0.05]").calibrate([_ar1(12, 400_000)], DT)
    x = _ar1(13, 20_000)
    res = ev.run(x)
    m = 5  # 0.05 s at 0.01 s
    a = np.abs(x[:, 0])
    win_min = np.array(
        [a[max(0, t - m + 1) : t + 1].min() if t >= m - 1 else 0.0 for t in range(len(a))]
    )
    assert np.array_equal(res.statistic[:, 0], win_min)
    assert np.array_equal(res.alarms[:, 0], win_min > ev.thresholds_[0])


def test_too_short_a_record_for_the_rate_is_extrapolated_from_its_tail():
    # 1 alarm per hour cannot be read off 20 minutes (a third of an allowed alarm): a
    # generalized Pareto tail over the 40 largest excursions gives the level instead. For
    # iid N(0,1), |x| exceeds L with probability 2 (1 - Phi(L)) per sample: the level for
    # one alarm per hour of 360,000 samples solves that = 1 / 360,000.
    from scipy.stats import norm

    x = np.random.default_rng(14).standard_normal((120_000, 2))  # 20 minutes
    ev = get_evaluator("far[per_hour=1]").calibrate([x], DT)
    assert ev.calibration_["method"] == "gpd"
    exact_abs = norm.isf(1 / 360_000 / 2)
    assert ev.thresholds_ == pytest.approx([exact_abs] * 2, rel=0.1)
    for m in (0, 1):  # the rate its level gives under the fit, with the fit's interval
        assert ev.calibration_[f"rate_lo_{m}"] <= 1.0 <= ev.calibration_[f"rate_hi_{m}"]


@pytest.mark.parametrize("confirm, hold", [(0.0, 0.0), (0.03, 0.0), (0.0, 0.05), (0.02, 0.04)])
def test_far_alarms_are_the_decision_rules_at_the_same_threshold(confirm, hold):
    """far with confirm and hold is the suites' [decision] rule with its level set for a
    rate (how the harness sets the rule to a false-alarm budget): at one threshold its
    alarms are the rule's, sample for sample, and they are its statistic above it."""
    from fdi_bench.evaluate.decision import Decision, motor_alarms

    rng = np.random.default_rng(11)
    scores = rng.standard_normal((20_000, 2))
    ev = get_evaluator(f"far[confirm={confirm},hold={hold}]").calibrate([scores[:5000]], DT)
    ev.thresholds_ = np.array([1.0, 1.5])
    res = ev.run(scores)
    want = motor_alarms(scores, ev.thresholds_, DT, Decision(confirm=confirm, hold=hold))
    assert np.array_equal(res.alarms, want) and want[:, 0].sum() > 100
    assert np.array_equal(res.statistic > ev.thresholds_, want)
    ev.reset()
    assert np.array_equal(np.array([ev.update(row) for row in scores]), want)
