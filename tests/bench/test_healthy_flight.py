"""A long fault-free flight, streamed in pieces and scored for false alarms, gives the
records that the same flight scored whole gives."""

from pathlib import Path

import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import load_suite
from fdi_bench.bench.tasks import TIMING_FIELDS

EVALUATORS = Path(__file__).parents[1] / "hostile_evaluators"

# A flight short enough to score whole, and the same flight streamed: each of its 40 s in
# pieces of 7 s (the first before settling ends).
SCEN = """
duration = 40.0
sample_period = 1e-3
"""

# A budget loose enough that the rows at it raise false alarms to count (per motor 2,000
# per hour of 2 x 32 s of calibration: 35 allowed), and a CUSUM that alarms more often.
SUITE = """
seeds = 2
calibration_seeds = 2
settling = 8.0
transition = 1.0
false_alarm_budget = 4000.0
detectors = ["diff-residual", "kalman[q_fault=0.1,mu=0.2]"]
evaluators = ["threshold", "cusum[per_hour=500]", "plugins:CopyOfFar[per_hour=800]"]

[[cases]]
scenario = "ff.toml"
group = "whole"

[[cases]]
scenario = "ff.toml"
group = "streamed"
duration = 40.0
"""

# Fields that are sums over samples: the same values, added in another order.
SUMS = ("offset_front", "offset_back", "estimate_rmse_front", "estimate_rmse_back")
# Whole runs only: the AUC (nothing faulty: none either way) and metrics computed on
# whole runs.
WHOLE_ONLY = ("estimate_noise_V", "auc_front", "auc_back")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    from fdi_bench.bench import tasks

    d = tmp_path_factory.mktemp("healthy")
    (d / "ff.toml").write_text(SCEN)
    (d / "suite.toml").write_text(SUITE)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tasks, "FIT_PIECE", 7.0)
        mp.syspath_prepend(str(EVALUATORS))
        return run_suite(load_suite(d / "suite.toml"), jobs=1, progress=False)


def _by_row(results, group):
    return {(r["detector"], r["level"], r["seed"]): r for r in results.runs
            if r["group"] == group}  # fmt: skip


@pytest.mark.slow
def test_the_streamed_flight_has_the_records_of_the_whole_one(results):
    whole, streamed = _by_row(results, "whole"), _by_row(results, "streamed")
    # 2 seeds x (2 detectors x 3 rows x 2 levels + 2 references x 2 levels)
    assert whole.keys() == streamed.keys() and len(whole) == 2 * (2 * 3 * 2 + 2 * 2)
    alarmed = 0
    for key, w in whole.items():
        s = streamed[key]
        assert s["status"] == w["status"] == "ok", (key, s.get("reason"))
        assert s["healthy_flight_s"] == 40.0 and "healthy_flight_s" not in w
        for field, value in w.items():
            if field in (*TIMING_FIELDS, *WHOLE_ONLY, "case", "group"):
                continue
            if field in SUMS and value is not None:
                assert s[field] == pytest.approx(value, rel=1e-9, abs=1e-12), (key, field)
            else:
                assert s[field] == value, (key, field)
        alarmed += w["false_alarms"]
    assert alarmed > 20  # the rows at the loose budget alarm: the counts are exercised


@pytest.mark.slow
def test_the_streamed_flights_sweep_equals_the_whole_ones(results):
    curves = {}
    for c in results.curves:
        curves.setdefault(c["group"], {})[(c["detector"], c["seed"])] = c
    assert curves["whole"].keys() == curves["streamed"].keys()
    for key, w in curves["whole"].items():
        s = curves["streamed"][key]
        for field in ("false_alarms", "false_alarms_front", "false_alarms_back"):
            assert s[field] == w[field], (key, field)
        assert s["healthy_hours"] == pytest.approx(w["healthy_hours"], rel=1e-12)
    assert any(max(c["false_alarms"]) > 0 for c in curves["streamed"].values())


def test_a_streamed_case_must_be_fault_free(tmp_path):
    from fdi_bench.tomlfile import ScenarioError

    (tmp_path / "f.toml").write_text(
        SCEN + '[[faults]]\nmotor = "back"\ngamma = 0.7\nstart = 20.0\n'
    )
    (tmp_path / "s.toml").write_text('[[cases]]\nscenario = "f.toml"\nduration = 60.0\n')
    with pytest.raises(ScenarioError, match="duration: streams a fault-free case only"):
        load_suite(tmp_path / "s.toml")


@pytest.mark.slow
def test_a_streamed_evaluator_row_times_its_evaluator_over_every_piece(results):
    streamed = [r for r in results.runs if r["group"] == "streamed" and r["status"] == "ok"]
    evaluated = [r for r in streamed if r.get("evaluator") or r["level"] == "budget"]
    assert evaluated and all(r["evaluator_us_per_sample"] > 0 for r in evaluated)
    own_rule = [r for r in streamed if r not in evaluated]
    assert own_rule and all(r.get("evaluator_us_per_sample") is None for r in own_rule)
