"""Figures worth looking at (issue 37, item 1): every figure is drawn on small synthetic
inputs and measured with matplotlib's own bounding boxes. No text over the data, legends
outside every axes and inside the canvas, what a legend lists drawn, lines told apart in
each panel, and at most :data:`MAX_LINES` of them where curves of many entrants meet."""

import numpy as np
import pandas as pd
import pytest

from fdi_bench.plants.helicopter import report as helicopter_report
from fdi_bench.report import figures
from fdi_bench.sim.faults import FaultEvent

TOL = 1.0  # pixels: boxes that only touch do not overlap
MAX_LINES = 10

# Names like the default suite's: 9 detectors, each alone and with a CUSUM, 2 references.
DETECTORS = ["diff-residual", "sm-uio", "sm-uio[mu_F=0.2]", "kalman",
             "kalman[q_fault=0.1,mu=0.2]", "sto", "sto[mu_f=0.2,mu=0.2]", "pi-observer",
             "pi-observer[omega=10,mu=0.2]"]  # fmt: skip
ROWS = [r for d in DETECTORS for r in (d, f"{d} + cusum")]


# -- measuring -----------------------------------------------------------------------------


def _overlap(a, b) -> bool:
    return (a.x0 < b.x1 - TOL and b.x0 < a.x1 - TOL and a.y0 < b.y1 - TOL
            and b.y0 < a.y1 - TOL)  # fmt: skip


def _inside(inner, outer) -> bool:
    return (inner.x0 >= outer.x0 - TOL and inner.x1 <= outer.x1 + TOL
            and inner.y0 >= outer.y0 - TOL and inner.y1 <= outer.y1 + TOL)  # fmt: skip


def _shown(fig) -> list:
    return [ax for ax in fig.axes if ax.get_visible()]


def _legends(fig) -> list:
    return [*fig.legends, *(ax.get_legend() for ax in _shown(fig) if ax.get_legend())]


def _texts(fig, renderer) -> list[tuple[str, object]]:
    """Every text drawn that is not in a legend: ``(what, text)``."""
    out = [("figure text", t) for t in fig.texts]
    for ax in _shown(fig):
        out += [("title", t) for t in (ax.title, ax._left_title, ax._right_title)]
        out += [("annotation", t) for t in ax.texts]
        for axis in (ax.xaxis, ax.yaxis):
            out += [("axis label", axis.label), ("offset text", axis.get_offset_text())]
            for tick in axis._update_ticks():  # the ticks drawn (in the view)
                out += [("tick label", t) for t in (tick.label1, tick.label2)]
    return [(w, t) for w, t in out if t.get_visible() and t.get_text().strip()]


def layout_problems(fig) -> list[str]:
    """What is wrong with ``fig``'s layout, as measured on its own renderer: text over an
    axes' data area or over another text, a legend over an axes or over a text, anything
    off the canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not isinstance(fig.canvas, FigureCanvasAgg):  # a figure pyplot does not hold
        FigureCanvasAgg(fig)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    canvas = fig.bbox
    areas = [(ax, ax.get_window_extent(r)) for ax in _shown(fig)]
    problems = []
    texts = [(w, t, t.get_window_extent(r)) for w, t in _texts(fig, r)]
    for what, t, box in texts:
        if not _inside(box, canvas):
            problems.append(f"{what} {t.get_text()!r} leaves the canvas")
        for ax, area in areas:
            if _overlap(box, area):
                problems.append(f"{what} {t.get_text()!r} over the axes {ax.get_title()!r}")
    for i, (what, t, box) in enumerate(texts):  # e.g. a long title over its neighbour's
        for what2, t2, box2 in texts[i + 1 :]:
            if _overlap(box, box2):
                problems.append(f"{what} {t.get_text()!r} over the {what2} {t2.get_text()!r}")
    for leg in _legends(fig):
        box = leg.get_window_extent(r)
        name = [t.get_text() for t in leg.get_texts()][:2]
        if not _inside(box, canvas):
            problems.append(f"legend {name} leaves the canvas")
        for ax, area in areas:
            if _overlap(box, area):
                problems.append(f"legend {name} over the axes {ax.get_title()!r}")
        for what, t, tbox in texts:
            if _overlap(box, tbox):
                problems.append(f"legend {name} over the {what} {t.get_text()!r}")
    return problems


def _legend_labels(fig) -> list[str]:
    return [t.get_text() for leg in _legends(fig) for t in leg.get_texts()]


def _curves(ax) -> list:
    """The lines of a panel drawn as lines (markers alone, e.g. misses, are not)."""
    return [ln for ln in ax.get_lines() if ln.get_linestyle() not in ("None", "", " ")]


def _told_apart(ax) -> list[tuple]:
    """The (colour, line style, marker) of each curve of a panel."""
    from matplotlib.colors import to_hex

    return [(to_hex(ln.get_color()), ln.get_linestyle(), ln.get_marker()) for ln in _curves(ax)]


def _assert_looks_right(fig) -> None:
    assert layout_problems(fig) == []


# -- the inputs ----------------------------------------------------------------------------


def _rocs(entrants, cases):
    from fdi_bench.score.results import SeriesKey

    rocs = {}
    for c, (case, motors) in enumerate(cases.items()):
        for i, d in enumerate(entrants):
            for m in motors:
                x = np.linspace(0, 1, 20)
                rocs[SeriesKey("roc", case, d, m)] = np.array([x, x ** (1 / (2 + i + c))])
    return rocs


def _kf(detectors=ROWS):
    rows = []
    for i, d in enumerate(detectors):
        for cal in ("recalibrated", "nominal"):
            for k in (0.2, 0.3, 0.4):
                rows.append({"case": f"kf-model-{k}", "detector": d, "calibration": cal,
                             "model_K_f": k * 0.1188 / 0.3, "true_K_f": 0.1188,
                             # pairs of rows alike (a detector with and without its CUSUM)
                             "offset_V": (1 + i // 2) * (k - 0.3),
                             "tau_g_over_L_a": 3.0,
                             "false_alarm_fraction": 0.0 if cal == "recalibrated" else
                             min(1.0, (i % 3) * 0.3 * k)})  # fmt: skip
    return pd.DataFrame(rows)


def _delay_events(rows=ROWS):
    out = []
    for i, d in enumerate(rows):
        for gamma in (0.95, 0.85, 0.75, 0.65):
            hit = not (i == 2 and gamma > 0.9)
            delay = 0.05 * (i + 1) / gamma if hit else None
            out.append({"detector": d, "reference": False, "calibration": "recalibrated",
                        "sweep": "fault size", "sweep:faults[0].gamma": gamma,
                        "detected": hit, "delay": delay})  # fmt: skip
    return pd.DataFrame(out)


def _tradeoff_table(groups=("single persistent", "the whole suite"), rows=ROWS):
    from fdi_bench.score.metrics import TRADEOFF_FACTORS

    n = TRADEOFF_FACTORS.size
    parts = []
    for g in groups:
        for i, d in enumerate(rows):
            fa = np.arange(n)[::-1] * (i + 1)
            parts.append(pd.DataFrame({
                "group": g, "detector": d, "runs": 1, "factor": TRADEOFF_FACTORS,
                "false_alarms": fa, "healthy_hours": 0.05, "false_alarms_per_hour": fa / 0.05,
                "events": 4, "detection_rate": 1.0,
                "mean_delay_s": np.linspace(0.05, 2.0, n) * (1 + 0.1 * i),
            }))  # fmt: skip
    return pd.concat(parts, ignore_index=True)


def _sampling_runs():
    rows = []
    for period in (1e-4, 1e-3):
        for loop in ("euler", "implicit"):
            for i, det in enumerate(DETECTORS):
                rows.append({"detector": det, "reference": False, "calibration": "recalibrated",
                             "sweep:sample_period": period,
                             "sweep:differentiator.discretization": loop,
                             "estimate_noise_V": (0.1 + period * 100) * (i + 1),
                             "delay": 0.2 * (i + 1), "detected": True})  # fmt: skip
    return pd.DataFrame(rows)


# -- ROC -----------------------------------------------------------------------------------


ENTRANTS = [*DETECTORS, "oracle", "no-alarm"]  # 11, as in the default suite


def test_roc_panels_hold_at_most_ten_told_apart_lines_and_the_legend_is_outside(captured):
    cases = {"paper": ("front", "back"), "back-persistent[faults[0].gamma=0.95]": ("back",),
             "intermittent-pulses": ("front",)}  # fmt: skip
    figures.plot_roc(_rocs(ENTRANTS, cases), "roc.png", list(cases))
    (fig,) = captured
    _assert_looks_right(fig)
    shown = _shown(fig)
    drawn = set()
    for ax in shown:
        assert len(_curves(ax)) <= MAX_LINES, ax.get_title()
        looks = _told_apart(ax)
        assert len(set(looks)) == len(looks), ax.get_title()
        drawn |= {ln.get_label() for ln in ax.get_lines()}
    # every case's every faulty motor has panels, and every entrant a curve in each
    for case, motors in cases.items():
        for m in motors:
            mine = [ax for ax in shown if ax.get_title().startswith(f"{case}\n{m} motor")]
            assert mine, (case, m)
            names = [ln.get_label() for ax in mine for ln in ax.get_lines()]
            assert sorted(n for n in names if n in ENTRANTS) == sorted(ENTRANTS)
    labels = _legend_labels(fig)
    assert len(fig.legends) == 1 and set(ENTRANTS) <= set(labels)
    assert set(labels) <= drawn | {"chance"}  # the legend lists what is drawn


def test_the_roc_figure_gives_every_entrant_one_look_in_every_panel(captured):
    cases = {f"case-{i}": ("front", "back") for i in range(3)}
    figures.plot_roc(_rocs(ENTRANTS, cases), "roc.png", list(cases))
    (fig,) = captured
    looks: dict[str, set] = {}
    for ax in _shown(fig):
        for ln, look in zip(_curves(ax), _told_apart(ax), strict=True):
            looks.setdefault(ln.get_label(), set()).add(look)
    assert all(len(v) == 1 for v in looks.values()), looks
    entrant_looks = [next(iter(looks[e])) for e in ENTRANTS]
    assert len(set(entrant_looks)) == len(ENTRANTS)  # 11 entrants: 11 looks
    import matplotlib
    from matplotlib.colors import to_hex

    tab10 = {to_hex(c) for c in matplotlib.colormaps["tab10"].colors}
    assert {look[0] for look in entrant_looks} <= tab10  # a qualitative palette


def test_a_few_entrants_share_one_panel_per_case_and_motor(captured):
    cases = {"paper": ("front", "back")}
    figures.plot_roc(_rocs(["a", "b", "c"], cases), "roc.png", list(cases))
    (fig,) = captured
    titles = [ax.get_title() for ax in _shown(fig)]
    assert titles == ["paper\nfront motor", "paper\nback motor"]
    _assert_looks_right(fig)


# -- K_f sweep -----------------------------------------------------------------------------


def test_kf_sweep_names_coinciding_curves_in_its_legends_not_over_the_data(captured):
    helicopter_report.plot_kf_sweep(_kf(), "kf.png")
    (fig,) = captured
    _assert_looks_right(fig)
    assert not any(ax.texts for ax in fig.axes)  # no text over the data
    labels = [" ".join(s.split()) for s in _legend_labels(fig)]  # wrapped lines joined
    # offsets: each detector drawn with its CUSUM, once, named both ways
    assert "diff-residual = diff-residual + cusum" in labels
    assert "sto = sto + cusum" in labels
    for ax in _shown(fig):
        looks = _told_apart(ax)
        assert len(set(looks)) == len(looks), ax.get_title()
        leg = ax.get_legend()
        assert leg is not None
        names = {" ".join(t.get_text().split()) for t in leg.get_texts()}
        drawn = {" ".join(str(ln.get_label()).split()) for ln in _curves(ax)}
        assert names == drawn, ax.get_title()  # every curve in the legend, nothing else
    # every row is named once in each panel's legend
    offsets = fig.axes[0].get_legend()
    named = [n for t in offsets.get_texts() for n in " ".join(t.get_text().split()).split(" = ")]
    assert sorted(n for n in named if n in ROWS) == sorted(ROWS)


def test_kf_sweep_of_two_coinciding_offsets_has_one_entry_for_both(captured):
    kf = _kf(["p", "q"]).assign(offset_V=lambda f: f["offset_V"] * 0)
    helicopter_report.plot_kf_sweep(kf, "kf.png")
    (fig,) = captured
    _assert_looks_right(fig)
    labels = [" ".join(t.get_text().split()) for t in fig.axes[0].get_legend().get_texts()]
    assert "p = q" in labels and "p" not in labels and "q" not in labels


# -- delay against fault size --------------------------------------------------------------


def test_delay_vs_size_splits_many_rows_into_panels_of_at_most_ten(captured):
    assert figures.plot_delay_vs_size(_delay_events(), "d.png")
    (fig,) = captured
    _assert_looks_right(fig)
    shown = _shown(fig)
    assert len(shown) >= 2
    drawn = []
    for ax in shown:
        assert 0 < len(_curves(ax)) <= MAX_LINES, ax.get_title()
        looks = _told_apart(ax)
        assert len(set(looks)) == len(looks), ax.get_title()
        drawn += [ln.get_label() for ln in _curves(ax)]
    assert sorted(drawn) == sorted(ROWS)  # each row once
    labels = _legend_labels(fig)
    assert "no event detected (top edge)" in labels
    assert set(DETECTORS) <= set(labels)
    # the legend names what the panels draw: a detector's colour is the same in each
    from matplotlib.colors import to_hex

    colour = {}
    for ax in shown:
        for ln in _curves(ax):
            base = ln.get_label().split(" + ")[0]
            colour.setdefault(base, set()).add(to_hex(ln.get_color()))
    assert all(len(c) == 1 for c in colour.values())


def test_delay_vs_size_of_a_few_rows_is_one_panel(captured):
    assert figures.plot_delay_vs_size(_delay_events(["a", "b", "a + cusum"]), "d.png")
    (fig,) = captured
    _assert_looks_right(fig)
    assert len(_shown(fig)) == 1


# -- the others ----------------------------------------------------------------------------


def test_tradeoff_legends_lie_outside_the_panels(captured):
    assert figures.plot_tradeoff(_tradeoff_table(), "t.png", "title", budget=10.0)
    (fig,) = captured
    _assert_looks_right(fig)
    for ax in _shown(fig):
        names = {t.get_text() for t in ax.get_legend().get_texts()}
        assert {"Pareto front", "budget 10/h"} <= names
        labels = [str(ln.get_label()) for ln in ax.get_lines()]
        assert names <= set(labels)
        coloured = [lk for lk, ln in zip(_told_apart(ax), _curves(ax), strict=True)
                    if not str(ln.get_label()).startswith("_")]  # fmt: skip
        assert len(set(coloured)) == len(coloured)
        # the "0" of no false alarm is a tick label under the axis, not text on the data
        assert "0" in [t.get_text() for t in ax.get_xticklabels()]


def test_sampling_figure_layout(captured):
    runs = _sampling_runs()
    assert figures.plot_sampling(runs, runs, "s.png")
    (fig,) = captured
    _assert_looks_right(fig)
    assert set(DETECTORS) <= set(_legend_labels(fig))
    for ax in _shown(fig):
        looks = _told_apart(ax)
        assert len(set(looks)) == len(looks)


def _panels(n, thr):
    rng = np.random.default_rng(0)
    return [(f"d{j}", rng.normal(size=(300, 2)), np.array(thr)) for j in range(n)]


@pytest.mark.parametrize("n", [1, 4])
def test_residual_panels_layout(captured, n):
    t = np.linspace(0, 10, 300)
    events = [FaultEvent("back", "persistent", 5.0, np.inf)]
    figures.plot_residual_panels(t, _panels(n, [1.0, 2.0]), events, "r.png", title="x")
    (fig,) = captured
    _assert_looks_right(fig)
    assert _legend_labels(fig) == ["back motor faulty", "±threshold (calibrated)"]


def test_detect_plot_lists_only_what_it_draws(captured):
    # `fdi-bench detect --plot`: residuals of one detector, no thresholds, no faults known
    t = np.linspace(0, 10, 300)
    frame = pd.DataFrame({"t": t, "r_front": np.sin(t), "r_back": np.cos(t)})
    figures.plot_residuals(frame, "r.png", title="diff-residual: log.csv")
    (fig,) = captured
    _assert_looks_right(fig)
    dashed = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert not dashed
    assert "±threshold (calibrated)" not in _legend_labels(fig)


def test_detect_plot_with_thresholds_draws_them(captured):
    t = np.linspace(0, 10, 300)
    frame = pd.DataFrame({"t": t, "r_front": np.sin(t), "r_back": np.cos(t)})
    events = [FaultEvent("front", "persistent", 5.0, np.inf)]
    figures.plot_residuals(frame, "r.png", events=events, thresholds={"front": 0.8})
    (fig,) = captured
    _assert_looks_right(fig)
    assert _legend_labels(fig) == ["front motor faulty", "±threshold (calibrated)"]
    front, back = (ax for ax in fig.axes if ax.get_visible())
    assert sorted(ln.get_ydata()[0] for ln in front.get_lines()[1:]) == [-0.8, 0.8]
    assert len(back.get_lines()) == 1  # no back threshold: none drawn


def test_closed_loop_layout(captured):
    t = np.linspace(0, 10, 300)
    angles = np.zeros((300, 3))
    inputs = np.ones((300, 2))
    events = [FaultEvent("front", "intermittent", 2.0, 4.0)]
    figures.plot_closed_loop(t, angles, inputs, events, "c.png", title="closed loop: paper")
    (fig,) = captured
    _assert_looks_right(fig)
    assert {"$V_f$", "$V_b$"} <= set(_legend_labels(fig))


def test_the_layout_check_finds_a_legend_over_the_data(captured):
    # the measuring itself: a legend and a text inside the axes are found
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    captured.append(fig)
    ax.plot([0, 1], [0, 1], label="a line")
    ax.legend(loc="center")
    ax.text(0.5, 0.5, "over the data")
    problems = layout_problems(fig)
    assert any(p.startswith("legend") for p in problems)
    assert any("over the data" in p for p in problems)
    fig, axes = plt.subplots(1, 2, figsize=(4, 3))  # titles too long for their panels
    captured.append(fig)
    for ax in axes:
        ax.set_title("back-persistent[faults[0].gamma=0.95], back motor (1 of 2)")
    assert any(p.startswith("title") and "over the title" in p for p in layout_problems(fig))
