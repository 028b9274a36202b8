"""Evaluators crossed with detectors in a suite run: rows, fitted levels, caching."""

import numpy as np
import pandas as pd
import pytest

import fdi_bench
from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.plan import calibration_scenario
from fdi_bench.bench.suite import suite_from_dict
from fdi_bench.bench.tasks import TIMING_FIELDS
from fdi_bench.evaluate.registry import get_evaluator
from fdi_bench.score.metrics import TRADEOFF_FACTORS

SHORT = {
    "id": "short-back",
    "description": "short back fault",
    "duration": 12.0,
    "initial_state_deg": [3.0, 5.0, -2.0, 0.0, 0.0, 0.0],
    "faults": [{"motor": "back", "kind": "persistent", "gamma": 0.7, "start": 8.0}],
}
DET = "kalman[q_fault=0.1,mu=0.2]"


def _suite(evaluators):
    from fdi_bench.sim.scenario import scenario_from_dict

    sc = scenario_from_dict(SHORT, source="<test>")
    data = {
        "seeds": 2,
        "calibration_seeds": 2,
        "settling": 4.0,
        "transition": 1.0,
        "detectors": [DET],
        "evaluators": evaluators,
        "cases": [{"scenario": "paper"}],
    }
    s = suite_from_dict(data, source="<test>")
    case = type(s.cases[0])(sc.id, sc, "short")
    return type(s)(**{**s.__dict__, "cases": (case,)})


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("ev")
    plain = _own(pd.DataFrame(run_suite(_suite([]), progress=False).runs))
    crossed = run_suite(_suite(["threshold", "cusum"]), out=str(out), progress=False)
    again = run_suite(_suite(["threshold", "cusum"]), out=str(out), progress=False)
    return plain, _frames(crossed), _frames(again)


def _own(df, level="own"):
    return df[df["level"] == level].reset_index(drop=True)


class _frames:
    """A run's records at the rows' own levels (``runs``, ``events``) and at the suite's
    false-alarm budget (``budget``, ``budget_events``)."""

    def __init__(self, res):
        runs, events = pd.DataFrame(res.runs), pd.DataFrame(res.events)
        self.runs, self.events, self.meta = _own(runs), _own(events), res.meta
        self.budget, self.budget_events = _own(runs, "budget"), _own(events, "budget")
        self.curves = pd.DataFrame(res.curves)


def _strip(df):
    return df.drop(columns=[c for c in TIMING_FIELDS if c in df]).reset_index(drop=True)


@pytest.mark.slow
def test_the_decision_rule_rows_are_unchanged_and_each_evaluator_adds_its_own(runs):
    plain, crossed, _ = runs
    runs_ = crossed.runs
    base = runs_[runs_["evaluator"].isna()] if "evaluator" in runs_ else runs_
    cols = list(plain.columns)
    a = _strip(plain[cols].sort_values(["detector", "seed"]))
    b = _strip(base[cols].sort_values(["detector", "seed"]))
    assert a.astype(str).equals(b.astype(str))
    cusum = runs_[runs_["evaluator"] == "cusum"]
    assert sorted(cusum["detector"].unique()) == [f"{DET} + cusum"]  # no reference rows
    assert (cusum["status"] == "ok").all() and len(cusum) == 2


def _calibration_scores(suite):
    """The detector's settled scores on each calibration run, computed here directly, and
    the sample period."""
    cs = calibration_scenario(suite.cases[0].scenario, "recalibrated")
    det = fdi_bench.get_detector(DET)
    parts = []
    for seed in suite.calibration_seed_list:
        tr = fdi_bench.simulate(cs, seed)
        parts.append(det.run(tr).scores[tr.time >= suite.settling])
    return parts, tr.dt


@pytest.mark.slow
def test_evaluator_levels_are_fitted_on_every_calibration_seeds_settled_scores(runs):
    _, crossed, _ = runs
    parts, dt = _calibration_scores(_suite(["cusum"]))
    ev = get_evaluator("cusum").calibrate(parts, dt)
    row = crossed.runs[crossed.runs["evaluator"] == "cusum"].iloc[0]
    assert [row["threshold_front"], row["threshold_back"]] == pytest.approx(ev.thresholds_)
    assert row["evaluator_calibration"] == ev.calibration_["method"]


@pytest.mark.slow
def test_the_rows_at_the_budget_are_fitted_for_half_of_it_per_motor_on_the_same_flight(runs):
    """The suite's rule as far[per_hour=B/2] (its confirm and hold) and each evaluator
    with per_hour = B/2, fitted on the calibration runs' settled scores: the rows at the
    default budget of 10 false alarms per hour of either motor."""
    _, crossed, _ = runs
    suite = _suite(["cusum"])
    assert suite.false_alarm_budget == 10.0
    parts, dt = _calibration_scores(suite)
    for name, spec in ((DET, "far[per_hour=5]"), (f"{DET} + cusum", "cusum[per_hour=5]")):
        ev = get_evaluator(spec).calibrate(parts, dt)
        rows = crossed.budget[crossed.budget["detector"] == name]
        assert len(rows) == 2 and (rows["status"] == "ok").all()
        for _, row in rows.iterrows():
            assert [row["threshold_front"], row["threshold_back"]] == pytest.approx(
                ev.thresholds_, rel=1e-12
            )
            assert row["evaluator_target_per_hour"] == 5.0
    # The references bound the rule's rows at the budget too; no evaluator row of theirs.
    refs = crossed.budget[crossed.budget["reference"]]
    assert sorted(refs["detector"].unique()) == ["no-alarm", "oracle"]
    assert len(crossed.budget) == 2 * 4  # 2 seeds x (rule, cusum, oracle, no-alarm)


@pytest.mark.slow
def test_a_second_run_on_the_same_folder_computes_nothing(runs):
    _, crossed, again = runs
    assert again.meta["records_computed"] == 0
    cols = [c for c in crossed.runs.columns if c not in TIMING_FIELDS]
    a = crossed.runs[cols].sort_values(["detector", "seed"]).reset_index(drop=True)
    b = again.runs[cols].sort_values(["detector", "seed"]).reset_index(drop=True)
    assert a.astype(str).equals(b.astype(str))


@pytest.mark.slow
def test_alarms_start_after_settling_and_the_fault_is_detected(runs):
    _, crossed, _ = runs
    ev = crossed.events[crossed.events["detector"] == f"{DET} + cusum"]
    assert len(ev) == 2 and ev["detected"].all()
    assert np.all(ev["delay"] < 1.0)


@pytest.mark.slow
def test_the_sweep_at_the_calibrated_level_gives_each_rows_own_alarms(runs):
    """At factor 1 the sweep's level is the row's own: the decision rule (no confirm or
    hold; bare ``threshold`` is that row) and CUSUM (latched until 0) raise the same false
    alarms and detect with the same delays."""
    _, crossed, _ = runs
    j = int(np.flatnonzero(TRADEOFF_FACTORS == 1.0)[0])
    assert set(crossed.curves["detector"]) == {f"{DET} + cusum", DET}
    for _, c in crossed.curves.iterrows():
        run = crossed.runs[
            (crossed.runs["detector"] == c["detector"]) & (crossed.runs["seed"] == c["seed"])
        ].iloc[0]
        ev = crossed.events[
            (crossed.events["detector"] == c["detector"]) & (crossed.events["seed"] == c["seed"])
        ]
        assert c["false_alarms"][j] == run["false_alarms"]
        assert c["healthy_hours"] * 60 == pytest.approx(run["healthy_minutes"])
        assert c["detected_back"][j] == ev["detected"].sum() == run["detected"]
        assert c["delay_sum_back"][j] == pytest.approx(ev["delay"].sum())
        # Far below the level every healthy stretch is one long alarm; far above, none.
        assert c["false_alarms"][0] >= 1 and c["detected_back"][-1] <= c["detected_back"][j]


@pytest.mark.slow
def test_the_targets_table_sets_the_achieved_rate_beside_the_target(runs, tmp_path):
    from fdi_bench.report.records import load_results, save_results
    from fdi_bench.report.tables import targets_table

    res = run_suite(_suite(["cusum[per_hour=5]"]), out=str(tmp_path), progress=False)
    save_results(res, tmp_path)
    t = targets_table(load_results(tmp_path)).set_index("detector")
    name = f"{DET} + cusum[per_hour=5]"
    row = t.loc[name]
    cus = _own(pd.DataFrame(res.runs))
    cus = cus[cus["detector"] == name]
    curves = pd.DataFrame(res.curves)
    curves = curves[curves["detector"] == name]
    j = int(np.flatnonzero(TRADEOFF_FACTORS == 1.0)[0])
    per_motor = sum(c["false_alarms_front"][j] + c["false_alarms_back"][j]
                    for _, c in curves.iterrows())  # fmt: skip
    hours = cus["healthy_minutes"].sum() / 60
    assert row["target_per_hour"] == 5.0 and row["runs"] == 2
    assert row["false_alarms"] == per_motor
    assert row["achieved_per_hour"] == pytest.approx(per_motor / (2 * hours))
    assert row["either_per_hour"] == pytest.approx(cus["false_alarms"].sum() / hours)
    lo, hi = row["lo"], row["hi"]
    assert lo <= row["achieved_per_hour"] <= hi
    assert row["target"] == ("met" if lo <= 5.0 <= hi else "below" if hi < 5.0 else "above")
    fit = cus.iloc[0]
    cal = fit["evaluator_calibration_alarms_front"] + fit["evaluator_calibration_alarms_back"]
    assert row["calibration_per_hour"] == pytest.approx(cal / (2 * row["calibration_hours"]))
    assert DET not in t.index  # the decision rule has no rate target


@pytest.mark.slow
def test_a_long_calibration_in_pieces_fits_what_the_whole_long_runs_give(monkeypatch):
    """calibration_duration: each fault-free run is simulated and scored in pieces (the
    detector resuming), and the levels equal those fitted on the runs simulated whole."""
    import dataclasses

    from fdi_bench.bench import tasks

    monkeypatch.setattr(tasks, "FIT_PIECE", 7.0)  # 40 s in six pieces
    suite = dataclasses.replace(_suite(["far[per_hour=200]", "cusum"]), calibration_duration=40.0)
    res = run_suite(suite, progress=False)
    runs_ = _own(pd.DataFrame(res.runs))
    cs = calibration_scenario(suite.cases[0].scenario, "recalibrated")
    cs = cs.with_changes({"duration": 40.0})
    parts = []
    for seed in suite.calibration_seed_list:
        tr = fdi_bench.simulate(cs, seed)
        parts.append(fdi_bench.get_detector(DET).run(tr).scores[tr.time >= suite.settling])
    for spec in ("far[per_hour=200]", "cusum"):
        ev = get_evaluator(spec).calibrate(parts, tr.dt)
        row = runs_[runs_["detector"] == f"{DET} + {ev.display_name}"].iloc[0]
        assert [row["threshold_front"], row["threshold_back"]] == pytest.approx(
            ev.thresholds_, rel=1e-12
        )
        assert row["evaluator_calibration_hours"] == pytest.approx(2 * 36.0 / 3600)
        assert row["evaluator_calibration"] == ev.calibration_["method"]
    assert res.meta["calibration_duration"] == 40.0


@pytest.mark.slow
def test_the_estimate_noise_is_the_std_of_the_estimates_in_healthy_settled_time(runs):
    _, crossed, _ = runs
    suite = _suite([])
    for seed in suite.evaluation_seeds:
        tr = fdi_bench.simulate(suite.cases[0].scenario, seed)
        est = fdi_bench.get_detector(DET).run(tr).estimates
        healthy = (tr.time >= suite.settling) & (tr.time < 8.0)  # the fault starts at 8 s
        want = np.mean([np.std(est[f"dV_{m}"][healthy]) for m in ("front", "back")])
        row = crossed.runs[(crossed.runs["detector"] == DET) & (crossed.runs["seed"] == seed)]
        assert row["estimate_noise_V"].iloc[0] == pytest.approx(want, rel=1e-9)


@pytest.mark.slow
def test_two_simultaneous_faults_are_isolated_with_the_restarted_cusum():
    """Page's restart with a hold keeps both motors' alarms on through simultaneous
    faults (each statistic signals again every few samples), so the pattern (both) is
    right; and each clears within a hold after the faults end."""
    from fdi_bench.sim.scenario import scenario_from_dict

    both = {
        "id": "both", "duration": 24.0, "initial_state_deg": [3.0, 5.0, -2.0, 0.0, 0.0, 0.0],
        "faults": [
            {"motor": "front", "kind": "intermittent", "gamma": 0.7, "intervals": [[9.0, 15.0]]},
            {"motor": "back", "kind": "intermittent", "gamma": 0.7, "intervals": [[9.0, 15.0]]},
        ],
    }  # fmt: skip
    s = _suite(["cusum[restart=True,hold=0.5]"])
    case = type(s.cases[0])("both", scenario_from_dict(both, source="<test>"), "simultaneous")
    suite = type(s)(**{**s.__dict__, "cases": (case,), "detectors": ("diff-residual",)})
    res = _frames(run_suite(suite, progress=False))
    for events in (res.events, res.budget_events):
        ev = events[events["detector"] == "diff-residual + cusum[restart=True]"]  # hold 0.5
        assert len(ev) == 2 * 2  # both motors, two seeds
        assert ev["detected"].all() and ev["isolated"].all() and not ev["carried"].any()
        assert (ev["clearing_delay"] < 1.5).all()  # the hold and the last re-signal
    curves = res.curves
    assert not curves["detector"].str.contains("restart").any()  # not swept: level-bound


@pytest.mark.slow
def test_an_evaluator_rows_time_is_its_own_and_its_detector_time_that_of_the_detector(runs):
    _, crossed, _ = runs
    rows = crossed.runs
    rule = rows[rows["detector"] == DET]
    cusum = rows[rows["detector"] == f"{DET} + cusum"]
    assert len(rule) and len(cusum)
    assert rule["evaluator_us_per_sample"].isna().all()  # the harness's own rule
    assert (cusum["evaluator_us_per_sample"] > 0).all()
    # The detector's time is the same measurement on each of its rows.
    by_run = ["case", "seed", "calibration"]
    pair = rule.merge(cusum, on=by_run, suffixes=("", "_cusum"))
    assert (pair["us_per_sample"] == pair["us_per_sample_cusum"]).all()
    # At the budget every row, the rule's included, is an evaluator's.
    assert (crossed.budget["evaluator_us_per_sample"] > 0).all()
