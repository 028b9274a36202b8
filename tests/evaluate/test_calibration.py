import numpy as np
import pytest

from fdi_bench.evaluate.calibration import count_alarms, poisson_interval, rate_level


def test_alarms_are_counted_at_onsets_and_cleared_at_the_clear_level():
    g = np.array([0, 3, 1, 3, 0, 5, 2, 6, 0.0])
    assert count_alarms(g, 2.5, -1.0) == 4  # clears as soon as g <= level
    assert count_alarms(g, 2.5, 0.0) == 2  # clears only at 0 (CUSUM)
    assert count_alarms(g, 10.0, -1.0) == 0


def test_empirical_level_allows_exactly_the_target_number_of_alarms():
    rng = np.random.default_rng(41)
    g = [np.abs(rng.standard_normal(360_000))]  # one hour at 0.01 s
    lv = rate_level(g, 0.01, 50.0)
    assert lv.method == "empirical" and lv.hours == pytest.approx(1.0)
    assert lv.alarms <= 50 < count_alarms(g[0], lv.level - 1e-6, -1.0)


def test_poisson_interval_is_garwoods():
    # exact 95 % limits for 0 and 10 events (tables: 0-3.689, 4.795-18.39)
    assert poisson_interval(0, 1.0) == pytest.approx((0.0, 3.689), abs=1e-3)
    assert poisson_interval(10, 2.0) == pytest.approx((4.795 / 2, 18.39 / 2), abs=1e-3)
