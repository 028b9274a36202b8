"""Explained anomalies: the suite's notes where their rows appear, and notes read off the
records for silent rows and chattering alarms."""

from __future__ import annotations

import pytest

from fdi_bench.bench.suite import load_suite
from fdi_bench.report.notes import result_notes
from fdi_bench.score.results import Results
from fdi_bench.sim.scenario import ScenarioError


def _row(det, group, detection, auc, events=3, reference=False):
    return {"detector": det, "group": group, "detection_rate": detection, "auc": auc,
            "events": events, "runs": 3, "ok_runs": 3, "reference": reference}  # fmt: skip


def _events(det, toggles):
    return [{"detector": det, "calibration": "recalibrated", "detected": True, "toggles": t}
            for t in toggles]  # fmt: skip


def test_a_suite_note_is_shown_only_where_its_row_or_group_appears():
    meta = {"notes": {"quiet": "explained here", "enc": "the encoders", "absent": "never"}}
    board = [_row("quiet", "g", 0.0, 0.5), _row("other", "enc", 0.0, 0.9)]
    notes = result_notes(Results("s", meta), board)
    assert "`quiet`: explained here" in notes and "`enc`: the encoders" in notes
    assert not any("never" in n for n in notes)
    # Explained rows and groups get no generated note on top.
    assert len(notes) == 2


def test_a_silent_row_is_told_apart_by_whether_its_scores_separate():
    board = [
        _row("high", "g1", 0.0, 0.93),
        _row("high", "g2", 0.0, 0.81),
        _row("flat", "g1", 0.0, 0.52),
        _row("fine", "g1", 1.0, 0.99),
        _row("free", "fault-free", 0.0, None, events=0),  # no fault to detect: no note
        _row("no-alarm", "g1", 0.0, 0.5, reference=True),
    ]
    notes = result_notes(Results("s", {}), board)
    assert len(notes) == 2
    high = next(n for n in notes if n.startswith("`high`"))
    assert "*g1* and *g2*" in high and "AUC 0.81-0.93" in high and "threshold lies above" in high
    flat = next(n for n in notes if n.startswith("`flat`"))
    assert "barely respond" in flat and "AUC 0.52" in flat


@pytest.mark.parametrize("hold, hint", [(0.0, True), (0.5, False)])
def test_chattering_alarms_are_noted_with_the_hold_hint_only_for_a_rule_without_hold(hold, hint):
    events = _events("chatty", [4, 9, 12]) + _events("chatty + cusum", [8, 9, 10])
    events += _events("calm", [1, 1, 7])  # median 1: no note
    res = Results("s", {"decision": {"hold": hold}}, events=events)
    board = [_row(d, "g", 1.0, 0.99) for d in ("chatty", "chatty + cusum", "calm")]
    notes = result_notes(res, board)
    assert len(notes) == 2
    chatty = next(n for n in notes if n.startswith("`chatty`"))
    assert "median of 9 times" in chatty and "up to 12" in chatty
    assert ("`hold = 0`" in chatty) is hint
    assert "`hold = 0`" not in next(n for n in notes if n.startswith("`chatty + cusum`"))


def test_the_paper_suite_explains_the_as_published_observer_and_the_encoder_group():
    notes = dict(load_suite("paper").notes)
    assert {"sm-uio", "experimental gains, encoders"} <= set(notes)
    groups = {c.group for c in load_suite("paper").cases}
    assert "experimental gains, encoders" in groups


@pytest.mark.parametrize(
    "text, key",
    [("[notes]\nx = 3", "notes.x"), ('[notes]\nx = "a\\nb"', "notes.x"), ("notes = 1", "notes")],
)
def test_bad_notes_are_refused_with_their_key(tmp_path, text, key):
    p = tmp_path / "s.toml"
    p.write_text(text + "\n[[cases]]\nscenario = 'paper'\n" if "[notes]" not in text
                 else "[[cases]]\nscenario = 'paper'\n" + text + "\n")  # fmt: skip
    with pytest.raises(ScenarioError) as info:
        load_suite(p)
    assert f": {key}" in str(info.value)
