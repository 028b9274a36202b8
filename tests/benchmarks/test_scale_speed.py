"""Scaling: the default suite on 1 and 2 worker processes, and peak memory against runs.

``pytest tests/benchmarks --benchmark-enable -n 0`` runs the full default suite twice (about
3.5 minutes) and a 200-run sweep; with benchmarks disabled (the normal test run) both run
small smoke versions instead (one short run on two jobs; 2 and 5 runs).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

# Timings and their smoke runs: the full tier (pytest), not -m "not slow".
pytestmark = pytest.mark.slow

_RSS_CHILD = """
import json, resource, sys, time
from fdi_bench.cli import main
t = time.perf_counter()
code = main(sys.argv[1:])
print(json.dumps({"code": code, "wall": time.perf_counter() - t,
                  "rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""


def _run(args, cwd) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", _RSS_CHILD, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_default_suite_two_jobs_against_one(benchmark, tmp_path):
    smoke = benchmark.disabled
    suite = "paper"
    if smoke:  # one short run: the two-job path, not the suite's cost
        (tmp_path / "short.toml").write_text(SHORT)
        (tmp_path / "s1.toml").write_text(SWEEP.format(seeds=1))
        suite = str(tmp_path / "s1.toml")
    timings = {}

    # Smoke (benchmarks disabled): the two-job path only; one job is every other test's.
    counts = (2,) if smoke else (1, 2)

    def both():
        for jobs in counts:
            t = time.perf_counter()
            r = _run(
                [
                    "run",
                    suite,
                    "--jobs",
                    str(jobs),
                    "--no-cache",
                    "--no-figures",
                    "--no-progress",
                    "--format",
                    "csv",
                    "--out",
                    str(tmp_path / f"j{jobs}"),
                ],
                tmp_path,
            )
            assert r["code"] == 0
            timings[jobs] = time.perf_counter() - t

    benchmark.pedantic(both, rounds=1, iterations=1)
    runs = json.loads((tmp_path / "j2" / "meta.json").read_text())["runs"]
    benchmark.extra_info["wall_s_jobs2"] = timings[2]
    benchmark.extra_info["runs_per_s_jobs2"] = runs / timings[2]
    if 1 in timings:
        benchmark.extra_info["wall_s_jobs1"] = timings[1]
        benchmark.extra_info["speedup"] = timings[1] / timings[2]
        benchmark.extra_info["runs_per_s_jobs1"] = runs / timings[1]


SWEEP = """
description = "memory: many runs of a short scenario"
seeds = {seeds}
calibration_seeds = 1
settling = 2.0
transition = 1.0
detectors = ["diff-residual"]

[[cases]]
scenario = "short.toml"
"""

SHORT = """
duration = 10.0
[[faults]]
motor = "back"
gamma = 0.7
start = 5.0
"""


def test_peak_memory_does_not_grow_with_the_number_of_runs(benchmark, tmp_path):
    (tmp_path / "short.toml").write_text(SHORT)
    result = {}

    small, large = (2, 5) if benchmark.disabled else (10, 200)  # smoke: the path only

    def sweep():
        for n in (small, large):
            (tmp_path / f"s{n}.toml").write_text(SWEEP.format(seeds=n))
            result[n] = _run(
                [
                    "run",
                    str(tmp_path / f"s{n}.toml"),
                    "--jobs",
                    "1",
                    "--no-figures",
                    "--no-progress",
                    "--format",
                    "csv",
                    "--out",
                    str(tmp_path / f"r{n}"),
                ],
                tmp_path,
            )

    benchmark.pedantic(sweep, rounds=1, iterations=1)
    r_small, r_large = result[small]["rss_kb"], result[large]["rss_kb"]
    benchmark.extra_info[f"peak_rss_MB_{small}_runs"] = r_small / 1024
    benchmark.extra_info[f"peak_rss_MB_{large}_runs"] = r_large / 1024
    benchmark.extra_info["rss_ratio"] = r_large / r_small
    benchmark.extra_info[f"runs_per_s_{large}"] = large / result[large]["wall"]
    assert result[small]["code"] == result[large]["code"] == 0
    runs = [
        json.loads((tmp_path / f"r{n}" / "meta.json").read_text())["runs"] for n in (small, large)
    ]
    assert runs[1] > runs[0]  # the larger sweep did more runs
    # The command's peak resident memory: within 10 % (smoke: 2 against 5 runs) or 25 %
    # (10 against 200 runs; a trace kept per run would double it).
    grow = 1.10 if benchmark.disabled else 1.25
    assert r_large <= grow * r_small, (r_small, r_large)
