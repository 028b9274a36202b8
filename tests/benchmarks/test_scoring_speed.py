"""The harness's per-row scoring passes on the 10^6-sample ``paper`` trace: the trade-off
sweep (81 levels, both motors and their maximum), the decision rule's alarms and their
confusion counts, on the scores of a smooth and of a chattering detector; the closed
loop's quality figures of a trace; and a residual figure drawn afresh or on the kept
figure (JIT warm-up excluded).

Run with ``pytest tests/benchmarks --benchmark-enable -n 0``; ``extra_info`` holds samples
per second.
"""

from __future__ import annotations

import numpy as np
import pytest

import fdi_bench
from fdi_bench.evaluate.decision import Decision, motor_alarms
from fdi_bench.processes import keep_freed_memory
from fdi_bench.score import scoring

# Timings and their smoke runs: the full tier (pytest), not -m "not slow".
pytestmark = pytest.mark.slow

keep_freed_memory()  # as every pool worker does: the passes' arrays reuse freed pages


@pytest.fixture(scope="module")
def case():
    trace = fdi_bench.simulate("paper", seed=0)
    mask = scoring.evaluation_mask(trace.time, trace.fault_active, 8.0, 1.0)
    healthy = mask & ~np.any(trace.fault_active, axis=1)
    # The scores as the harness holds them: (n, 2), contiguous.
    scores = {d: np.ascontiguousarray(fdi_bench.get_detector(d).run(trace).scores)
              for d in ("diff-residual", "sm-uio")}  # fmt: skip
    return trace, healthy, scores


@pytest.mark.parametrize("detector", ["diff-residual", "sm-uio"])  # smooth, chattering
def test_tradeoff_sweep(benchmark, case, detector):
    trace, healthy, scores = case
    stat = np.abs(scores[detector])
    thr = tuple(1.2 * stat[healthy].max(axis=0))
    args = (trace.time, stat, thr, None, healthy, [], trace.dt)
    scoring.tradeoff_curve(*args)  # compile / load outside the timing
    curve = benchmark.pedantic(scoring.tradeoff_curve, args=args, rounds=7, iterations=1)
    assert len(curve["false_alarms"]) == 81
    if benchmark.stats:
        benchmark.extra_info["samples_per_s_median"] = len(trace) / benchmark.stats["median"]


def test_decision_rule_alarms(benchmark, case):
    trace, healthy, scores = case
    s = scores["sm-uio"]
    thr = tuple(1.2 * np.abs(s[healthy]).max(axis=0))
    motor_alarms(s, thr, trace.dt, Decision())
    al = benchmark.pedantic(motor_alarms, args=(s, thr, trace.dt, Decision()), rounds=7)
    assert al.shape == s.shape
    if benchmark.stats:
        benchmark.extra_info["samples_per_s_median"] = len(trace) / benchmark.stats["median"]


@pytest.mark.parametrize("detector", ["diff-residual", "sm-uio"])
def test_confusion_and_false_alarm_pass(benchmark, case, detector):
    trace, healthy, scores = case
    s = scores[detector]
    al = motor_alarms(s, tuple(1.2 * np.abs(s[healthy]).max(axis=0)), trace.dt, Decision())
    mask = scoring.evaluation_mask(trace.time, trace.fault_active, 8.0, 1.0)
    args = (trace.time, al, trace.fault_active, 8.0, 1.0, trace.dt)
    kw = {"mask": mask, "healthy": healthy}
    scoring.sample_metrics(*args, **kw)
    rec = benchmark.pedantic(scoring.sample_metrics, args=args, kwargs=kw, rounds=7)
    assert sum(v for k, v in rec.items() if k.startswith("conf_")) == np.count_nonzero(mask)
    if benchmark.stats:
        benchmark.extra_info["samples_per_s_median"] = len(trace) / benchmark.stats["median"]


def test_closed_loop_quality_of_a_trace(benchmark, case):
    trace = case[0]
    scoring.closed_loop_quality(trace, 30.0, 7.5)
    rec = benchmark.pedantic(scoring.closed_loop_quality, args=(trace, 30.0, 7.5), rounds=7)
    assert rec["cl_after"] == 30.0 and rec["rms_eps_deg"] > 0
    if benchmark.stats:
        benchmark.extra_info["samples_per_s_median"] = len(trace) / benchmark.stats["median"]


@pytest.mark.parametrize("reuse", [False, True], ids=["new", "kept"])
def test_residual_figure_of_nine_detectors(benchmark, case, tmp_path, reuse):
    from fdi_bench.report import figures
    from fdi_bench.sim.faults import FaultEvent

    trace, _, scores = case
    step = len(trace) // 4000  # the series a results folder keeps
    t = trace.time[::step]
    panels = [(f"d{k}", scores[d][::step], np.array([5.0, 5.0]))
              for k, d in enumerate(["diff-residual", "sm-uio"] * 4 + ["sm-uio"])]  # fmt: skip
    events = [FaultEvent("back", "persistent", 50.0, np.inf)]
    path = tmp_path / "r.png"

    def draw():
        figures.plot_residual_panels(t, panels, events, path, title="paper", reuse=reuse)

    draw()  # the kept figure built, matplotlib warm
    try:
        benchmark.pedantic(draw, rounds=5, iterations=1)
    finally:
        figures._KEPT.clear()
    assert path.stat().st_size > 10_000
