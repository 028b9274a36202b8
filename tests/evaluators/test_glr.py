import numpy as np
import pytest

from fdi_bench.evaluate.registry import get_evaluator

DT = 0.01


@pytest.fixture(scope="module")
def calibrated():
    noise = [np.random.default_rng(21).standard_normal((2_000_000, 2))]
    return {
        spec: get_evaluator(spec).calibrate(noise, DT)
        for spec in ("glr[per_hour=20]", "cusum[k=0.25,per_hour=20]", "cusum[k=1.5,per_hour=20]")
    }


def _mean_delay(ev, delta, runs=300):
    out = []
    for s in range(runs):
        r = np.random.default_rng(5000 + s).standard_normal((3000, 2)) + delta
        out.append(np.argmax(ev.run(r).alarms[:, 0]) + 1)
    return float(np.mean(out))


@pytest.mark.parametrize(
    "delta, cusum", [(3.0, "cusum[k=0.25,per_hour=20]"), (0.5, "cusum[k=1.5,per_hour=20]")]
)
def test_at_equal_false_alarm_rate_glr_beats_a_cusum_tuned_for_another_size(
    calibrated, delta, cusum
):
    # Both thresholds set for 20 false alarms per hour on the same noise; the CUSUM is
    # tuned (k = size / 2) for 0.5 when the step is 3, and for 3 when it is 0.5.
    assert _mean_delay(calibrated["glr[per_hour=20]"], delta) <= _mean_delay(
        calibrated[cusum], delta
    )


def test_statistic_is_the_window_limited_likelihood_ratio(calibrated):
    ev = calibrated["glr[per_hour=20]"]
    z = np.random.default_rng(22).standard_normal((400, 2))
    res = ev.run(z)
    zn = (z[:, 0] - ev.mean_[0]) / ev.std_[0]
    S = np.concatenate([[0.0], np.cumsum(zn)])
    W = 100
    for t in (0, 50, 99, 100, 399):
        ref = max((S[t + 1] - S[t + 1 - L]) ** 2 / (2 * L) for L in range(1, min(W, t + 1) + 1))
        assert res.statistic[t, 0] == pytest.approx(ref, rel=1e-9)
