"""The plant registry and a scenario's ``[plant] kind``."""

import dataclasses

import pytest

from fdi_bench.sim.plant import DEFAULT_PLANT, Plant, get_plant, plant_kinds, register_plant
from fdi_bench.sim.scenario import ScenarioError, load_scenario, scenario_from_dict


def test_the_helicopter_is_the_default_and_a_built_in_kind():
    assert DEFAULT_PLANT == "helicopter" and "helicopter" in plant_kinds()
    heli = get_plant()
    assert heli is get_plant("helicopter") and heli.kind == "helicopter"
    # Its spec, parameters and gain sets are what its scenarios use.
    sc = load_scenario("paper")
    assert sc.kind == "helicopter" and sc.system is heli and sc.spec is heli.spec
    assert type(sc.plant) is heli.params and type(sc.model) is heli.params
    assert sc.gains == heli.gain_sets[sc.gain_set]
    assert len(sc.initial_state_deg) == heli.n_states == len(heli.spec.states)


def test_an_unknown_kind_is_refused_naming_the_kinds_there_are():
    with pytest.raises(ValueError, match="unknown plant kind 'quadrotor'; allowed: helicopter"):
        get_plant("quadrotor")
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({"id": "x", "plant": {"kind": "quadrotor"}}, source="x.toml")
    assert err.value.key == "plant.kind" and "helicopter" in str(err.value)


def test_kind_belongs_to_the_plant_table_not_the_model():
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict({"id": "x", "model": {"kind": "helicopter"}}, source="x.toml")
    assert err.value.key.startswith("model")


def test_naming_the_default_kind_changes_nothing_a_record_is_keyed_by():
    plain = scenario_from_dict({"id": "x", "duration": 1.0})
    named = scenario_from_dict({"id": "x", "duration": 1.0, "plant": {"kind": "helicopter"}})
    assert named == plain and named.content() == plain.content()
    assert "kind" not in plain.to_dict()["plant"]


def test_a_kind_cannot_be_registered_twice_by_accident():
    @dataclasses.dataclass(frozen=True)
    class P:
        a: float = 1.0

    class Other(Plant):
        kind = "helicopter"
        params = P

    with pytest.raises(ValueError, match="registered already"):
        register_plant(Other())
    with pytest.raises(ValueError, match="needs a kind"):
        register_plant(Plant())
    assert get_plant("helicopter").kind == "helicopter"
