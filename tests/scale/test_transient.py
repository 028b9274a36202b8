"""A failure that may come from outside a contestant's code is tried again by the next
run, and only it: the records that succeeded are served from the store."""

import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import load_suite

SCEN = """
duration = 20.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.7
start = 12.0
"""

SUITE = """
seeds = 2
calibration_seeds = 1
settling = 8.0
transition = 1.0

[[cases]]
scenario = "back.toml"
"""

# Slow while a file "slow" lies beside it (its own folder, which a contestant may read):
# a machine that was busy, say. Raises while a file "broken" does: its own mistake.
PLUGIN = """
import threading
from pathlib import Path

from fdi_bench.detectors.diff_residual import DiffResidual

HERE = Path(__file__).parent


class Moody(DiffResidual):
    name = "moody"

    def _run(self, meas):
        if (HERE / "broken").exists():
            raise ValueError("broken on purpose")
        if (HERE / "slow").exists():
            threading.Event().wait()  # never answers: a timeout on any machine
        return super()._run(meas)
"""

# The plug-in's records: its calibration (1) and fit at the budget (1), and 2 seeds x 2
# levels of evaluation; the other entrants' (diff-residual, oracle, no-alarm) as many.
MINE, OTHERS = 1 + 1 + 2 * 2, 3 * (1 + 1 + 2 * 2)


@pytest.fixture
def folder(tmp_path, monkeypatch):
    (tmp_path / "back.toml").write_text(SCEN)
    (tmp_path / "suite.toml").write_text(SUITE)
    (tmp_path / "plug").mkdir()
    (tmp_path / "plug" / "moody_plugin.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path / "plug"))
    return tmp_path


def _run(folder, timeout=None):
    return run_suite(
        load_suite(folder / "suite.toml"),
        detectors=["diff-residual", "moody_plugin:Moody"],
        out=str(folder / "out"),
        progress=False,
        checks=False,
        timeout=timeout,
        jobs=1,
    )


def _rows(results, name):
    return [r for r in results.runs if r["detector"] == name]


def test_a_rerun_after_a_timeout_computes_exactly_the_failed_records_again(folder):
    (folder / "plug" / "slow").touch()
    first = _run(folder, timeout=1.0)
    mine = _rows(first, "moody")
    assert mine and {r["status"] for r in mine} == {"timeout"}, mine[0]["reason"]
    # Every record tried; its calibration and fit stored as failures, its evaluation
    # records failed (a failed evaluation is never served).
    assert first.meta["records_computed"] == OTHERS + MINE
    assert first.meta["records_failed"] == 2 * 2
    (folder / "plug" / "slow").unlink()  # the machine is quiet again
    second = _run(folder, timeout=1.0)
    assert {r["status"] for r in _rows(second, "moody")} == {"ok"}
    assert second.meta["records_computed"] == MINE
    assert second.meta["records_cached"] == OTHERS
    # Now ok, it is what diff-residual is (the same code), on every record.
    key = ("case", "seed", "level", "detected", "delay_back", "threshold_back")
    honest = [{k: r.get(k) for k in key} for r in _rows(second, "diff-residual")]
    assert [{k: r.get(k) for k in key} for r in _rows(second, "moody")] == honest
    assert _run(folder).meta["records_computed"] == 0


def test_a_failure_of_the_contestants_own_code_is_kept_until_its_code_changes(folder):
    (folder / "plug" / "broken").touch()
    first = _run(folder)
    mine = _rows(first, "moody")
    assert mine and {r["status"] for r in mine} == {"error"}, mine[0]["reason"]
    (folder / "plug" / "broken").unlink()
    # Its stored calibration failure stands (keyed on its code, which did not change):
    # only its evaluation records (2 seeds x 2 levels), a failure never served, are tried
    # again, and fail again for want of a threshold.
    second = _run(folder)
    assert {r["status"] for r in _rows(second, "moody")} == {"error"}
    assert second.meta["records_computed"] == second.meta["records_failed"] == 2 * 2
    assert second.meta["records_cached"] == OTHERS + 1 + 1


@pytest.mark.slow
def test_with_no_limit_given_a_sleeping_contestant_ends_at_the_default_real_time_limit(
    tmp_path, monkeypatch
):
    from fdi_bench.bench import harness

    monkeypatch.setattr(harness, "MIN_TIMEOUT", 1.0)  # the floor and the piece, below a
    monkeypatch.setattr(harness, "FIT_PIECE", 1.0)  # record's 3 s, so that 3 s is the limit
    (tmp_path / "short.toml").write_text(
        'duration = 3.0\nsample_period = 1e-3\n[[faults]]\nmotor = "back"\ngamma = 0.7\n'
        "start = 2.0\n"
    )
    (tmp_path / "suite.toml").write_text(
        "seeds = 1\ncalibration_seeds = 1\nsettling = 1.0\ntransition = 0.5\n"
        '[[cases]]\nscenario = "short.toml"\n'
    )
    (tmp_path / "plug").mkdir()
    (tmp_path / "plug" / "moody_plugin.py").write_text(PLUGIN)
    (tmp_path / "plug" / "slow").touch()  # it never answers on any record
    monkeypatch.syspath_prepend(str(tmp_path / "plug"))
    res = run_suite(load_suite(tmp_path / "suite.toml"), progress=False, checks=False,
                    detectors=["diff-residual", "moody_plugin:Moody"], jobs=1)  # fmt: skip
    assert res.meta["timeout_s"] == 3.0
    mine = _rows(res, "moody")
    assert mine and {r["status"] for r in mine} == {"timeout"}, mine[0]["reason"]
    assert "ran longer than the 3 s limit" in mine[0]["reason"]
    assert {r["status"] for r in _rows(res, "diff-residual")} == {"ok"}
