import numpy as np
import pytest

from fdi_bench.evaluate import calibration
from fdi_bench.evaluate.calibration import (
    CalibrationData,
    LevelFinder,
    count_alarms,
    poisson_interval,
    rate_level,
)


def test_alarms_are_counted_at_onsets_and_cleared_at_the_clear_level():
    g = np.array([0, 3, 1, 3, 0, 5, 2, 6, 0.0])
    assert count_alarms(g, 2.5, -1.0) == 4  # clears as soon as g <= level
    assert count_alarms(g, 2.5, 0.0) == 2  # clears only at 0 (CUSUM)
    assert count_alarms(g, 10.0, -1.0) == 0


def test_the_empirical_level_for_a_whole_number_of_alarms_is_that_largest_excursion():
    """50 allowed alarms: the level is the 50th largest excursion (50 alarms expected on
    fresh data), so the calibration data holds 49 alarms at it and 50 just below."""
    rng = np.random.default_rng(41)
    g = [np.abs(rng.standard_normal(360_000))]  # one hour at 0.01 s
    lv = rate_level(g, 0.01, 50.0)
    assert lv.method == "empirical" and lv.hours == pytest.approx(1.0)
    assert lv.alarms == 49 and count_alarms(g[0], lv.level - 1e-9, -1.0) == 50


def test_poisson_interval_is_garwoods():
    # exact 95 % limits for 0 and 10 events (tables: 0-3.689, 4.795-18.39)
    assert poisson_interval(0, 1.0) == pytest.approx((0.0, 3.689), abs=1e-3)
    assert poisson_interval(10, 2.0) == pytest.approx((4.795 / 2, 18.39 / 2), abs=1e-3)


def _brute_level(records, allowed, clear):
    """The lowest level from which on the onsets never exceed ``allowed``: every level
    between two data values behaves like the lower one, so trying them all is exhaustive."""
    c = -1.0 if clear is None else clear
    values = np.unique(np.concatenate(records))
    if clear is not None:
        values = values[values >= clear]
    counts = np.array([sum(count_alarms(g, v, c) for g in records) for v in values])
    over = np.flatnonzero(counts > allowed)
    return values[over[-1] + 1] if over.size else None


@pytest.fixture
def small_buffers(monkeypatch):
    monkeypatch.setattr(calibration, "_CAPACITY", 32)  # the floor rises many times


@pytest.mark.parametrize("clear", [None, 0.0])
@pytest.mark.parametrize("per_hour", [20.0, 400.0])
def test_the_streamed_level_is_the_exact_lowest_level_within_the_allowed_alarms(
    small_buffers, clear, per_hour
):
    rng = np.random.default_rng(7)
    # Three records of a wandering, noisy statistic; 0.05 h in all at dt = 0.05 s.
    records = []
    for n in (1200, 1500, 900):
        w = np.abs(np.cumsum(rng.normal(size=n)) * 0.1 + rng.normal(size=n))
        records.append(np.where(rng.uniform(size=n) < 0.2, 0.0, w) if clear == 0.0 else w)
    dt = 0.05
    allowed = per_hour * sum(map(len, records)) * dt / 3600
    lv = rate_level(records, dt, per_hour, clear=clear)
    assert lv.method == "empirical" and lv.exact
    # Between the j-th and (j + 1)-th largest excursions, j = floor(a), by log(a / j) /
    # log((j + 1) / j): found here by trying every level.
    j = int(allowed)
    top, below = _brute_level(records, j - 1, clear), _brute_level(records, j, clear)
    w = np.log(allowed / j) / np.log((j + 1) / j)
    assert lv.level == pytest.approx(top + w * (below - top), rel=1e-12, abs=1e-12)
    c = -1.0 if clear is None else clear
    assert lv.alarms == sum(count_alarms(g, lv.level, c) for g in records) <= allowed
    # Fed in pieces of any size, the finder gives the same answer.
    finder = LevelFinder(sum(map(len, records)), dt, per_hour, clear=clear)
    for g in records:
        finder.start()
        for piece in np.array_split(g, [7, 300, 301, 800]):
            finder.feed(piece)
        finder.end()
    assert finder.result() == lv


def test_calibration_data_in_pieces_gives_the_whole_records_statistics():
    rng = np.random.default_rng(3)
    recs = [rng.normal(2.0, 3.0, size=(5000, 2)), rng.normal(2.0, 3.0, size=(3001, 2))]
    whole, pieces = CalibrationData(recs), CalibrationData(recs, piece=1000)
    assert pieces.in_pieces and not whole.in_pieces
    assert [len(p) for p in pieces.pieces(1)] == [1000, 1000, 1000, 1]
    m1, s1 = whole.mean_std()
    m2, s2 = pieces.mean_std()
    assert np.allclose(m1, m2, rtol=1e-12) and np.allclose(s1, s2, rtol=1e-12)
    assert np.array_equal(pieces[1], recs[1]) and len(pieces) == 2


@pytest.mark.parametrize("spec", ["far[per_hour=30]", "far[per_hour=30,confirm=0.05]",
                                  "cusum[per_hour=30]", "glr[per_hour=30,window=20]",
                                  "threshold", "cusum[per_hour=0.5]"])  # fmt: skip
def test_an_evaluator_calibrated_in_pieces_equals_one_calibrated_on_whole_records(spec):
    from fdi_bench.evaluate.registry import get_evaluator

    rng = np.random.default_rng(11)
    recs = [rng.normal(size=(20_000, 2)) for _ in range(3)]  # 0.5 h at 0.03 s
    a = get_evaluator(spec).calibrate(recs, 0.03)
    b = get_evaluator(spec).calibrate(CalibrationData(recs, piece=777), 0.03)
    assert np.allclose(a.thresholds_, b.thresholds_, rtol=1e-9, atol=0)
    assert a.calibration_["method"] == b.calibration_["method"]


def test_mean_std_equals_numpys_on_the_joined_records_bit_for_bit():
    from fdi_bench.evaluate.calibration import mean_std

    rng = np.random.default_rng(8)
    recs = [rng.normal(3.0, 7.0, size=(n, 2)) for n in (70_001, 1, 33_333)]
    recs.append(np.ascontiguousarray(rng.normal(size=(5000, 4))[:, 1:3]))
    joined = np.concatenate(recs)
    m, s = mean_std(recs)
    assert np.array_equal(m, joined.mean(axis=0)) and np.array_equal(s, joined.std(axis=0))
    m0, s0 = mean_std([np.zeros((10, 2))])  # no spread: a deviation of 1 to divide by
    assert np.array_equal(m0, [0.0, 0.0]) and np.array_equal(s0, [1.0, 1.0])
    with pytest.raises(ValueError, match="same columns"):
        mean_std([np.zeros((3, 2)), np.zeros((3, 3))])


@pytest.mark.parametrize("allowed, draws", [(1.0, 1500), (2.0, 1000), (5.0, 600)])
def test_the_empirical_level_gives_the_target_rate_on_fresh_data_on_average(allowed, draws):
    """On i.i.d. noise (two hours of calibration at 1 s, eight fresh hours), the mean of
    achieved / target over many calibrations is within 10 % of 1 at 1, 2 and 5 allowed
    alarms (the level that allows them on the calibration data itself would give 2x,
    1.5x and 1.2x). With 2 allowed alarms one calibration's achieved rate still varies by
    about 70-80 % (the standard deviation of the ratio)."""
    rng = np.random.default_rng(int(allowed * 10))
    rate, ratios = allowed / 2.0, []
    for _ in range(draws):
        lv = rate_level([rng.standard_normal(7200)], 1.0, rate)
        assert lv.method == "empirical"
        fresh = rng.standard_normal(7200 * 4)
        ratios.append(count_alarms(fresh, lv.level, -1.0) / 8.0 / rate)
    assert np.mean(ratios) == pytest.approx(1.0, abs=0.10)
    if allowed == 2.0:
        assert 0.6 < np.std(ratios) < 0.95


def test_short_data_gets_a_fitted_tail_with_the_interval_of_the_rate_it_gives():
    """A quarter of an allowed alarm (0.125 per hour on 2 hours): a generalized Pareto
    tail over the 40 largest excursions; over 200 calibrations on Laplace noise (an
    exponential tail) the median achieved rate is the target, and the reported interval
    of the rate the level gives holds it."""
    rng = np.random.default_rng(5)
    ratios = []
    for _ in range(200):
        lv = rate_level([rng.laplace(size=7200)], 1.0, 0.125)
        assert lv.method == "gpd" and lv.rate_lo <= 0.125 <= lv.rate_hi
        ratios.append(count_alarms(rng.laplace(size=7200 * 8), lv.level, -1.0) / 16 / 0.125)
    assert 0.7 <= np.median(ratios) <= 1.4
    tiny = rate_level([np.zeros(100)], 1.0, 0.1)  # nothing to fit: the largest value
    assert tiny.method == "max" and tiny.level == 0.0
