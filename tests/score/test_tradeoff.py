"""The threshold-free trade-off: false alarms and delays at every level of the sweep."""

import math

import numpy as np
import pandas as pd
import pytest

from fdi_bench.evaluate.calibration import count_alarms, poisson_interval
from fdi_bench.score.metrics import TRADEOFF_FACTORS, delay_at_rate, pooled_curve, rate_ci
from fdi_bench.score.scoring import first_rise, latched, onsets_at_levels, tradeoff_curve


def _onsets(on, healthy, first_fault=-1):
    """Rising edges of ``on`` inside healthy stretches (written out plainly, one level at
    a time): an alarm on at a stretch's start counts, unless a fault came before it and
    the alarm was on at the sample before the stretch (carried out of the fault)."""
    n, was = 0, False
    for k, (x, h) in enumerate(zip(on, healthy, strict=True)):
        if not h:
            was = False
            continue
        if not was:
            prev = bool(on[k - 1]) if 0 <= first_fault < k else False
        n += bool(x and not prev)
        prev, was = x, True
    return n


def _latch(g, level, clear):
    on, out = False, []
    for x in g:
        on = (x > clear) if on else (x > level)
        out.append(on)
    return np.array(out)


@pytest.fixture(scope="module")
def walk():
    rng = np.random.default_rng(5)
    g = np.abs(np.cumsum(rng.normal(size=3000)) * 0.05) + rng.uniform(0, 0.3, 3000)
    healthy = np.ones(3000, dtype=bool)
    healthy[700:900] = healthy[2000:2300] = False
    return g, healthy


@pytest.mark.parametrize("first_fault", [-1, 0, 650, 2500])
def test_onsets_at_every_level_equal_a_direct_count_per_level(walk, first_fault):
    g, healthy = walk
    levels = np.quantile(g, np.linspace(0.01, 0.99, 40))
    got = onsets_at_levels(g, healthy, levels, first_fault)
    assert list(got) == [_onsets(g > c, healthy, first_fault) for c in levels]
    assert got.max() > 5  # the levels cut the walk many times


def test_an_alarm_carried_out_of_a_fault_is_no_onset_but_one_on_at_settling_is():
    levels = np.array([0.5])
    g = np.array([0.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0])
    healthy = np.array([True, True, False, True, True, True, True])
    # No fault: the rise at 1 and the alarm on when the stretch at 3 starts both count,
    # and the rise at 5.
    assert onsets_at_levels(g, healthy, levels)[0] == 3
    # A fault at sample 2: the alarm on at 3 was on at 2, so it is the fault's clearing.
    assert onsets_at_levels(g, healthy, levels, 2)[0] == 2
    on_at_start = np.array([1.0, 1.0, 0.0])
    assert onsets_at_levels(on_at_start, np.ones(3, bool), levels)[0] == 1


def test_a_latched_alarm_is_on_exactly_when_the_latched_level_exceeds_the_threshold(walk):
    g, healthy = walk
    e = latched(g, 0.2, True)
    levels = np.quantile(g, [0.3, 0.6, 0.9, 0.99])
    for c in levels:
        assert np.array_equal(e > c, _latch(g, c, 0.2))
    everywhere = np.ones_like(healthy)
    got = onsets_at_levels(e, everywhere, levels)
    assert list(got) == [count_alarms(g, c, 0.2) for c in levels]
    assert np.array_equal(latched(g, 0.0, False), g)  # no latch: the statistic itself


def _first_rise(g, t, i0, i1, start, c):
    """The time from ``start`` to the first k in [i0, i1) with g[k-1] <= c < g[k]."""
    prev = g[i0 - 1] if i0 > 0 else -math.inf
    for k in range(i0, i1):
        if prev <= c < g[k]:
            return t[k] - start
        prev = g[k]
    return math.nan


@pytest.mark.parametrize("i0", [0, 1000, 1217])
def test_first_rise_is_the_first_rise_above_each_level_carried_ones_after_a_fall(walk, i0):
    g, _ = walk
    t = np.arange(g.size) * 0.01
    levels = np.linspace(0.0, g[i0 : i0 + 500].max() * 1.1, 30)
    d = first_rise(g, t, i0, i0 + 500, 9.995, levels)
    want = [_first_rise(g, t, i0, i0 + 500, 9.995, c) for c in levels]
    np.testing.assert_array_equal(d, want)
    assert math.isnan(d[-1]) and np.isfinite(d).sum() > 5
    if i0:  # levels below g[i0 - 1] are on when the window opens: never before a first pass
        carried = levels < g[i0 - 1]
        above = [np.flatnonzero(g[i0 : i0 + 500] > c) for c in levels]
        first = np.array([t[i0 + a[0]] - 9.995 if a.size else np.nan for a in above])
        late = d[carried]
        assert carried.any() and np.all(np.isnan(late) | (late >= first[carried]))


def test_a_run_curve_counts_either_motor_and_scales_each_motor_by_its_threshold():
    dt = 0.1
    t = np.arange(100) * dt
    stat = np.zeros((100, 2))
    stat[10:12, 0] = 3.0  # front: one excursion to 3 x its threshold of 1
    stat[11:14, 1] = 20.0  # back: overlaps it, 2 x its threshold of 10
    stat[60:80, 1] = 40.0  # during the back fault: 4 x
    healthy = np.ones(100, dtype=bool)
    healthy[50:] = False
    events = [{"motor": "back", "start": 5.0, "end": None, "lost_to_divergence": False}]
    c = tradeoff_curve(t, stat, (1.0, 10.0), None, healthy, events, dt)
    f = TRADEOFF_FACTORS
    fa = np.array(c["false_alarms"])
    # Below 2x both are on and overlap (one alarm); between 2x and 3x only the front.
    assert np.all(fa[f < 3.0] == 1) and np.all(fa[f >= 3.0] == 0)
    assert np.all(np.array(c["false_alarms_back"])[f < 2.0] == 1)
    d = np.array(c["delay_sum_back"])
    assert np.allclose(d[f < 4.0], 1.0) and np.all(d[f >= 4.0] == 0.0)
    assert c["events_back"] == 1 and c["events_front"] == 0
    assert c["healthy_hours"] == pytest.approx(50 * dt / 3600)
    assert tradeoff_curve(t, stat, (0.0, 10.0), None, healthy, events, dt) is None


def _curve(fa, det, dsum, hours, events=2):
    n = TRADEOFF_FACTORS.size
    z = [0] * n
    return {"false_alarms": fa, "false_alarms_front": fa, "false_alarms_back": z,
            "healthy_hours": hours, "events_front": events,
            "events_back": 0, "detected_front": det, "detected_back": z,
            "delay_sum_front": dsum, "delay_sum_back": [0.0] * n}  # fmt: skip


def test_the_delay_at_a_rate_is_read_at_the_lowest_level_from_which_the_rate_holds():
    n = TRADEOFF_FACTORS.size
    # False alarms fall with the level, with a bump at index 30 that must not count.
    fa = [max(0, 20 - k) for k in range(n)]
    fa[30] = 3
    det = [2] * 50 + [1] * (n - 50)
    dsum = [0.1 * k for k in range(n)]
    runs = pd.DataFrame([_curve(fa, det, dsum, 1.0), _curve(fa, det, dsum, 1.0)])
    # 2 h pooled: at most 2 alarms, i.e. fa <= 1 per run, from index 19 on but for 30.
    v, lo, hi, n_ev = delay_at_rate(runs, 1.0, "delay")
    assert v == pytest.approx(0.1 * 31 / 2) and n_ev == 4
    assert lo == pytest.approx(v) and hi == pytest.approx(v)  # identical runs
    rate = delay_at_rate(runs, 1.0, "detection")[0]
    assert rate == pytest.approx(1.0)
    # A looser target moves the level down: 5 per hour -> fa <= 5 per run, from index 15.
    assert delay_at_rate(runs, 5.0, "delay")[0] == pytest.approx(0.1 * 15 / 2)
    curve = pooled_curve(runs)
    assert curve["false_alarms_per_hour"].iloc[0] == pytest.approx(20.0)
    assert curve["mean_delay_s"].iloc[60] == pytest.approx(0.1 * 60)
    # Per motor: the front carries every alarm and event here, the back none.
    assert curve["false_alarms_per_hour_front"].iloc[0] == pytest.approx(20.0)
    assert curve["false_alarms_back"].sum() == 0 and curve["events_back"].iloc[0] == 0
    assert np.isnan(curve["detection_rate_back"].iloc[0])
    assert curve["detection_rate_front"].iloc[60] == pytest.approx(0.5)
    none = pd.DataFrame([_curve(fa, det, dsum, 0.0)])
    assert delay_at_rate(none, 1.0)[0] is None


def test_the_pooled_rate_interval_is_the_poisson_ones_without_and_wider_with_clustering():
    from scipy import stats

    hours = [0.5] * 6
    even = [3, 3, 3, 3, 3, 3]
    v, lo, hi, n = rate_ci(even, hours)
    assert v == pytest.approx(6.0) and n == 6

    # No over-dispersion: the negative binomial's profile is Poisson's, whose likelihood
    # ratio interval for 18 events in 3 h is [3.64, 9.20] per hour (solved here directly).
    def deviance(r):
        return 2 * (18 * np.log(18 / (r * 3.0)) - (18 - r * 3.0))

    from scipy.optimize import brentq

    crit = stats.chi2.ppf(0.95, 1)
    want = (brentq(lambda r: deviance(r) - crit, 1.0, 6.0),
            brentq(lambda r: deviance(r) - crit, 6.0, 30.0))  # fmt: skip
    assert (lo, hi) == pytest.approx(want, rel=0.01)
    garwood = poisson_interval(18, 3.0)
    assert abs(lo - garwood[0]) < 0.1 * garwood[0] and abs(hi - garwood[1]) < 0.1 * garwood[1]
    clustered = [0, 0, 0, 0, 0, 18]
    _, lo2, hi2, _ = rate_ci(clustered, hours)
    assert lo2 < lo and hi2 > hi
    # A zero count keeps Garwood's interval: [0, 3.69 / T] at 95 %.
    assert rate_ci([0, 0], [1.0, 1.0])[2] == pytest.approx(poisson_interval(0, 2.0)[1])
    assert rate_ci([0, 0], [1.0, 1.0])[2] == pytest.approx(3.689 / 2.0, rel=1e-3)
    assert rate_ci([], [])[0] is None


@pytest.mark.parametrize("first_fault", [-1, 800])
@pytest.mark.parametrize("clear", [None, 0.2])
def test_the_one_pass_curve_equals_the_separate_kernels(walk, clear, first_fault):
    # tradeoff_curve's fused pass against latched + onsets_at_levels, motor by motor and
    # for either motor, on two different walks and thresholds.
    g, healthy = walk
    stat = np.column_stack([g, g[::-1]])
    thr = tuple(np.quantile(stat, 0.6, axis=0))  # the levels 1/100..100 x cut the walks
    c = tradeoff_curve(np.arange(g.size) * 0.01, stat, thr, clear, healthy, [], 0.01, first_fault)
    latch = clear is not None
    e = np.column_stack(
        [latched(np.ascontiguousarray(stat[:, m]), clear or 0.0, latch) / thr[m] for m in (0, 1)]
    )
    for m, motor in enumerate(("front", "back")):
        want = onsets_at_levels(
            np.ascontiguousarray(e[:, m]), healthy, TRADEOFF_FACTORS, first_fault
        )
        assert c[f"false_alarms_{motor}"] == want.tolist()
    either = onsets_at_levels(e.max(axis=1), healthy, TRADEOFF_FACTORS, first_fault)
    assert c["false_alarms"] == either.tolist()
    assert max(c["false_alarms_front"]) > 5  # the levels cut the walk many times


def test_the_one_pass_curve_equals_the_separate_kernels_on_jumps_and_exact_levels():
    # Samples that jump across many levels at once and sit exactly on levels: the bins
    # the pass walks to from the last sample's must be the bisection's.
    rng = np.random.default_rng(9)
    n = 4000
    on_level = TRADEOFF_FACTORS[rng.integers(0, TRADEOFF_FACTORS.size, n)]
    jumps = 10.0 ** rng.uniform(-3, 3, n)
    stat = np.column_stack([np.where(rng.random(n) < 0.5, on_level, jumps), jumps[::-1]])
    healthy = rng.random(n) < 0.9
    c = tradeoff_curve(np.arange(n) * 0.01, stat, (1.0, 1.0), None, healthy, [], 0.01)
    for m, motor in enumerate(("front", "back")):
        want = onsets_at_levels(np.ascontiguousarray(stat[:, m]), healthy, TRADEOFF_FACTORS)
        assert c[f"false_alarms_{motor}"] == want.tolist()
    either = onsets_at_levels(stat.max(axis=1), healthy, TRADEOFF_FACTORS)
    assert c["false_alarms"] == either.tolist()


def _edge_values(levels):
    """Levels, their neighbouring floats, bucket edges of _level_table, zeros, negatives,
    values outside the levels' range and infinities."""
    from fdi_bench.score.scoring import _BUCKET_SHIFT

    lv = np.asarray(levels, dtype=np.float64)
    near = np.concatenate([lv, np.nextafter(lv, 0.0), np.nextafter(lv, np.inf)])
    pos = lv[lv > 0]
    k = np.arange(*(pos[[0, -1]].view(np.int64) >> _BUCKET_SHIFT) + [-3, 4])
    edges = (k << _BUCKET_SHIFT).view(np.float64)  # positive floats: no NaN among them
    edges = np.concatenate([edges, np.nextafter(edges, 0.0)])
    rng = np.random.default_rng(3)
    spread = 10.0 ** rng.uniform(-6, 6, 3000)
    other = [0.0, -0.0, -1.0, -1e-300, 5e-324, 1e-300, 1e300, np.inf, -np.inf]
    return np.concatenate([near, edges, spread, other])


@pytest.mark.parametrize(
    "levels",
    [
        TRADEOFF_FACTORS,
        np.array([0.5]),
        np.array([1e-3, 1.0, 1.001, 7.0]),
        np.array([-2.0, 0.0, 3.0]),
    ],
    ids=["sweep", "one", "uneven", "not-positive"],
)
def test_the_bin_looked_up_by_bits_is_the_bisection_for_every_kind_of_value(levels):
    # Whatever the levels (a bucket holding two, none positive), the walk from the table's
    # start must land on np.searchsorted's bin (the first level >= x).
    from fdi_bench.score.scoring import _bin, _level_table

    levels = np.asarray(levels, dtype=np.float64)
    tab, k0 = _level_table(levels)
    xs = _edge_values(levels)
    got = [_bin(levels, levels.size, tab, k0, float(x)) for x in xs]
    assert got == np.searchsorted(levels, xs).tolist()


def test_the_one_pass_curve_equals_the_separate_kernels_on_bucket_edges_and_signs():
    # The trade-off pass on samples at bucket edges, next to levels, zero and negative
    # (a plug-in evaluator's statistic may be below zero): the bisection's onsets.
    xs = _edge_values(TRADEOFF_FACTORS)
    xs = xs[np.isfinite(xs)]
    rng = np.random.default_rng(11)
    stat = np.column_stack([rng.permutation(xs), rng.permutation(xs)])
    healthy = rng.random(len(xs)) < 0.95
    c = tradeoff_curve(np.arange(len(xs)) * 0.01, stat, (1.0, 1.0), None, healthy, [], 0.01)
    for m, motor in enumerate(("front", "back")):
        want = onsets_at_levels(np.ascontiguousarray(stat[:, m]), healthy, TRADEOFF_FACTORS)
        assert c[f"false_alarms_{motor}"] == want.tolist()
    either = onsets_at_levels(stat.max(axis=1), healthy, TRADEOFF_FACTORS)
    assert c["false_alarms"] == either.tolist()


@pytest.mark.parametrize("clear", [None, 0.2])
def test_the_sweep_fed_in_pieces_counts_the_onsets_of_the_whole_record(walk, clear):
    from fdi_bench.score.scoring import SweepCounts

    g, healthy = walk
    stat = np.column_stack([g, g[::-1]])
    thr = tuple(np.quantile(stat, 0.6, axis=0))
    whole = tradeoff_curve(np.arange(g.size) * 0.01, stat, thr, clear, healthy, [], 0.01)
    counts = SweepCounts(thr, clear, 0.01)
    for part in np.array_split(np.arange(g.size), [3, 700, 701, 2100]):
        counts.add(stat[part], healthy[part])
    assert counts.curve() == whole and max(whole["false_alarms"]) >= 3
    assert SweepCounts((0.0, 1.0), None, 0.01).curve() is None  # nothing to scale
