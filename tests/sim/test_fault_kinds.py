"""Adding a fault kind is one class and one registration; scenario files then accept it."""

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

import fdi_bench
from fdi_bench.sim.faults import FAULT_KINDS, Fault, make_fault, register_fault_kind
from fdi_bench.sim.scenario import ScenarioError, scenario_from_dict


@dataclass(frozen=True, kw_only=True)
class Stuck(Fault):
    """Test kind: the motor's voltage is stuck at ``volts`` from ``start`` on."""

    volts: float
    start: float = 0.0
    end: float = math.inf
    kind: ClassVar[str] = "stuck"
    keys: ClassVar[tuple[str, ...]] = ("volts", "start")

    @property
    def gamma(self):
        return 1.0

    def act(self, elapsed, gamma, bias):
        gamma *= 0.0  # V* = 0 V + b
        bias += self.volts

    @classmethod
    def from_table(cls, r, motor):
        return cls(motor, volts=r.number("volts", 0.0), start=r.number("start", 0.0, low=0.0))

    def to_dict(self):
        return {**super().to_dict(), "volts": self.volts, "start": self.start}


@pytest.fixture
def stuck_kind():
    register_fault_kind(Stuck)
    yield Stuck
    FAULT_KINDS.pop("stuck")


def test_a_registered_fault_kind_loads_round_trips_and_acts_in_the_simulation(stuck_kind):
    data = {
        "id": "stuck",
        "duration": 2.0,
        "sample_period": 1e-3,
        "faults": [{"motor": "front", "kind": "stuck", "volts": -3.0, "start": 1.0}],
    }
    sc = scenario_from_dict(data)
    assert isinstance(sc.faults[0], Stuck)
    assert scenario_from_dict(sc.to_dict()) == sc
    tr = fdi_bench.simulate(sc)
    after = tr.time >= 1.0
    # Applied voltage is the stuck value (inside the +-12 V supply), commanded is not.
    assert np.all(tr.applied[after, 0] == -3.0)
    assert np.all(tr.applied[~after, 0] == tr.inputs[~after, 0])
    assert tr.fault_active[after, 0].all() and not tr.fault_active[:, 1].any()


def test_an_unknown_key_of_a_registered_kind_is_refused_with_its_name(stuck_kind):
    data = {"id": "x", "faults": [{"motor": "front", "kind": "stuck", "gamma": 0.5}]}
    with pytest.raises(ScenarioError, match=r"faults\[0\]\.gamma: unknown key"):
        scenario_from_dict(data)


def test_kinds_are_listed_from_the_registry(stuck_kind):
    with pytest.raises(ValueError, match="persistent, intermittent.*stuck"):
        make_fault("front", kind="sudden")
