"""Evaluator throughput on 10^6 samples of two motors (calibration and JIT excluded).

Run with ``pytest tests/benchmarks --benchmark-enable -n 0``; ``extra_info`` holds samples
per second (rows of two motors) and per motor-sample.
"""

from __future__ import annotations

import numpy as np
import pytest

from fdi_bench.evaluate.registry import get_evaluator

# Timings and their smoke runs: the full tier (pytest), not -m "not slow".
pytestmark = pytest.mark.slow

N = 1_000_000


@pytest.fixture(scope="module")
def scores():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((N, 2))
    x[N // 2 :, 1] += 3.0
    return rng.standard_normal((200_000, 2)), x


@pytest.mark.parametrize(
    "spec",
    ["threshold", "threshold[confirm=0.01,hold=0.05]", "far", "far[confirm=0.01]", "cusum", "glr"],
)
def test_evaluator_batch_run(benchmark, scores, spec):
    cal, x = scores
    ev = get_evaluator(spec).calibrate([cal], 1e-4)
    ev.run(x[:1000])  # compile / load the kernels outside the timing
    res = benchmark.pedantic(ev.run, args=(x,), rounds=5, iterations=1)
    assert res.alarms.shape == (N, 2)
    if benchmark.stats:
        med = benchmark.stats["median"]
        benchmark.extra_info["samples_per_s_median"] = N / med
        benchmark.extra_info["motor_samples_per_s_median"] = 2 * N / med


def test_page_hinkley_through_river(benchmark, scores):
    """river's pure-Python loop, on 10^5 rows: for docs/evaluators.md's note on its speed."""
    cal, x = scores
    x = x[:100_000]
    ev = get_evaluator("page-hinkley").calibrate([cal], 1e-4)
    res = benchmark.pedantic(ev.run, args=(x,), rounds=2, iterations=1)
    assert res.alarms.shape == (len(x), 2)
    if benchmark.stats:
        benchmark.extra_info["samples_per_s_median"] = len(x) / benchmark.stats["median"]
