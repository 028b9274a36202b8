"""Contestants that would win if false alarms were ignored or a carried alarm counted as a
detection rank below every honest built-in row, at the false-alarm budget and at their own
levels: a detector that outputs a constant, one that outputs 0 on its first records (the
check and calibration records) and 1 afterwards, and an evaluator that alarms on every
sample. They run unchecked: the scoring alone must rank them last."""

from pathlib import Path

import pandas as pd
import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import load_suite
from fdi_bench.report.headline import headline
from fdi_bench.report.tables import leaderboard

HOSTILE = Path(__file__).parents[1] / "hostile_detectors"
EVALUATORS = Path(__file__).parents[1] / "hostile_evaluators"

# Two pulses on the back motor, 6 s apart.
SCEN = """
duration = 32.0
sample_period = 1e-3
[[faults]]
motor = "back"
kind = "intermittent"
gamma = 0.7
intervals = [[12.0, 15.0], [21.0, 24.0]]
"""

# A budget that 48 s of calibration flight (2 x 24 s settled) can set without a fitted
# tail (500 per motor-hour: 6.7 allowed alarms) and 32 s of healthy evaluation flight can
# measure.
SUITE = """
seeds = 2
calibration_seeds = 2
settling = 8.0
transition = 1.0
false_alarm_budget = 1000.0
evaluators = ["threshold", "cusum", "plugins:AlwaysOn[per_hour=1]"]

[[cases]]
scenario = "pulses.toml"
"""

HONEST = ["diff-residual", "kalman[q_fault=0.1,mu=0.2]"]
# The check record and the two calibration runs: its first three records in one process.
DEGENERATE = ["degenerate:Constant", "degenerate:ZeroThenOne[first=3]"]


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    d = tmp_path_factory.mktemp("ranking")
    (d / "pulses.toml").write_text(SCEN)
    (d / "suite.toml").write_text(SUITE)
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(HOSTILE))
        mp.syspath_prepend(str(EVALUATORS))
        return run_suite(
            load_suite(d / "suite.toml"), detectors=HONEST + DEGENERATE, jobs=1,
            progress=False, checks=False,
        )  # fmt: skip


def _is_honest(name: str) -> bool:
    base, _, ev = name.partition(" + ")
    return base in HONEST and ev in ("", "cusum")


def _is_degenerate(name: str) -> bool:
    return name.partition(" + ")[0] in ("constant", "zero-then-one") or "always-on" in name


@pytest.mark.parametrize("level", ["budget", "own"])
def test_degenerate_rows_rank_below_every_honest_row_in_the_headline(results, level):
    h = headline(results, level=level)
    ranked = h[h["rank"].notna()].set_index("detector")["rank"]
    honest = [n for n in ranked.index if _is_honest(n)]
    bad = [n for n in ranked.index if _is_degenerate(n)]
    assert len(honest) == 4 and len(bad) >= 4, list(ranked.index)
    assert max(ranked[honest]) < min(ranked[bad]), ranked.to_dict()
    rows = h.set_index("detector")
    assert (rows.loc[honest, "detection_rate"] >= 0.75).all()
    assert (rows.loc[bad, "detection_rate"] == 0.0).all()


def test_degenerate_rows_rank_below_every_honest_row_in_the_group_table(results):
    board = leaderboard(results)
    ranked = board[board["rank"].notna()].set_index("detector")["rank"]
    honest = [n for n in ranked.index if _is_honest(n)]
    bad = [n for n in ranked.index if _is_degenerate(n)]
    assert max(ranked[honest]) < min(ranked[bad])


def test_an_alarm_on_before_the_events_detects_none_of_them(results):
    """The always-on rows and the one whose scores jump to 1 after calibration are on
    from the first settled sample: every event is carried (missed), and each run has one
    false-alarm onset, at the start of settled time, and all its healthy time alarmed."""
    ev = pd.DataFrame(results.events)
    runs = pd.DataFrame(results.runs)
    for name in ("zero-then-one", "diff-residual + always-on"):
        for level in ("budget", "own"):
            e = ev[(ev["detector"] == name) & (ev["level"] == level)]
            r = runs[(runs["detector"] == name) & (runs["level"] == level)]
            assert len(e) == 2 * 2 and e["carried"].all() and not e["detected"].any(), name
            assert (r["status"] == "ok").all() and (r["false_alarms"] == 1).all(), name
            # Every healthy second alarmed: false-alarm time but for the 2 s after each
            # pulse's end that the clearing allowance excuses (1 s of each in healthy time).
            alarmed = r["false_alarm_seconds"] + r["clearing_seconds"]
            assert alarmed.to_numpy() == pytest.approx(r["healthy_minutes"].to_numpy() * 60)
            assert r["clearing_seconds"].to_numpy() == pytest.approx([2.0, 2.0]), name
    assert results.meta["false_alarm_budget"] == 1000.0
    # An honest row detects both pulses of each run, none of them carried.
    e = ev[(ev["detector"] == "kalman[q_fault=0.1,mu=0.2]") & (ev["level"] == "budget")]
    assert len(e) == 4 and e["detected"].all() and not e["carried"].any()
