import math

import numpy as np
import pytest

from fdi_bench.score.metrics import median_ci, wilson_ci
from fdi_bench.score.scoring import event_metrics, roc_auc, sample_metrics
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


def _episodes(alarm, truth, healthy, allow_n):
    """The false-alarm scoring written out plainly, episode by episode: (onsets, false-
    alarm samples, excused clearing samples). In each healthy stretch, an alarm on at its
    first sample that was on just before it, after a fault, is that fault's clearing
    (excused until ``allow_n`` samples after the last fault's end, then false-alarm time);
    any other alarm episode in the stretch is one onset and all of its time."""
    a, f = alarm.any(axis=1), truth.any(axis=1)
    n = len(a)
    ends = [k for k in range(1, n) if f[k - 1] and not f[k]]
    onsets = fa = excused = 0
    k = 0
    while k < n:
        if not healthy[k] or (k > 0 and healthy[k - 1]):
            k += 1
            continue
        s = k
        e = s
        while e < n and healthy[e]:
            e += 1
        seen = bool(f[:s].any())
        deadline = max([x for x in ends if x <= s], default=-(10**9)) + allow_n
        j = s
        if a[s]:
            while j < e and a[j]:
                j += 1
            if seen and s > 0 and a[s - 1]:
                excused += sum(1 for i in range(s, j) if i < deadline)
                fa += sum(1 for i in range(s, j) if i >= deadline)
            else:
                onsets += 1
                fa += j - s
        while j < e:
            if a[j]:
                onsets += 1
                i = j
                while j < e and a[j]:
                    j += 1
                fa += j - i
            else:
                j += 1
        k = e
    return onsets, fa, excused


@pytest.mark.parametrize("seed", range(4))
def test_confusion_and_false_alarms_equal_plain_counts_on_random_runs(seed):
    """Against counts made independently: numpy's bincount of the labels, and the alarm
    episodes of each healthy stretch counted one by one (:func:`_episodes`)."""
    rng = np.random.default_rng(seed)
    n = 20_000

    # Stretches of random length: the labels change now after one sample, now after many.
    def stretches(p):
        return np.repeat(rng.random(n) < p, rng.integers(1, 300, n))[:n]

    alarm = np.column_stack([stretches(0.3), stretches(0.2)])
    truth = np.column_stack([stretches(0.4), stretches(0.1)])
    mask = stretches(0.8)
    healthy = mask & ~truth.any(axis=1)
    t = np.arange(n) * DT
    allow = 12
    rec = sample_metrics(t, alarm, truth, 0.0, 0.0, DT, mask=mask, healthy=healthy,
                         allowance=allow * DT)  # fmt: skip
    code = 4 * (truth[:, 0] + 2 * truth[:, 1]) + alarm[:, 0] + 2 * alarm[:, 1]
    conf = np.bincount(code[mask], minlength=16).reshape(4, 4)
    labels = ("none", "front", "back", "both")
    got = np.array([[rec[f"conf_{a}_{b}"] for b in labels] for a in labels])
    np.testing.assert_array_equal(got, conf)
    onsets, fa, excused = _episodes(alarm, truth, healthy, allow)
    assert excused > 0 and fa > 0  # both kinds of alarm time occur
    assert rec["false_alarms"] == onsets
    assert rec["false_alarm_fraction"] == fa / healthy.sum()
    assert rec["clearing_seconds"] == pytest.approx(excused * DT)
    assert rec["false_alarm_seconds"] == pytest.approx(fa * DT)
    assert rec["healthy_minutes"] == pytest.approx(healthy.sum() * DT / 60)
    # Without a fault in the run, every stretch that starts alarmed is an onset.
    none = np.zeros_like(truth)
    rec = sample_metrics(t, alarm, none, 0.0, 0.0, DT, mask=mask, healthy=mask)
    on = mask & alarm.any(axis=1)
    assert rec["false_alarms"] == int(np.count_nonzero(on & ~np.r_[False, on[:-1]]))


def test_a_latched_alarm_carried_into_a_healthy_stretch_and_a_second_event():
    """An alarm that rises in a first fault and never falls: the first event is detected,
    the second is carried (missed), no healthy stretch gets an onset, and the on-time
    past the clearing allowance after each fault's end is false-alarm time."""
    truth = _truth(front=[(30, 35), (50, 55)])
    alarm = np.zeros_like(truth)
    alarm[(T >= 31) & (T < 60), 0] = True
    evs = [
        FaultEvent("front", "intermittent", 30, 35),
        FaultEvent("front", "intermittent", 50, 55),
    ]
    first, second = event_metrics(T, alarm, truth, evs, 20.0, 100.0)
    assert first["detected"] and first["delay"] == pytest.approx(1.0) and not first["carried"]
    assert second["carried"] and not second["detected"] and second["delay"] is None
    assert first["clearing_delay"] == pytest.approx(25.0)  # it falls at 60 s
    assert second["clearing_delay"] == pytest.approx(5.0)
    rec = sample_metrics(T, alarm, truth, 20.0, 1.0, DT, allowance=2.0)
    assert rec["false_alarms"] == 0
    # Healthy: 20-30, 36-50 and 56-100 s. Excused: 36-37 and 56-57 s (2 s after each end).
    assert rec["clearing_seconds"] == pytest.approx(2.0)
    assert rec["false_alarm_seconds"] == pytest.approx((50 - 37) + (60 - 57))
    assert rec["healthy_minutes"] == pytest.approx((10 + 14 + 44) / 60)


def test_an_event_carried_is_detected_when_its_alarm_falls_and_rises_again():
    truth = _truth(back=[(30, 40), (45, 60)])
    alarm = np.zeros_like(truth)
    alarm[(T >= 31) & (T < 47), 1] = True  # carried into the second event...
    alarm[(T >= 48.5) & (T < 61), 1] = True  # ...then falls and rises at 48.5 s
    evs = [FaultEvent("back", "intermittent", 30, 40), FaultEvent("back", "intermittent", 45, 60)]
    _, second = event_metrics(T, alarm, truth, evs, 20.0, 100.0)
    assert second["carried"] and second["detected"]
    assert second["delay"] == pytest.approx(3.5) and second["toggles"] == 1
    # The rise at 48.5 s is inside a fault: no false alarm. An alarm on when settled time
    # begins, with no fault before, is one onset.
    rec = sample_metrics(T, alarm, truth, 20.0, 1.0, DT, allowance=2.0)
    assert rec["false_alarms"] == 0
    early = np.zeros_like(truth)
    early[(T >= 10) & (T < 25), 0] = True
    assert sample_metrics(T, early, truth, 20.0, 1.0, DT)["false_alarms"] == 1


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


def test_auc_equals_the_rank_sum_formula_bit_for_bit_with_ties():
    """The counted U is the rank sum (average ranks of ties) minus n_pos (n_pos + 1) / 2."""
    from scipy.stats import rankdata

    rng = np.random.default_rng(11)
    for n, levels in ((50, 5), (5_000, 40), (100_000, 10**9)):
        score = rng.integers(-levels, levels, n) * 0.25  # signs fold together under |.|
        label = rng.random(n) < 0.3
        n_pos, n_neg = int(label.sum()), int((~label).sum())
        ranks = rankdata(np.abs(score))
        want = (ranks[label].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg)
        assert roc_auc(score, label) == want


def test_wilson_interval_matches_the_formula():
    p, lo, hi, n = wilson_ci(8, 10)
    z = 1.959963984540054
    c = (0.8 + z * z / 20) / (1 + z * z / 10)
    h = z * math.sqrt(0.8 * 0.2 / 10 + z * z / 400) / (1 + z * z / 10)
    assert (p, n) == (0.8, 10) and lo == pytest.approx(c - h) and hi == pytest.approx(c + h)


def test_median_interval_contains_the_median_and_ignores_missing():
    med, lo, hi, n = median_ci([1.0, None, 2.0, 3.0, float("nan"), 10.0])
    assert n == 4 and med == 2.5 and lo <= med <= hi


def test_the_clustered_rate_is_wilson_when_each_run_has_one_event():
    from fdi_bench.score.metrics import cluster_wilson_ci

    outcomes = [True, True, False, True, True, False, True]
    assert cluster_wilson_ci(outcomes, list(range(7))) == wilson_ci(5, 7)
    assert cluster_wilson_ci(outcomes, None) == wilson_ci(5, 7)


def test_the_clustered_rate_counts_runs_when_all_events_agree():
    from fdi_bench.score.metrics import cluster_wilson_ci

    # 3 runs x 2 events, all detected: no spread to measure, so 3 effective outcomes.
    p, lo, hi, n = cluster_wilson_ci([True] * 6, [0, 0, 1, 1, 2, 2])
    assert (p, n) == (1.0, 6)
    assert (lo, hi) == pytest.approx(wilson_ci(3, 3)[1:3])
    assert lo < wilson_ci(6, 6)[1]  # wider than pooling the 6 events


def test_the_clustered_rate_uses_the_design_effect_by_hand():
    from fdi_bench.score.metrics import cluster_wilson_ci

    # 4 runs of 5 events, each run all-or-nothing: hits 5, 0, 5, 5, p = 0.75.
    # var_cluster = 4/3 * (1.25^2 * 3 + 3.75^2) / 20^2 = 0.0625; var_binomial = 0.009375;
    # deff = 6.67, capped at 5 events per run: n_eff = 4, so Wilson(3 of 4).
    outcomes = [True] * 5 + [False] * 5 + [True] * 10
    clusters = [0] * 5 + [1] * 5 + [2] * 5 + [3] * 5
    p, lo, hi, n = cluster_wilson_ci(outcomes, clusters)
    assert (p, n) == (0.75, 20)
    assert (lo, hi) == pytest.approx(wilson_ci(3, 4)[1:3])
    # Runs of one hit and one miss each: no spread between runs, deff 1, Wilson(4 of 8).
    p, lo, hi, n = cluster_wilson_ci([True, False] * 4, [0, 0, 1, 1, 2, 2, 3, 3])
    assert (lo, hi) == pytest.approx(wilson_ci(4, 8)[1:3])


def test_weighted_medians_equal_the_median_of_the_repeated_sample():
    from fdi_bench.score.metrics import weighted_medians

    rng = np.random.default_rng(3)
    values = rng.normal(size=9)
    weights = rng.integers(0, 4, size=(200, 9))
    weights[0] = 0
    got = weighted_medians(values, weights)
    assert np.isnan(got[0])
    for w, g in zip(weights[1:], got[1:], strict=True):
        assert g == pytest.approx(np.median(np.repeat(values, w)))


def test_the_median_interval_resamples_runs_not_events():
    # Three runs of ten equal delays: a resample of the events keeps about ten of each, a
    # resample of the runs can be mostly the first or the last.
    values = [1.0] * 10 + [2.0] * 10 + [3.0] * 10
    runs = [0] * 10 + [1] * 10 + [2] * 10
    med, lo, hi, n = median_ci(values, clusters=runs)
    assert (med, n) == (2.0, 30) and (lo, hi) == (1.0, 3.0)
    _, lo_ev, hi_ev, _ = median_ci(values)
    assert 1.0 < lo_ev and hi_ev < 3.0


def test_values_from_one_run_get_no_median_interval_and_one_effective_outcome():
    from fdi_bench.score.metrics import cluster_wilson_ci

    med, lo, hi, n = median_ci([23.05, 30.3], clusters=[4, 4])
    assert (med, lo, hi, n) == (pytest.approx(26.675), None, None, 2)
    p, lo, hi, n = cluster_wilson_ci([True, False, True], [0, 0, 0])
    assert (p, n) == (pytest.approx(2 / 3), 3)
    assert (lo, hi) == pytest.approx(wilson_ci(2 / 3, 1)[1:3])


def test_the_roc_curve_counts_each_class_above_each_threshold():
    from fdi_bench.score.scoring import roc_curve

    rng = np.random.default_rng(3)
    score = np.round(rng.normal(size=2000), 1)  # many ties
    label = rng.random(2000) < 0.3
    fpr, tpr = roc_curve(score, label, points=50)
    s = np.abs(score)
    thr = np.unique(np.quantile(s, np.linspace(0, 1, 50)))[::-1]
    want_tpr = [np.count_nonzero(label & (s > th)) / label.sum() for th in thr]
    want_fpr = [np.count_nonzero(~label & (s > th)) / (~label).sum() for th in thr]
    assert np.array_equal(tpr, [0.0, *want_tpr, 1.0])
    assert np.array_equal(fpr, [0.0, *want_fpr, 1.0])


def test_closed_loop_quality_is_taken_over_the_samples_from_the_first_fault_on(paper_trace):
    from fdi_bench.score.scoring import closed_loop_quality

    tr, after = paper_trace, 30.0
    q = closed_loop_quality(tr, after, 7.5)
    w = tr.time >= after  # the definition: every sample at or after ``after``
    ang = np.degrees(tr.states[w, :3])
    V = tr.inputs[w]
    assert q["rms_eps_deg"] == float(np.sqrt(np.mean(ang[:, 0] ** 2)))
    assert q["peak_theta_deg"] == float(np.max(np.abs(ang[:, 2])))
    assert q["effort_dev_rms_V"] == float(np.sqrt(np.mean((V - 7.5) ** 2)))
    assert closed_loop_quality(tr, tr.time[-1] + 1.0, 7.5) == {"cl_after": tr.time[-1] + 1.0}


def _closed_loop_quality_in_numpy(trace, after: float, v_eq: float) -> dict:
    """The definition, in numpy expressions (the harness's first version)."""
    w = trace.time >= after
    rec = {"cl_after": float(after)}
    if not w.any():
        return rec
    ang = np.degrees(trace.states[w, :3])
    for i, n in enumerate(("eps", "rho", "theta")):
        rec[f"rms_{n}_deg"] = float(np.sqrt(np.mean(ang[:, i] ** 2)))
        rec[f"peak_{n}_deg"] = float(np.max(np.abs(ang[:, i])))
    V = trace.inputs[w]
    rec["effort_rms_V"] = float(np.sqrt(np.mean(V**2)))
    rec["effort_dev_rms_V"] = float(np.sqrt(np.mean((V - v_eq) ** 2)))
    k = max(1, int(round(0.5 / trace.dt)))
    if V.shape[0] > k:
        c = np.cumsum(np.vstack([np.zeros((1, 2)), V]), axis=0)
        avg = (c[k:] - c[:-k]) / k
        rec["chattering_V"] = float(np.sqrt(np.mean((V[k - 1 :] - avg) ** 2)))
    rec["saturated_fraction"] = float(np.mean(np.abs(V) >= trace.scenario.actuator.V_max - 1e-9))
    return rec


@pytest.mark.parametrize("after", [10.0, 99.9999])
def test_closed_loop_quality_equals_its_numpy_definition_bit_for_bit(
    paper_trace, persistent_traces, kf_traces, after
):  # fmt: skip
    from fdi_bench.score.scoring import closed_loop_quality

    traces = [paper_trace, persistent_traces["back"], kf_traces["0.2"]]
    for tr in traces:
        assert closed_loop_quality(tr, after, 7.5) == _closed_loop_quality_in_numpy(tr, after, 7.5)


def test_closed_loop_quality_keeps_a_nan_angle_and_counts_saturation(paper_trace):
    import dataclasses

    from fdi_bench.score.scoring import closed_loop_quality

    states = paper_trace.states.copy()
    states[600_000, 1] = np.nan  # a NaN peak, as np.max gives it
    inputs = paper_trace.inputs.copy()
    inputs[700_000:700_010] = 12.0  # at the supply
    tr = dataclasses.replace(paper_trace, states=states, inputs=inputs)
    q = closed_loop_quality(tr, 10.0, 7.5)
    assert math.isnan(q["peak_rho_deg"]) and math.isnan(q["rms_rho_deg"])
    assert q == pytest.approx(_closed_loop_quality_in_numpy(tr, 10.0, 7.5), nan_ok=True)
    assert q["saturated_fraction"] >= 20 / inputs[tr.time >= 10.0].size


def test_masked_gathers_give_numpys_values_and_so_the_same_means_bit_for_bit():
    # The offset and the estimate RMSE per motor gather a column of an (n, 2) array in one
    # pass: the same values, in the same order, as numpy's boolean indexing (NaN kept).
    from fdi_bench.score.scoring import masked, masked_square_error

    rng = np.random.default_rng(8)
    n = 100_003
    scores = rng.normal(size=(n, 2)) * 1e3
    est = rng.normal(size=n)
    est[[5, 77, 9000]] = np.nan, np.inf, -0.0
    mask = rng.random(n) < 0.7
    mask[:1000] = False  # a settling stretch
    truth = rng.normal(size=n)[mask]
    for m in (0, 1):
        col = scores[:, m]  # strided
        got = masked(col, mask, int(mask.sum()))
        assert got.flags.c_contiguous
        assert got.tobytes() == col[mask].tobytes()
        assert np.mean(got) == np.mean(col[mask])
    sq = masked_square_error(est, mask, truth)
    want = (est[mask] - truth) ** 2
    assert sq.tobytes() == want.tobytes()
    ok = np.isfinite(want)
    assert np.mean(sq[ok]) == np.mean(want[ok])
    assert masked(col, np.zeros(n, dtype=bool), 0).size == 0


def _clustered_runs(rng, rate, kind):
    """A suite's healthy time as 60 runs of 0.3-2 minutes and 3 of 10 minutes (streamed
    healthy flight), with false alarms that cluster: in bursts of a geometric number of
    onsets (mean 3), or at rates that differ from run to run (gamma, shape 0.3)."""
    t = np.concatenate([rng.uniform(0.3, 2.0, 60) / 60, np.full(3, 10 / 60)])
    if kind == "bursts":
        n = rng.poisson(rate * t / 3)
        return np.array([rng.geometric(1 / 3, m).sum() if m else 0 for m in n]), t
    return rng.poisson(rng.gamma(0.3, rate / 0.3, t.size) * t), t


@pytest.mark.parametrize("kind", ["bursts", "rates"])
@pytest.mark.parametrize("rate", [10.0, 50.0])
@pytest.mark.slow
def test_the_false_alarm_interval_covers_the_true_rate_95_percent_of_the_time(kind, rate):
    """Coverage of the run-level interval over 500 simulated suites: between 92 and 98 %
    (the binomial standard error of the estimate is about 1 %)."""
    from fdi_bench.score.metrics import rate_ci

    rng = np.random.default_rng(int(rate) + (kind == "rates"))
    hits = 0
    for _ in range(500):
        counts, hours = _clustered_runs(rng, rate, kind)
        _, lo, hi, _ = rate_ci(counts, hours)
        hits += lo <= rate <= hi
    assert 0.92 <= hits / 500 <= 0.98, hits / 500


@pytest.mark.parametrize("seed", range(3))
def test_the_sample_counts_fed_in_pieces_equal_those_of_the_whole_run(seed):
    """A long healthy flight is scored piece by piece: the counts, carried from one piece
    to the next (the alarm on at a cut, a clearing deadline past it), are the whole run's."""
    from fdi_bench.score.scoring import SampleCounts

    rng = np.random.default_rng(seed)
    n = 30_000

    def stretches(p):
        return np.repeat(rng.random(n) < p, rng.integers(1, 400, n))[:n]

    alarm = np.column_stack([stretches(0.3), stretches(0.2)])
    truth = np.column_stack([stretches(0.3), stretches(0.1)])
    mask = stretches(0.8)
    healthy = mask & ~truth.any(axis=1)
    whole = sample_metrics(np.arange(n) * DT, alarm, truth, 0.0, 0.0, DT, mask=mask,
                           healthy=healthy, allowance=15 * DT)  # fmt: skip
    counts = SampleCounts(15 * DT, DT)
    for part in np.array_split(np.arange(n), [1, 5000, 5001, 17_777]):
        counts.add(alarm[part], truth[part], mask[part], healthy[part])
    assert counts.record() == whole and whole["false_alarms"] > 10
