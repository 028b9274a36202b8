"""The figures drawn from records alone: each says when it has nothing to draw."""

import numpy as np
import pandas as pd
import pytest

from fdi_bench.report.figures import plot_sampling, plot_tradeoff
from fdi_bench.score.metrics import TRADEOFF_FACTORS


def _runs():
    rows = []
    for period in (1e-4, 1e-3):
        for loop in ("euler", "implicit"):
            for det in ("diff-residual", "diff-residual[discretization='implicit']", "kalman"):
                rows.append({"detector": det, "reference": False, "calibration": "recalibrated",
                             "sweep:sample_period": period,
                             "sweep:differentiator.discretization": loop,
                             "estimate_noise_V": 0.1 + period * 100, "delay": 0.2,
                             "detected": True})  # fmt: skip
    return pd.DataFrame(rows)


def test_the_sampling_figure_is_drawn_for_a_swept_sample_period_only(tmp_path):
    runs = _runs()
    assert plot_sampling(runs, runs, tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 10_000
    plain = runs.drop(columns=["sweep:sample_period"])
    assert not plot_sampling(plain, plain, tmp_path / "t.png")
    assert not (tmp_path / "t.png").exists()


def test_the_tradeoff_figure_needs_a_group_with_faults(tmp_path):
    n = TRADEOFF_FACTORS.size
    table = pd.DataFrame({
        "group": "g", "detector": "kalman", "runs": 1, "factor": TRADEOFF_FACTORS,
        "false_alarms": np.arange(n)[::-1], "healthy_hours": 0.01,
        "false_alarms_per_hour": np.arange(n)[::-1] / 0.01, "events": 2,
        "detection_rate": 1.0, "mean_delay_s": np.linspace(0.01, 1.0, n),
    })  # fmt: skip
    assert plot_tradeoff(table, tmp_path / "t.png")
    assert not plot_tradeoff(table.assign(events=0), tmp_path / "u.png")


# -- complete figures: every case, legends, units, misses, labels --------------------------


def _legend_labels(fig) -> list[str]:
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


# -- file names ----------------------------------------------------------------------------


@pytest.mark.parametrize(("label", "name"), [
    ("paper", "paper"),
    ("back-persistent[faults[0].gamma=0.65]", "back-persistent_gamma-0.65"),
    ("back-persistent[faults[1].gamma=0.65]", "back-persistent_fault2.gamma-0.65"),
    ("paper[faults[0].gamma=0.7,faults[1].gamma=0.8]", "paper_gamma-0.7_fault2.gamma-0.8"),
    ("paper[sample_period=0.0001,differentiator.discretization=euler]",
     "paper_sample_period-0.0001_differentiator.discretization-euler"),
    ("fault-free (620 s)", "fault-free_620_s"),
    ("a+b~c", "a_b_c"),
])  # fmt: skip
def test_figure_file_names_are_readable(label, name):
    from fdi_bench.report.figures import _safe

    assert _safe(label) == name


def test_figure_file_names_are_bounded_and_safe():
    from fdi_bench.report.figures import _safe

    long = "x" * 90 + "[faults[0].gamma=0.65]"
    assert len(_safe(long)) == 100 and _safe(long) != _safe(long.replace("0.65", "0.7"))
    assert len(_safe("x" * 100)) == 100 and _safe("x" * 100) == "x" * 100
    odd = _safe('a/b\\c d:e*f?g<h>|i"j[k=v/w]')
    assert set(odd) <= set("abcdefghijkvw-_.") and not odd.startswith(".")


def test_figure_file_names_of_every_suite_are_their_own():
    # the cases of each committed suite, and faults told apart by their place in the list
    from fdi_bench.bench.suite import list_suites, load_suite
    from fdi_bench.report.figures import _safe

    for sid in list_suites():
        labels = [c.label for c in load_suite(sid).cases]
        assert len({_safe(x) for x in labels}) == len(labels), sid
    swept = [f"back-persistent[faults[{i}].{k}={v}]" for i in range(3)
             for k in ("gamma", "start") for v in (0.65, 0.7, 10)]  # fmt: skip
    assert len({_safe(x) for x in swept}) == len(swept)


def test_the_roc_figure_has_panels_per_case_and_motor_in_suite_order_and_one_legend(captured):
    from fdi_bench.report.figures import plot_roc
    from fdi_bench.score.results import SeriesKey

    cases = [f"case-{i:02d}" for i in range(15)][::-1]  # more than a page of 12, reversed
    curve = np.array([[0.0, 0.1, 1.0], [0.0, 0.9, 1.0]])
    rocs = {SeriesKey("roc", c, d, m): curve for c in cases for d in ("a", "b")
            for m in ("front", "back")}  # fmt: skip
    plot_roc(rocs, "roc.png", cases)
    (fig,) = captured
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert len(shown) == 2 * len(cases)
    assert [ax.get_title() for ax in shown] == [f"{c}\n{m} motor" for c in cases
                                                for m in ("front", "back")]  # fmt: skip
    assert len(fig.legends) == 1 and _legend_labels(fig) == ["a", "b", "chance"]


def test_residual_panels_have_units_and_a_legend_for_faults_and_thresholds(captured):
    from fdi_bench.report.figures import plot_residual_panels
    from fdi_bench.sim.faults import FaultEvent

    t = np.linspace(0, 10, 200)
    scores = np.zeros((200, 2))
    events = [FaultEvent("back", "persistent", 5.0, np.inf)]
    plot_residual_panels(t, [("d", scores, np.array([1.0, 1.0]))], events, "r.png", title="x")
    (fig,) = captured
    labels = [ax.get_ylabel() for ax in fig.axes if ax.get_ylabel()]
    assert labels and all(label.endswith("[V]") for label in labels)
    assert {"back motor faulty", "±threshold (calibrated)"} <= set(_legend_labels(fig))
    assert "front motor faulty" not in _legend_labels(fig)  # no front fault to shade


def test_delay_vs_size_sorts_numerically_marks_misses_and_labels_the_key(captured):
    from fdi_bench.report.figures import plot_delay_vs_size, sweep_label

    rows = []
    for gamma in (0.75, 0.7, 0.65):  # listed out of order, and 0.7 < 0.75 as numbers
        for det, hit in (("good", True), ("late", gamma < 0.74)):
            rows.append({"detector": det, "reference": False, "calibration": "recalibrated",
                         "sweep:faults[0].gamma": gamma, "detected": hit,
                         "delay": 0.1 + gamma if hit else None})  # fmt: skip
    assert plot_delay_vs_size(pd.DataFrame(rows), "d.png")
    (fig,) = captured
    ax = fig.axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert list(lines["good"].get_xdata()) == [0.65, 0.7, 0.75]
    crosses = [line for line in ax.get_lines() if line.get_marker() == "x"]
    assert len(crosses) == 1 and list(crosses[0].get_xdata()) == [0.75]
    assert ax.get_xlabel() == sweep_label("faults[0].gamma") != "faults[0].gamma"
    assert "fault 1" in ax.get_xlabel()
    assert _legend_labels(fig) == ["good", "late", "no event detected (top edge)"]


def test_coinciding_curves_are_grouped_and_the_kf_figure_names_them_in_its_legends(captured):
    from fdi_bench.plants.helicopter.report import plot_kf_sweep
    from fdi_bench.report.figures import coinciding

    a = np.array([0.1, 0.5, 2.0])
    groups = coinciding({"x": a, "y": a + 1e-6, "z": a * 2, "w": a.copy()})
    assert groups == [["x", "y", "w"]]
    kf = pd.DataFrame([
        {"detector": d, "calibration": cal, "model_K_f": k, "true_K_f": 0.1188,
         "offset_V": 1.0 - k, "tau_g_over_L_a": 3.0, "false_alarm_fraction": 0.0}
        for d in ("p", "q") for cal in ("recalibrated", "nominal") for k in (0.1, 0.2, 0.3)
    ])  # fmt: skip
    plot_kf_sweep(kf, "kf.png")
    (fig,) = captured
    assert not [t for ax in fig.axes for t in ax.texts]  # nothing written over the data
    legends = [[t.get_text() for t in ax.get_legend().get_texts()] for ax in fig.axes]
    theory = legends[0][-1]
    assert legends == [["p = q", theory], ["p = q"], ["p = q"]]  # a panel per calibration


def test_kept_figures_draw_the_pixels_of_new_ones_whatever_came_before(tmp_path):
    # The results folder's residual and closed-loop figures are drawn on one kept figure
    # of each per process: after other cases (other limits, faults, a missing threshold),
    # each PNG must be byte for byte the one a new figure gives.
    from fdi_bench.report import figures
    from fdi_bench.sim.faults import FaultEvent

    rng = np.random.default_rng(4)
    t = np.linspace(0, 30, 3000)
    back = [FaultEvent("back", "persistent", 12.0, np.inf)]
    both = [FaultEvent("front", "intermittent", 3.0, 9.0),
            FaultEvent("back", "persistent", 20.0, np.inf)]  # fmt: skip
    cases = [(1.0, [2.0, 2.5], back), (40.0, [np.nan, 3.0], []), (0.2, [5.0, 0.1], both),
             (1.0, [2.0, 2.5], back)]  # fmt: skip
    figures._KEPT.clear()
    try:
        for k, (scale, thr, events) in enumerate(cases):
            panels = [(f"d{j}", rng.normal(size=(3000, 2)) * scale * (j + 1), np.array(thr))
                      for j in range(4)]  # fmt: skip
            angles = rng.normal(size=(3000, 3)) * scale * 0.1
            inputs = rng.normal(size=(3000, 2)) * scale + 2.0
            jobs = (("r", figures.plot_residual_panels, (t, panels, events)),
                    ("c", figures.plot_closed_loop, (t, angles, inputs, events)))  # fmt: skip
            for kind, plot, args in jobs:
                kept, new = tmp_path / f"{kind}kept{k}.png", tmp_path / f"{kind}new{k}.png"
                plot(*args, kept, title=f"case {k}", reuse=True)
                plot(*args, new, title=f"case {k}")
                assert kept.read_bytes() == new.read_bytes(), (kind, k)
        assert sorted(figures._KEPT) == ["closed_loop", "residuals"]
    finally:
        figures._KEPT.clear()


@pytest.mark.parametrize("delay", [0.0, np.nan])
def test_a_tradeoff_with_no_positive_delay_is_drawn_not_a_crash(tmp_path, delay):
    """Rows that alarm from the first sample (their alarm carried into every event, each
    then missed: no delay; or a delay of 0) leave a log axis nothing to show: a linear one
    instead of a ValueError that ended the run."""
    levels = np.arange(5)
    table = pd.DataFrame({
        "group": "g", "events": 3, "healthy_hours": 0.1, "detector": "instant",
        "false_alarms": levels, "false_alarms_per_hour": levels * 10.0,
        "detection_rate": 0.0 if np.isnan(delay) else 1.0, "mean_delay_s": delay,
    })  # fmt: skip
    assert plot_tradeoff(table, tmp_path / "t.png", budget=10.0)
    assert (tmp_path / "t.png").stat().st_size > 0
