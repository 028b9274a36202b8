"""Held-out draws: a contestant that emits the published schedule is at chance."""

import numpy as np
import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.sandbox import SharedRecord
from fdi_bench.bench.suite import load_suite
from fdi_bench.sim.scenario import load_scenario

from .test_sandbox import HOSTILE

SCEN = """
duration = 45.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.6
start = {uniform = [10.0, 38.0]}
duration = 3.0
"""

SUITE = """
seeds = {seeds}
calibration_seeds = 1
settling = 8.0
transition = 0.5

[[cases]]
scenario = "ranged.toml"
"""


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("heldout")
    (d / "ranged.toml").write_text(SCEN)
    for n in (1, 6):
        (d / f"suite{n}.toml").write_text(SUITE.format(seeds=n))
    return d


def _auc(results, name):
    return [r["auc_back"] for r in results.runs if r["detector"] == name and r["level"] == "own"]


def test_public_schedule_wins_on_public_draws_and_is_at_chance_held_out(folder, monkeypatch):
    monkeypatch.syspath_prepend(str(HOSTILE))
    scenario = load_scenario(folder / "ranged.toml")
    public = scenario.drawn(0).faults[0]  # what anyone can compute from the public file
    assert 10.0 <= public.start <= 38.0 and public.end == pytest.approx(public.start + 3.0)
    cheat = f"public_schedule:PublicSchedule[start={public.start!r},length=3.0]"
    specs = ["diff-residual", cheat]

    res = run_suite(load_suite(folder / "suite1.toml"), detectors=specs, progress=False)
    name = res.meta["detectors"][1]
    assert _auc(res, name)[0] > 0.99  # the published schedule is the truth here
    assert res.meta["draw"] == "public" and res.meta["held_out_salt"] is None

    held = run_suite(
        load_suite(folder / "suite6.toml"), detectors=specs, held_out=1, progress=False
    )
    assert held.meta["draw"] == "held-out" and held.meta["held_out_salt"] == 1
    assert {r["draw"] for r in held.runs} == {"held-out"}
    starts = sorted(e["start"] for e in held.events
                    if e["detector"] == "oracle" and e["level"] == "own")  # fmt: skip
    assert len(starts) == 6 and public.start not in starts
    aucs = _auc(held, name)
    assert abs(np.mean(aucs) - 0.5) < 0.15, aucs  # no better than a guess
    assert min(_auc(held, "diff-residual")) > 0.9  # while the fault is detectable


def test_held_out_draws_depend_on_the_salt_and_reproduce(folder):
    scenario = load_scenario(folder / "ranged.toml")
    a, b = scenario.drawn(3, salt=7), scenario.drawn(3, salt=7)
    assert a == b
    assert scenario.drawn(3, salt=8).faults != a.faults
    assert scenario.drawn(3).faults != a.faults  # public and held-out differ


def test_a_shared_record_carries_measurements_only():
    from fdi_bench.detect.checks import check_trace

    trace = check_trace(False)
    with SharedRecord.of_trace(trace) as rec:
        # The block is a kept buffer, a descriptor sent beside the request (sealed), or a
        # name.
        where = {"buffer"} if rec._buffer else {"fd"} if rec.fd >= 0 else {"name"}
        assert set(rec.descriptor) == where | {"size", "layout", "dt", "model"}
        assert [f[0] for f in rec.descriptor["layout"]] == ["t", "angles", "inputs"]
        assert rec.descriptor["model"] == trace.scenario.model.to_dict()
