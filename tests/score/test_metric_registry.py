"""Adding a metric is one function and one registration; the leaderboard follows it."""

import numpy as np
import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import suite_from_dict
from fdi_bench.report import display_frame, format_table, leaderboard
from fdi_bench.score.metrics import METRICS, register_metric, sort_keys, unregister_metric

SUITE = {
    "id": "tiny",
    "seeds": 1,
    "calibration_seeds": 1,
    "settling": 5.0,
    "transition": 1.0,
    "detectors": ["diff-residual"],
    "cases": [{"scenario": "back-persistent"}],
}


@pytest.fixture
def peak_metric():
    @register_metric(
        "peak_score", label="peak |r| [V]", unit="V", higher_is_better=False, fmt="{:.1f}"
    )
    def peak_score(run):
        return float(np.max(np.abs(run.scores[run.mask])))

    yield "peak_score"
    unregister_metric("peak_score")


def test_a_registered_metric_is_computed_per_run_and_becomes_a_leaderboard_column(
    peak_metric, tmp_path
):
    (tmp_path / "short.toml").write_text(
        'duration = 12.0\nsample_period = 1e-3\n[[faults]]\nmotor = "back"\ngamma = 0.7\n'
        "start = 8.0\n"
    )
    suite = suite_from_dict(
        {**SUITE, "cases": [{"scenario": str(tmp_path / "short.toml")}]}, source="<t>"
    )
    res = run_suite(suite, progress=False)
    run = next(r for r in res.runs if r["detector"] == "diff-residual")
    # A 30 % drop on the back motor drives its residual to 2(1/0.7 - 1) 7.5 V ~ 6.4 V:
    # the peak over the scored samples is at least that large, and finite.
    assert 5.0 < run["peak_score"] < 1e3
    null = next(r for r in res.runs if r["detector"] == "no-alarm")
    assert null["peak_score"] == 0.0
    board = leaderboard(res)
    assert {"peak_score", "peak_score_lo", "peak_score_hi"} <= set(board.columns)
    row = board.set_index("detector").loc["diff-residual"]
    assert row["peak_score"] == pytest.approx(run["peak_score"])
    assert "peak |r| [V]" in display_frame(board).columns
    assert "peak_score" in format_table(res, "csv").splitlines()[0]
    assert sort_keys()["peak_score"] is False
    by_peak = leaderboard(res, sort="peak_score")
    assert list(by_peak["rank"].dropna()) == [1]


def test_the_builtin_metrics_define_the_sort_keys_in_order():
    assert list(METRICS)[:8] == [
        "detection_rate",
        "median_delay_s",
        "isolation_accuracy",
        "carried_rate",
        "false_alarms_per_min",
        "false_alarms_per_hour",
        "false_alarm_time",
        "auc",
    ]
    assert sort_keys()["detection_rate"] is True and sort_keys()["median_delay_s"] is False
    # The pooled and trade-off metrics are columns, not tie-breakers, and no timing breaks
    # a tie (two runs of one suite must rank alike): the row's name breaks what is left.
    ties = [m.name for m in METRICS.values() if m.tiebreak]
    assert ties == ["detection_rate", "median_delay_s", "isolation_accuracy",
                    "false_alarms_per_min", "auc"]  # fmt: skip
    assert sort_keys()["delay_at_1_per_hour_s"] is False


def test_a_scores_only_metric_is_computed_once_per_detector_and_run_for_all_its_rows(
    tmp_path,
):
    # Two calibration modes and an evaluator give each detector several rows per run: a
    # scores-only metric runs once per detector and run (without alarms), an ordinary one
    # once per row (with them), and every row carries the value.
    calls = {"scores": 0, "rows": 0}

    @register_metric("score_spread", label="spread", scores_only=True)
    def spread(run):
        assert run.alarms is None and run.events == [] and run.thresholds is None
        calls["scores"] += 1
        return float(np.std(run.scores[run.mask]))

    @register_metric("alarm_share", label="alarm share")
    def alarm_share(run):
        assert run.alarms is not None and run.alarms.shape == run.scores.shape
        calls["rows"] += 1
        return float(run.alarms[run.mask].mean())

    try:
        (tmp_path / "short.toml").write_text(
            'duration = 12.0\nsample_period = 1e-3\n[[faults]]\nmotor = "back"\n'
            "gamma = 0.7\nstart = 8.0\n"
        )
        suite = suite_from_dict(
            {
                **SUITE,
                "seeds": 2,
                "evaluators": ["threshold"],
                "cases": [
                    {
                        "scenario": str(tmp_path / "short.toml"),
                        "calibration": ["recalibrated", "nominal"],
                    }
                ],
            },
            source="<t>",
        )
        res = run_suite(suite, progress=False, cache=False)
    finally:
        unregister_metric("score_spread")
        unregister_metric("alarm_share")
    ok = [r for r in res.runs if r["status"] == "ok"]
    per_run: dict = {}
    for r in ok:
        per_run.setdefault((r["detector"].split(" + ")[0], r["seed"]), []).append(r)
    assert calls["rows"] == len(ok)
    assert calls["scores"] == len(per_run) < len(ok)
    for rows in per_run.values():
        assert len({r["score_spread"] for r in rows}) == 1
        assert rows[0]["score_spread"] >= 0.0
