"""What the operating-system sandbox costs a contestant, side by side with a contestant
process without it (``--sandbox process``): its start-up (the process started, contained and
its detector loaded) and a record's round trip on a short record (2 s at 1 kHz: the cost
per record, not the detector's work, dominates).

``pytest tests/benchmarks/test_containment_speed.py --benchmark-enable -n 0``; compare the
two levels' medians (``extra_info`` holds the level each reached).
"""

from __future__ import annotations

import pytest

import fdi_bench
from fdi_bench.sandbox import containment

# Timings and their smoke runs: the full tier (pytest), not -m "not slow".
pytestmark = pytest.mark.slow

SHORT = """
duration = 2.0
[[faults]]
motor = "back"
gamma = 0.7
start = 1.0
"""
LEVELS = ["namespaces", "process"]


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    path = tmp_path_factory.mktemp("containment") / "short.toml"
    path.write_text(SHORT)
    return fdi_bench.simulate(str(path), seed=0)


def _target(spec: str) -> str:
    cls = type(fdi_bench.get_detector(spec))
    return f"{cls.__module__}:{cls.__qualname__}"


@pytest.mark.parametrize("level", LEVELS)
def test_contestant_start_up(benchmark, monkeypatch, level):
    from fdi_bench.sandbox.client import Sandbox

    monkeypatch.setenv(containment.LEVEL_ENV, level)
    reached = []

    def start():
        box = Sandbox(_target("diff-residual"), {})
        box.load()
        reached.append(box.description["sandbox"])
        box.close()

    benchmark.pedantic(start, rounds=10, iterations=1, warmup_rounds=1)
    assert set(reached) == {level}
    benchmark.extra_info["level"] = level


@pytest.mark.parametrize("level", LEVELS)
def test_record_round_trip(benchmark, monkeypatch, trace, level):
    from fdi_bench.sandbox.client import Sandbox
    from fdi_bench.sandbox.transport import SharedRecord

    monkeypatch.setenv(containment.LEVEL_ENV, level)
    box = Sandbox(_target("diff-residual"), {})
    assert box.load()["sandbox"] == level
    try:
        with SharedRecord.of_trace(trace) as record:
            box.run(record)  # its kernels loaded outside the timing
            scores, _, _ = benchmark.pedantic(box.run, args=(record,), rounds=30, iterations=1)
    finally:
        box.close()
    assert scores.shape == (len(trace), 2)
    benchmark.extra_info["level"] = level
