"""The headline: pooled over every fault event, ranked by the stated rule, paired
differences on the same resampled runs, rank stability, failures listed not ranked."""

from __future__ import annotations

import numpy as np
import pytest

from fdi_bench.report import format_table, markdown_report
from fdi_bench.report.headline import format_headline, headline
from fdi_bench.score.metrics import cluster_wilson_ci
from fdi_bench.score.results import Results


def _run(det, case, seed, *, events=1, detected=1, fa=0, minutes=1.0, status="ok",
         reference=False, auc=0.9):  # fmt: skip
    return {
        "case": case, "group": case, "seed": seed, "detector": det, "reference": reference,
        "calibration": "recalibrated", "status": status, "reason": "" if status == "ok" else
        "it broke", "events": events, "detected": detected, "isolated": detected,
        "false_alarms": fa, "healthy_minutes": minutes, "false_alarms_per_min": fa / minutes,
        "auc_front": auc, "auc_back": auc, "us_per_sample": 0.1, "diverged": False,
    }  # fmt: skip


def _event(det, case, seed, delay, detected=True):
    return {
        "case": case, "group": case, "seed": seed, "detector": det, "calibration":
        "recalibrated", "motor": "back", "start": 1.0, "detected": detected,
        "delay": delay if detected else None, "isolated": detected, "toggles": 1,
        "end": None, "kind": "persistent", "isolation_delay": delay if detected else None,
        "clearing_delay": None,
    }  # fmt: skip


def _results(delays: dict[str, list[float | None]], cases=("a", "b"), seeds=range(4)):
    """Each detector gets one event per run; a None delay is a missed event."""
    runs, events = [], []
    for det, ds in delays.items():
        it = iter(ds)
        for case in cases:
            for seed in seeds:
                d = next(it)
                runs.append(_run(det, case, seed, detected=int(d is not None)))
                events.append(_event(det, case, seed, d, detected=d is not None))
    for ref in ("oracle", "no-alarm"):
        for case in cases:
            for seed in seeds:
                runs.append(_run(ref, case, seed, reference=True))
    return Results("t", {"suite": "t"}, runs=runs, events=events)


def test_rates_are_pooled_over_all_events_and_the_rule_orders_rows():
    # A misses 2 of 8 events; B and C detect all, C faster than B.
    res = _results({
        "A": [0.1, None, 0.1, 0.1, None, 0.1, 0.1, 0.1],
        "B": [0.3] * 8,
        "C": [0.2] * 8,
    })  # fmt: skip
    h = headline(res)
    ranked = h[h["rank"].notna()]
    assert list(ranked["detector"]) == ["C", "B", "A"]  # detection first, then delay
    a = h.set_index("detector").loc["A"]
    assert a["detection_rate"] == pytest.approx(6 / 8)
    expected = cluster_wilson_ci([True, False, True, True, False, True, True, True],
                                 [0, 1, 2, 3, 4, 5, 6, 7])  # fmt: skip
    assert (a["detection_rate_lo"], a["detection_rate_hi"]) == pytest.approx(expected[1:3])
    assert a["median_delay_s"] == pytest.approx(0.1)
    assert set(h.loc[h["rank"].isna(), "detector"]) == {"oracle", "no-alarm"}
    assert "ranked by detection rate" in h.attrs["rule"]


def test_a_constant_paired_difference_has_a_zero_width_interval_and_a_sure_rank():
    rng = np.random.default_rng(1)
    base = list(rng.uniform(0.1, 0.5, size=8))
    res = _results({"fast": base, "slow": [d + 0.1 for d in base]})
    h = headline(res).set_index("detector")
    slow = h.loc["slow"]
    # Same runs in every resample: the delay medians differ by exactly 0.1 each time.
    assert slow["diff"] == 0.0 and slow["diff_lo"] == 0.0 and slow["diff_hi"] == 0.0
    assert slow["diff2"] == pytest.approx(0.1)
    assert slow["diff2_lo"] == pytest.approx(0.1) and slow["diff2_hi"] == pytest.approx(0.1)
    assert slow["rank_p"] == 1.0 and (slow["rank_lo"], slow["rank_hi"]) == (2, 2)


def test_rows_within_noise_swap_ranks_under_resampling():
    # Each is faster on half of the runs, by the same amount: no real difference.
    x = [0.1, 0.3, 0.1, 0.3, 0.1, 0.3, 0.1, 0.31]
    y = [0.3, 0.1, 0.3, 0.1, 0.3, 0.1, 0.3, 0.1]
    h = headline(_results({"x": x, "y": y})).set_index("detector")
    for det in ("x", "y"):
        assert h.loc[det, "rank_lo"] == 1 and h.loc[det, "rank_hi"] == 2
        assert 0.2 < h.loc[det, "rank_p"] < 0.95
    second = h[h["rank"] == 2].iloc[0]
    assert second["diff2_lo"] < 0 < second["diff2_hi"]  # the interval holds 0


def test_a_detector_with_no_usable_run_is_listed_not_ranked():
    res = _results({"good": [0.2] * 8})
    res.runs += [_run("broken", c, s, status="failed-to-load") for c in "ab" for s in range(4)]
    h = headline(res)
    assert "broken" not in set(h["detector"])
    failed = h.attrs["failed"]
    assert failed == [{"detector": "broken", "status": "failed-to-load",
                       "reason": "it broke", "failed_runs": 8, "runs": 8}]  # fmt: skip
    text = format_headline(h)
    assert "Not ranked:" in text and "broken: failed-to-load" in text


def test_the_headline_leads_the_terminal_table_and_the_markdown_report():
    res = _results({"A": [0.1] * 8, "B": [0.2] * 8})
    text = format_table(res, "table")
    assert text.index("Headline:") < text.index("Rule: within each group")
    alone = format_table(res, "table", groups=False)
    assert "Rule: within each group" not in alone and "--groups prints" in alone
    assert max(map(len, alone.splitlines())) <= 120
    assert "Rule: ranked by detection rate over every fault event" in text
    md = markdown_report(res)
    assert md.index("## Headline") < md.index("## Leaderboard (recalibrated thresholds)")
    assert "- vs #1:" in md


def test_failed_detectors_get_no_rank_in_the_group_table():
    from fdi_bench.report.tables import leaderboard

    res = _results({"good": [0.2] * 8})
    res.runs += [_run("broken", c, s, status="error") for c in "ab" for s in range(4)]
    board = leaderboard(res)
    broken = board[board["detector"] == "broken"]
    assert len(broken) == 2 and broken["rank"].isna().all()
    assert (board.loc[board["detector"] == "good", "rank"] == 1).all()


def test_tables_are_computed_once_per_state_of_the_records():
    from fdi_bench.report.tables import leaderboard

    res = _results({"A": [0.1] * 8})
    first = leaderboard(res)
    first.loc[0, "detector"] = "changed by the caller"  # a copy: the memo is untouched
    assert leaderboard(res).loc[0, "detector"] == "A"
    tables = [k for k in res.memo if k[0] == "leaderboard"]
    assert len(tables) == 1
    res.runs += [_run("B", c, s) for c in "ab" for s in range(4)]
    res.events += [_event("B", c, s, 0.05) for c in "ab" for s in range(4)]
    again = leaderboard(res)
    tables = [k for k in res.memo if k[0] == "leaderboard"]
    assert "B" in set(again["detector"]) and len(tables) == 2


def test_the_kf_intermittent_and_tradeoff_tables_are_computed_once_and_handed_out_as_copies(
    monkeypatch,
):
    # The report draws them into several files (markdown, JSON, HTML, figures): computed
    # once per state of the records, each caller getting its own copy.
    from fdi_bench.plants.helicopter import report as plant
    from fdi_bench.report import tables

    res = _results({"A": [0.1] * 8})
    calls = []
    for module, name in ((plant, "_kf_table"), (tables, "_intermittent_table"),
                         (tables, "_tradeoff_table")):  # fmt: skip
        real = getattr(module, name)
        monkeypatch.setattr(module, name, lambda *a, _r=real, _n=name: calls.append(_n) or _r(*a))
    for _ in range(3):
        for table in (plant.kf_table(res), tables.intermittent_table(res),
                      tables.tradeoff_table(res)):  # fmt: skip
            if len(table.columns):
                table.iloc[:, 0] = "changed by the caller"
    assert sorted(calls) == ["_intermittent_table", "_kf_table", "_tradeoff_table"]
    res.runs += [_run("B", c, s) for c in "ab" for s in range(4)]
    plant.kf_table(res)
    assert calls.count("_kf_table") == 2  # the records changed: computed again
    assert "changed by the caller" not in plant.kf_table(res).to_string()


def _at_budget(res: Results, budget: float) -> Results:
    """The same records as rows at a suite's false-alarm budget."""
    for r in (*res.runs, *res.events):
        r["level"] = "budget"
    res.meta["false_alarm_budget"] = budget
    return res


@pytest.mark.parametrize("timings", [(0.1, 9.0), (9.0, 0.1)])
def test_rows_equal_in_every_stated_metric_are_ordered_by_name_never_by_timing(timings):
    from fdi_bench.report.tables import leaderboard

    res = _results({"b-det": [0.2] * 8, "a-det": [0.2] * 8})
    for r in res.runs:
        if r["detector"] in ("a-det", "b-det"):
            r["us_per_sample"] = timings[r["detector"] == "b-det"]
    h = headline(res)
    assert list(h.loc[h["rank"].notna(), "detector"]) == ["a-det", "b-det"]
    board = leaderboard(res)
    for _, g in board.groupby("group"):
        assert list(g.loc[g["rank"].notna(), "detector"]) == ["a-det", "b-det"]


def test_a_row_over_the_budget_ranks_after_every_row_within_it():
    """The fastest row, with 30 false alarms in 8 healthy minutes (225/h, its interval far
    above 10/h), ranks last; a slower row with one alarm (interval reaching below the
    budget) keeps its place by detection and delay."""
    res = _results({"fast": [0.05] * 8, "slow": [0.3] * 8, "one-alarm": [0.2] * 8})
    for r in res.runs:
        if r["detector"] == "fast":
            r["false_alarms"] = 4 if r["seed"] < 3 else 3  # 30 in the 8 runs
        if r["detector"] == "one-alarm" and r["seed"] == 0 and r["case"] == "a":
            r["false_alarms"] = 1
    h = headline(_at_budget(res, 10.0))
    ranked = h[h["rank"].notna()].set_index("detector")
    assert list(ranked.index) == ["one-alarm", "slow", "fast"]
    assert bool(ranked.loc["fast", "over_budget"]) and not ranked.loc["one-alarm", "over_budget"]
    assert ranked.loc["fast", "false_alarms_per_hour_lo"] > 10.0
    assert "over budget and ranked after every row" in h.attrs["rule"]
    md = format_headline(h, markdown=True)
    assert md.count("| over |") == 1 and h.attrs["level"] == "budget"
    assert md.index("| one-alarm |") < md.index("| slow |") < md.index("| fast |")


def test_the_auc_is_pooled_the_same_way_in_the_headline_and_the_group_table():
    """The mean over every (run, motor) pair where it is defined, in both: here 16 runs of
    one group, AUCs 0.5 to 1.0 with the back motor's undefined in half of them."""
    from fdi_bench.report.tables import leaderboard

    res = _results({"A": [0.1] * 8}, cases=("a",), seeds=range(8))
    a_runs = [r for r in res.runs if r["detector"] == "A"]
    for i, r in enumerate(a_runs):
        r["auc_front"] = 0.5 + i / 14
        r["auc_back"] = None if i % 2 else 1.0
    pairs = [r["auc_front"] for r in a_runs] + [1.0] * 4
    h = headline(res).set_index("detector")
    board = leaderboard(res).set_index("detector")
    assert h.loc["A", "auc"] == pytest.approx(np.mean(pairs), rel=1e-12)
    assert board.loc["A", "auc"] == pytest.approx(np.mean(pairs), rel=1e-12)
    assert board.loc["A", "auc_lo"] < board.loc["A", "auc"] < board.loc["A", "auc_hi"]
