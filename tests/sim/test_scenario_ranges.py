"""Ranges in scenarios: drawn per seed within their bounds, refused where they cannot be."""

import math

import pytest

from fdi_bench import simulate
from fdi_bench.sim.scenario import ScenarioError, scenario_from_dict

BASE = {"id": "r", "duration": 30.0, "sample_period": 1e-3}


def _fault(**fields):
    return {**BASE, "faults": [{"motor": "back", "gamma": 0.7, **fields}]}


def test_draws_stay_within_their_bounds_and_a_duration_follows_its_start():
    sc = scenario_from_dict(
        {
            **_fault(start={"uniform": [10.0, 20.0]}, duration=2.0),
            "initial_state_deg": [{"uniform": [-4.0, 4.0]}, 5.0, -2.0, 0.0, 0.0, 0.0],
        }
    )
    for seed in range(20):
        d = sc.drawn(seed)
        f = d.faults[0]
        assert 10.0 <= f.start <= 20.0 and math.isclose(f.end - f.start, 2.0)
        assert -4.0 <= d.initial_state_deg[0] <= 4.0 and d.ranges == ()
    assert len({sc.drawn(s).faults[0].start for s in range(20)}) == 20


def test_simulate_uses_the_drawn_schedule():
    sc = scenario_from_dict(_fault(start={"uniform": [10.0, 20.0]}))
    trace = simulate(sc, seed=3)
    start = sc.drawn(3).faults[0].start
    first = trace.time[trace.fault_active[:, 1]][0]
    assert trace.scenario.faults[0].start == start
    assert start <= first < start + 2e-3


@pytest.mark.parametrize(
    "data, fragment",
    [
        ({**BASE, "duration": {"uniform": [10.0, 20.0]}}, "allowed for fault times and sizes"),
        (_fault(start={"uniform": [20.0, 10.0]}), "low <= high"),
        (_fault(start={"uniform": [10.0]}), "low <= high"),
        (_fault(start={"uniform": [10.0, 40.0]}), "after the end of the run"),
        (_fault(gamma={"uniform": [0.5, 1.5]}), "gamma: must be <= 1.0"),
        (_fault(start={"uniform": [1.0, 2.0]}, end=5.0, duration=1.0), "end or duration"),
    ],
)
def test_a_bad_range_is_refused_naming_its_key(data, fragment):
    with pytest.raises(ScenarioError, match=fragment.replace("(", r"\(")):
        scenario_from_dict(data)
