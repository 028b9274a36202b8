"""Detector throughput on the 10^6-sample ``paper`` trace (JIT warm-up excluded).

Run with ``pytest tests/benchmarks --benchmark-enable -n 0``; samples per second and us per
sample are stored in ``extra_info``.
"""

from __future__ import annotations

import numpy as np
import pytest

import fdi_bench
from fdi_bench.bench.suite import load_suite

# Timings and their smoke runs: the full tier (pytest), not -m "not slow".
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trace():
    return fdi_bench.simulate("paper", seed=0)


BATCH = list(load_suite("paper").detectors)  # every detector of the default suite


@pytest.mark.parametrize("spec", BATCH)
def test_detector_batch_run(benchmark, trace, spec):
    det = fdi_bench.get_detector(spec)
    det.run(trace)  # compile / load the kernels outside the timing
    res = benchmark.pedantic(det.run, args=(trace,), rounds=5, iterations=1)
    assert res.values.shape == (len(trace), 4)
    if benchmark.stats:
        best = benchmark.stats["min"]
        benchmark.extra_info["samples_per_s_best"] = len(trace) / best
        benchmark.extra_info["samples_per_s_median"] = len(trace) / benchmark.stats["median"]
        benchmark.extra_info["us_per_sample_median"] = benchmark.stats["median"] / len(trace) * 1e6


def _cpu_seconds(pid: int) -> float:
    """User and system seconds of ``pid`` and its live descendants (a contestant's outer
    process and the inner one that serves)."""
    import psutil

    root = psutil.Process(pid)
    return sum(sum(p.cpu_times()[:2]) for p in (root, *root.children(recursive=True)))


@pytest.mark.parametrize("spec", ["diff-residual", "sm-uio"])
def test_detector_run_in_its_contestant_process(benchmark, trace, spec):
    """The same run as the harness makes it: measurements shared read-only, the detector
    in its own process, the scores copied back. Compare with ``test_detector_batch_run``.
    The detector's work is done there (its CPU time is that process's), and its scores
    are those of the detector run here."""
    import os

    from fdi_bench.sandbox.client import Sandbox
    from fdi_bench.sandbox.transport import SharedRecord

    cls = type(fdi_bench.get_detector(spec))
    box = Sandbox(f"{cls.__module__}:{cls.__qualname__}", {})
    box.load()
    try:
        pid = box._proc.pid
        assert pid != os.getpid()
        before = _cpu_seconds(pid)
        with SharedRecord.of_trace(trace) as record:
            scores, _, _ = benchmark.pedantic(box.run, args=(record,), rounds=5, iterations=1)
        # A run of 10^6 samples (each round) takes some tens of milliseconds of its CPU.
        assert _cpu_seconds(pid) - before >= 0.02
        assert box._proc.pid == pid  # the same process served every round
    finally:
        box.close()
    assert scores.shape == (len(trace), 2)
    np.testing.assert_array_equal(scores, fdi_bench.get_detector(spec).run(trace).values[:, :2])
    if benchmark.stats:
        benchmark.extra_info["samples_per_s_median"] = len(trace) / benchmark.stats["median"]


@pytest.mark.parametrize("spec", ["diff-residual", "sm-uio"])
def test_detector_run_in_its_contestant_process_on_a_new_record_each_time(benchmark, trace,
                                                                           spec):  # fmt: skip
    """As a suite runs it: each run on a record just put in shared memory (the putting is
    not timed), so what a new record costs the contestant (mapping it, faulting its pages
    in) is in the time. Compare with the run on one record again and again above."""
    from fdi_bench.sandbox.client import Sandbox
    from fdi_bench.sandbox.transport import SharedRecord

    cls = type(fdi_bench.get_detector(spec))
    box = Sandbox(f"{cls.__module__}:{cls.__qualname__}", {})
    box.load()
    records: list[SharedRecord] = []

    def new_record():
        while records:  # the last one closed first, as a task closes its record
            records.pop().close()
        records.append(SharedRecord.of_trace(trace))
        return (records[-1],), {}

    try:
        scores, _, _ = benchmark.pedantic(box.run, setup=new_record, rounds=5, iterations=1)
    finally:
        for r in records:
            r.close()
        box.close()
    assert scores.shape == (len(trace), 2)
    np.testing.assert_array_equal(scores, fdi_bench.get_detector(spec).run(trace).values[:, :2])
    if benchmark.stats:
        benchmark.extra_info["samples_per_s_median"] = len(trace) / benchmark.stats["median"]
