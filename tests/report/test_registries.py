"""Registries end to end: a metric registered here ranks the headline (``--sort``), one
that cannot be pooled over the suite is refused in one line, and a figure registered here
is drawn and shown on the results page with its caption, with no other edit."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from fdi_bench.cli import main
from fdi_bench.report.figure_registry import FIGURES, register_figure, unregister_figure
from fdi_bench.report.headline import format_headline, headline, rankable
from fdi_bench.report.records import save_results
from fdi_bench.score.metrics import METRICS, Metric, register_metric, unregister_metric
from fdi_bench.score.results import Results

# Each detector's stored value of the metric registered below (as the workers store a
# computed metric's value in its run records), and its delay on every event: the default
# rule (detection, then delay) orders them A, B, C, D; the metric orders them otherwise.
PEAK = {"A": 4.0, "B": 1.0, "C": 3.0, "D": 2.0}
DELAY = {"A": 0.1, "B": 0.2, "C": 0.3, "D": 0.4}


def _results(cases=("a", "b"), seeds=range(3)) -> Results:
    runs, events = [], []
    for det in PEAK:
        for case in cases:
            for seed in seeds:
                runs.append({
                    "case": case, "group": case, "seed": seed, "detector": det,
                    "reference": False, "calibration": "recalibrated", "status": "ok",
                    "events": 1, "detected": 1, "isolated": 1, "false_alarms": 0,
                    "healthy_minutes": 1.0, "false_alarms_per_min": 0.0, "auc_front": 0.9,
                    "auc_back": 0.9, "us_per_sample": 0.1, "diverged": False,
                    # the metric's own value, a little different on every run
                    "peak_score": PEAK[det] + 0.01 * seed,
                })  # fmt: skip
                events.append({
                    "case": case, "group": case, "seed": seed, "detector": det,
                    "calibration": "recalibrated", "motor": "back", "start": 1.0,
                    "detected": True, "delay": DELAY[det] + 0.001 * seed, "isolated": True,
                    "toggles": 1, "end": None, "kind": "persistent", "sweep": "",
                    "isolation_delay": DELAY[det], "clearing_delay": None,
                })  # fmt: skip
    return Results("t", {"suite": "t"}, runs=runs, events=events)


@pytest.fixture
def peak_metric():
    """A metric registered in this file alone: computed per run in the workers (here,
    already in the records), the median over runs its cell, lower is better."""

    @register_metric("peak_score", label="peak |r| [V]", unit="V", higher_is_better=False,
                     fmt="{:.2f}")  # fmt: skip
    def peak_score(run):
        return float(np.max(np.abs(run.scores[run.mask])))

    yield "peak_score"
    unregister_metric("peak_score")


def _ranked(h: pd.DataFrame) -> list[str]:
    return list(h.loc[h["rank"].notna(), "detector"])


def test_a_metric_registered_in_the_test_file_ranks_the_headline_in_its_direction(
    peak_metric,
):
    res = _results()
    assert _ranked(headline(res)) == ["A", "B", "C", "D"]  # the default rule
    assert "peak_score" in rankable()
    h = headline(res, sort="peak_score")
    assert _ranked(h) == ["B", "D", "C", "A"]  # lowest peak first, as the metric says
    row = h.set_index("detector").loc["B"]
    assert row["peak_score"] == pytest.approx(1.01)  # the median of 1.00, 1.01, 1.02
    assert row["peak_score_lo"] <= row["peak_score"] <= row["peak_score_hi"]
    assert (
        "ranked by peak |r| [V] over every fault event of the suite, lower first"
        in (h.attrs["rule"])
    )
    # The paired difference to the first row is in the ranking metric: D's peak is 1
    # above B's on every run, so on every resample too.
    d = h.set_index("detector").loc["D"]
    assert d["diff"] == pytest.approx(1.0) and d["rank_p"] == 1.0
    text = format_headline(h, "peak_score", markdown=True)
    assert "| peak |r| [V] |" not in text  # the column's label is escaped in Markdown
    assert "peak \\|r\\| [V]" in text and "vs #1" in text
    assert "peak \\|r\\| [V] +1.00 [+1.00,+1.00]" in text

    # The same values, registered as higher-is-better: the order turns round.
    register_metric(Metric("peak_score", "peak |r| [V]", higher_is_better=True,
                           compute=lambda run: None))  # fmt: skip
    assert _ranked(headline(res, sort="peak_score")) == ["A", "C", "D", "B"]


def test_fdi_bench_report_sort_ranks_the_printed_headline_by_a_registered_metric(
    peak_metric, tmp_path, capsys
):
    out = tmp_path / "t"
    save_results(_results(), out)
    assert main(["report", str(out), "--sort", "peak_score", "--no-figures"]) == 0
    printed = capsys.readouterr().out
    table = printed[printed.index("Headline") :].split("Rule:")[0]
    order = re.findall(r"^\s+\d+\s+([A-D])\s", table, flags=re.M)
    assert order == ["B", "D", "C", "A"]
    assert "peak |r| [V]" in table.splitlines()[1]  # its column, on the terminal too
    md = (out / "leaderboard.md").read_text()
    assert re.findall(r"^\| (\d) \| ([A-D]) \|", md, flags=re.M)[:4] == [
        ("1", "B"), ("2", "D"), ("3", "C"), ("4", "A"),
    ]  # fmt: skip


@pytest.fixture
def unpoolable_metric():
    """A pooled metric without a ``resample`` function: a cell per group, nothing to
    pool over the suite's resampled runs."""
    register_metric(Metric("max_minutes", "longest run [min]", aggregate="pooled",
                           values=lambda runs: (float(runs["healthy_minutes"].max()),
                                                None, None, len(runs))))  # fmt: skip
    yield "max_minutes"
    unregister_metric("max_minutes")


@pytest.mark.parametrize("command", ["run", "report"])
@pytest.mark.parametrize("sort", ["max_minutes", "no_such_metric"])
def test_sort_on_a_metric_that_cannot_be_pooled_or_does_not_exist_is_refused_in_one_line(
    unpoolable_metric, command, sort, tmp_path, capsys
):
    out = tmp_path / "t"
    save_results(_results(), out)
    args = ["run", "--scenarios", "paper"] if command == "run" else ["report", str(out)]
    assert main([*args, "--sort", sort]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.count("\n") == 0 and "Traceback" not in captured.err
    assert err.startswith(f"fdi-bench: error: --sort {sort!r} ")
    why = "cannot be pooled over the suite" if sort in METRICS else "is no registered metric"
    assert why in err
    allowed = err.split("one of ", 1)[1]
    assert "detection_rate" in allowed and "median_delay_s" in allowed
    assert "max_minutes" not in allowed
    assert not (out / "leaderboard.md").exists()  # refused before anything is written
    with pytest.raises(ValueError, match="cannot be pooled"):
        headline(_results(), sort="max_minutes")


def _bars(runs: pd.DataFrame, path) -> None:
    """A figure of this test file: runs per detector."""
    from fdi_bench.report.figures import _pyplot, _save

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(3, 2))
    counts = runs["detector"].value_counts().sort_index()
    ax.bar(counts.index, counts.to_numpy())
    _save(fig, path)


def _bars_job(results: Results, path):
    """The figure's drawing job: the function, its inputs (the path among them) and its
    path."""
    return _bars, (pd.DataFrame(results.runs), path), {}, path


@pytest.fixture
def runs_figure():
    register_figure(
        "runs_per_detector",
        lambda results, out: [_bars_job(results, out / "runs_per_detector.png")],
        caption="Runs per detector, registered by a test",
        order=15,  # between the ROC curves (10) and the trade-off (20)
    )
    yield "runs_per_detector"
    unregister_figure("runs_per_detector")


def test_a_figure_registered_in_the_test_file_is_drawn_and_shown_with_its_caption(
    runs_figure, tmp_path, capsys
):
    out = tmp_path / "t"
    save_results(_results(), out)
    assert main(["report", str(out)]) == 0
    capsys.readouterr()
    assert (out / "runs_per_detector.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (out / "index.html").read_text()
    figure = re.search(r'<figure id="figure-runs_per_detector">.*?</figure>', page)
    assert figure, "the figure is not among the page's summary figures"
    assert 'src="runs_per_detector.png"' in figure.group(0)
    assert "<figcaption>Runs per detector, registered by a test (" in figure.group(0)
    assert '<a href="#figure-runs_per_detector">Runs per detector</a>' in page  # contents
    # Unregistered, its file is no figure of the report's any more: a rerun leaves it
    # (a file of the user's) and the page names it by its stem alone.
    unregister_figure("runs_per_detector")
    assert main(["report", str(out)]) == 0
    page = (out / "index.html").read_text()
    assert "registered by a test" not in page
    assert "<figcaption>runs_per_detector (" in page


def test_the_builtin_figures_are_registered_in_their_page_order():
    from fdi_bench.report import figures  # noqa: F401  (registers the built-in figures)
    from fdi_bench.report.figure_registry import (
        PLANT_ORDER,
        figure_caption,
        page_order,
        summary_figures,
    )

    assert [f.name for f in summary_figures()][:4] == [
        "roc", "tradeoff", "delay_vs_size", "sampling",
    ]  # fmt: skip
    assert {"residuals", "closed_loop"} <= {f.name for f in FIGURES.values() if f.per_case}
    names = ["sampling.png", "closed_loop_x.png", "kf_sweep.png", "roc.png",
             "residuals_x.png", "delay_vs_size.png", "tradeoff.png"]  # fmt: skip
    ordered = sorted(names, key=lambda n: page_order(n, ("kf_sweep",)))
    assert ordered == ["roc.png", "tradeoff.png", "delay_vs_size.png", "kf_sweep.png",
                       "sampling.png", "residuals_x.png", "closed_loop_x.png"]  # fmt: skip
    assert 30 < PLANT_ORDER < 40
    assert figure_caption("closed_loop_x.png", {"x": "case x"}) == (
        "Closed-loop angles and voltages, case case x (faults shaded)"
    )


def test_every_builtin_metric_resampled_with_each_run_drawn_once_is_its_cell():
    """What ranks a row (the metric on resampled runs) and what the row shows (its cell)
    are one metric: with every run drawn once, the one is the other, for every metric the
    headline can rank by (on the committed paper results: every kind of record)."""
    from pathlib import Path

    from fdi_bench.report.records import load_results
    from fdi_bench.report.tables import of_level, with_status
    from fdi_bench.score.metrics import run_clusters

    res = load_results(Path(__file__).resolve().parents[2] / "results" / "paper")
    runs = of_level(with_status(pd.DataFrame(res.runs)), "budget")
    events = of_level(pd.DataFrame(res.events), "budget")
    curves = pd.DataFrame(res.curves)
    checked = 0
    for det in ("kalman", "sm-uio + cusum"):
        r = runs[(runs["detector"] == det) & (runs["calibration"] == "recalibrated")]
        e = events[(events["detector"] == det) & (events["calibration"] == "recalibrated")]
        c = curves[(curves["detector"] == det) & (curves["calibration"] == "recalibrated")]
        index = {k: i for i, k in enumerate(zip(r["case"], r["seed"], strict=True))}
        ones = np.ones((1, len(index)))
        for name in rankable():
            m = METRICS[name]
            rows = {"runs": r, "events": e, "curves": c}[m.source]
            cl = np.array([index[k] for k in zip(rows["case"], rows["seed"], strict=True)])
            cell = m.summarize(r, e.assign(_run=run_clusters(e)), c)[0]
            drawn = m.resampled(rows, cl, ones)[0]
            if cell is None:
                assert np.isnan(drawn), name
            else:
                assert drawn == pytest.approx(cell, rel=1e-12), name
                checked += 1
    assert checked == 2 * len(rankable())  # every metric had a value for both rows
