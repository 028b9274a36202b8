"""Wall time of the default suite, warm (kernels in the disk cache, no result cache), on
2 jobs, with and without figures, and of the three-detector composition of the speed issue
(``--detectors diff-residual,sm-uio,sm-uio[mu_F=0.2] --evaluators threshold``).

``pytest tests/benchmarks/test_suite_speed.py --benchmark-enable -n 0`` runs each once (about
8 minutes in all here); ``extra_info`` holds the wall time and each phase's wall and CPU
seconds from ``--profile``. With benchmarks disabled (the normal test run) one small smoke
run checks the profile instead.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

# Timings and their smoke runs: the full tier (pytest), not -m "not slow".
pytestmark = pytest.mark.slow

TODAY = ["--detectors", "diff-residual,sm-uio,sm-uio[mu_F=0.2]", "--evaluators", "threshold"]
SMOKE_SUITE = """
description = "smoke: one short run"
seeds = 1
calibration_seeds = 1
settling = 2.0
transition = 1.0
detectors = ["diff-residual"]
evaluators = ["threshold", "cusum"]

[[cases]]
scenario = "short.toml"
"""
SHORT = """
duration = 8.0
[[faults]]
motor = "back"
gamma = 0.7
start = 5.0
"""


def _run(args: list[str], cwd) -> tuple[float, str]:
    t = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-m", "fdi_bench", "run", *args, "--profile", "--no-progress",
         "--no-cache", "--jobs", "2", "--format", "csv"],
        cwd=cwd, capture_output=True, text=True, check=True,
    )  # fmt: skip
    return time.perf_counter() - t, out.stderr


def _phases(stderr: str) -> dict[str, tuple[float, float]]:
    """The --profile table: phase -> (wall, CPU) seconds."""
    lines = stderr.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("phase "))
    table = {}
    for ln in lines[start + 1 :]:
        parts = ln.rsplit(None, 3)
        if ln.startswith("total"):
            break
        table[parts[0].strip()] = (float(parts[1]), float(parts[3]))
    return table


CONFIGS = {
    "default": [],
    "default-no-figures": ["--no-figures"],
    "today": TODAY,
    "today-no-figures": [*TODAY, "--no-figures"],
}


def test_suite_wall_time_warm_on_two_jobs(benchmark, tmp_path):
    if benchmark.disabled:  # smoke: one short run, and its profile
        (tmp_path / "short.toml").write_text(SHORT)
        (tmp_path / "smoke.toml").write_text(SMOKE_SUITE)
        wall, err = benchmark.pedantic(
            _run, args=(["smoke.toml", "--out", str(tmp_path / "out")], tmp_path)
        )
        table = _phases(err)
        assert list(table)[:2] == ["load and check", "calibrate and fit"]
        assert {"simulate and score", "draw figures"} <= set(table)
        assert all(w >= 0 and c >= 0 for w, c in table.values())
        # the workers' CPU is counted, the figure workers' too
        assert table["simulate and score"][1] > 0 and table["draw figures"][1] > 0.1
        meta = json.loads((tmp_path / "out" / "meta.json").read_text())
        assert set(meta["phases_cpu_s"]) == set(meta["phases_s"])
        return

    def every_config():
        for name, args in CONFIGS.items():
            out = tmp_path / name
            wall, err = _run(["paper", *args, "--out", str(out)], tmp_path)
            benchmark.extra_info[f"{name}: wall_s"] = wall
            for phase, (w, c) in _phases(err).items():
                benchmark.extra_info[f"{name}: {phase} wall_s"] = w
                benchmark.extra_info[f"{name}: {phase} cpu_s"] = c

    benchmark.pedantic(every_config, rounds=1, iterations=1)
