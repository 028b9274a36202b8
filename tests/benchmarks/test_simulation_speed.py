"""Closed-loop simulation speed: warm kernels, and a cold process with and without cache.

Run with ``pytest tests/benchmarks --benchmark-enable -n 0``; the real-time factor is stored in
each benchmark's ``extra_info``. In the normal test run (benchmarks disabled) every function
runs once, as a smoke test.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

import fdi_bench

# Timings and their smoke runs: the full tier (pytest), not -m "not slow".
pytestmark = pytest.mark.slow

_CHILD = """
import time, fdi_bench
t = time.perf_counter()
fdi_bench.simulate("paper", seed=0)
print(time.perf_counter() - t)
"""


def test_paper_100s_warm(benchmark):
    sc = fdi_bench.load_scenario("paper")
    fdi_bench.simulate(sc, seed=0)  # JIT warm-up, not timed
    trace = benchmark.pedantic(fdi_bench.simulate, args=(sc, 0), rounds=5, iterations=1)
    assert len(trace) == 1_000_000 and not trace.diverged
    if benchmark.stats:
        benchmark.extra_info["real_time_factor_median"] = sc.duration / benchmark.stats["median"]
        benchmark.extra_info["real_time_factor_best"] = sc.duration / benchmark.stats["min"]


_WORKER = """
import time, numpy as np, fdi_bench
from fdi_bench.processes import keep_freed_memory
keep_freed_memory()  # as every pool worker does
sc = fdi_bench.load_scenario("paper")
fdi_bench.simulate(sc, seed=0)
for seed in range({rounds}):
    t = time.perf_counter()
    fdi_bench.simulate(sc, seed=seed)
    print(time.perf_counter() - t)
"""


def test_paper_100s_warm_in_a_worker(benchmark):
    """As a run's worker simulates: a process that keeps the large arrays it frees, so a
    trace reuses the last one's pages (the plain benchmark above faults them in afresh)."""
    rounds = 5 if not benchmark.disabled else 1
    walls: list[float] = []

    def child():
        out = subprocess.run(
            [sys.executable, "-c", _WORKER.format(rounds=rounds)],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        walls.extend(float(line) for line in out.stdout.split())

    benchmark.pedantic(child, rounds=1, iterations=1)
    assert len(walls) == rounds and min(walls) > 0
    if benchmark.stats:
        walls.sort()
        benchmark.extra_info["real_time_factor_median"] = 100.0 / walls[len(walls) // 2]
        benchmark.extra_info["real_time_factor_best"] = 100.0 / walls[0]


@pytest.mark.parametrize(
    "changes",
    [{"plant_integrator": "rk4"}, {"differentiator.discretization": "livne-levant"},
     {"differentiator.discretization": "implicit"}, {"sample_period": 1e-3}],
    ids=["rk4", "livne-levant", "implicit", "1kHz"],
)  # fmt: skip
def test_paper_100s_warm_variants(benchmark, changes):
    """The discretization axes, timed on the 100 s paper scenario (20 s as a smoke test)."""
    if benchmark.disabled:
        changes = {**changes, "duration": 20.0, "faults[0].intervals": [[10.0, 15.0]],
                   "faults[1].start": 12.0}  # fmt: skip
    sc = fdi_bench.load_scenario("paper").with_changes(changes)
    fdi_bench.simulate(sc, seed=0)
    trace = benchmark.pedantic(fdi_bench.simulate, args=(sc, 0), rounds=3, iterations=1)
    assert not trace.diverged
    if benchmark.stats:
        benchmark.extra_info["real_time_factor_median"] = sc.duration / benchmark.stats["median"]


def _child_seconds(env) -> float:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True
    )
    return float(out.stdout.strip().splitlines()[-1])


def test_paper_100s_cold_process(benchmark, tmp_path):
    """A fresh process: first with an empty JIT cache (compiles), then reusing it. The
    smoke test (benchmarks disabled) runs the second only, on the session's cache: the
    cold compile alone takes 10-15 s of a CI worker."""
    cold = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    timings = {}

    def cold_then_cached():
        t = time.perf_counter()
        if benchmark.disabled:
            timings["cached"] = _child_seconds(dict(os.environ))
        else:
            timings["compile"] = _child_seconds(cold)
            timings["cached"] = _child_seconds(cold)
        return time.perf_counter() - t

    benchmark.pedantic(cold_then_cached, rounds=1, iterations=1)
    assert timings["cached"] > 0
    if "compile" in timings:
        benchmark.extra_info["first_call_with_compile_s"] = timings["compile"]
        benchmark.extra_info["first_call_from_disk_cache_s"] = timings["cached"]
        assert timings["cached"] < timings["compile"]
