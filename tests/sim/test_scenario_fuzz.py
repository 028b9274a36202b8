"""Property-based tests of the scenario loader: malformed input never gives a traceback
and never an accepted invalid value."""

import copy
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fdi_bench.plants.helicopter.model import PlantParams
from fdi_bench.sim.faults import FAULT_KINDS
from fdi_bench.sim.scenario import Scenario, ScenarioError, load_scenario, scenario_from_dict

BASE = load_scenario("paper").to_dict()
PARAMS = PlantParams.names()

not_a_number = st.one_of(
    st.text(max_size=5),
    st.booleans(),
    st.lists(st.integers(), max_size=2),
    st.none(),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=1),
)
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])
non_positive = st.one_of(st.floats(max_value=0.0, allow_nan=False), st.integers(max_value=0))
negative = st.one_of(
    st.floats(max_value=-1e-12, allow_nan=False, allow_infinity=False), st.integers(max_value=-1)
)
bad_positive = st.one_of(non_positive, non_finite, not_a_number)
bad_gamma = st.one_of(
    st.floats(min_value=1.0000001, allow_nan=False), non_positive, non_finite, not_a_number
)
identifier = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12)


def _set(d, path, value):
    node = d
    for p in path[:-1]:
        node = node[p]
    if value is _DELETE:
        node.pop(path[-1], None)
    else:
        node[path[-1]] = value


_DELETE = object()


@st.composite
def invalid_scenarios(draw):
    """The paper scenario with one change that makes it invalid, and the key to blame."""
    d = copy.deepcopy(BASE)
    kind = draw(
        st.sampled_from(
            [
                "duration",
                "dt",
                "sample_period",
                "multiple",
                "gamma",
                "fault_start",
                "fault_end",
                "fault_after_end",
                "plant",
                "model",
                "noise",
                "unknown_top",
                "unknown_section",
                "unknown_fault",
                "gain_set",
                "overlap",
                "intervals",
                "order",
                "initial",
                "motor",
                "kind",
                "mu",
                "gyro_noise",
                "L",
            ]
        )
    )
    if kind in ("duration", "dt", "sample_period"):
        _set(d, [kind], draw(bad_positive))
        return d, kind
    if kind == "multiple":
        d["dt"] = 1e-4
        k = draw(st.integers(1, 50))
        d["sample_period"] = k * 1e-4 + draw(st.floats(1e-6, 9e-5))
        return d, "sample_period"
    if kind == "gamma":
        i = draw(st.integers(0, 1))
        d["faults"][i]["gamma"] = draw(bad_gamma)
        return d, f"faults[{i}].gamma"
    if kind == "fault_start":
        d["faults"][1]["start"] = draw(st.one_of(negative, non_finite, not_a_number))
        return d, "faults[1].start"
    if kind == "fault_end":
        d["faults"][1]["end"] = draw(st.floats(0.0, 30.0))
        return d, "faults[1].end"
    if kind == "fault_after_end":
        d["faults"][1]["start"] = draw(st.floats(100.0, 1e6))
        return d, "faults[1].start"
    if kind in ("plant", "model"):
        name = draw(st.sampled_from(PARAMS))
        d[kind][name] = draw(bad_positive)
        return d, f"{kind}.{name}"
    if kind == "noise":
        d["sensors"]["noise"] = draw(st.one_of(negative, non_finite, not_a_number))
        return d, "sensors.noise"
    if kind == "unknown_top":
        key = draw(identifier.filter(lambda k: k not in BASE))
        d[key] = 1
        return d, key
    if kind == "unknown_section":
        sec = draw(st.sampled_from(["plant", "model", "actuator", "sensors", "differentiator"]))
        key = draw(identifier.filter(lambda k: k not in BASE[sec]))
        d[sec][key] = 1.0
        return d, f"{sec}.{key}"
    if kind == "unknown_fault":
        # faults[1] is persistent: any key but its own is unknown to it
        own = ("motor", "kind", *FAULT_KINDS["persistent"].keys)
        key = draw(identifier.filter(lambda k: k not in own))
        d["faults"][1][key] = 1.0
        return d, f"faults[1].{key}"
    if kind == "gain_set":
        d["gains"] = draw(identifier.filter(lambda k: k not in ("simulation", "experimental")))
        return d, "gains"
    if kind == "overlap":
        d["faults"].append(
            {
                "motor": "back",
                "kind": "persistent",
                "gamma": 0.8,
                "start": draw(st.floats(30.0, 99.0)),
            }
        )
        return d, "faults[2]"
    if kind == "intervals":
        a = draw(st.floats(0.0, 90.0))
        d["faults"][0]["intervals"] = [[a, a - draw(st.floats(0.0, 10.0))]]
        return d, "faults[0].intervals[0]"
    if kind == "order":
        d["differentiator"]["order"] = draw(
            st.one_of(
                st.integers(max_value=0),
                st.integers(min_value=6),
                st.floats(1.5, 4.5),
                not_a_number,
            )
        )
        return d, "differentiator.order"
    if kind == "initial":
        d["initial_state_deg"] = draw(
            st.one_of(
                st.lists(st.floats(-1, 1), max_size=5),
                st.just([draw(st.floats(25.001, 1e3)), 0, 0, 0, 0, 0]),
                st.just([0, 0, 0, 0, 0, math.nan]),
            )
        )
        return d, "initial_state_deg"
    if kind == "motor":
        d["faults"][0]["motor"] = draw(
            st.one_of(identifier.filter(lambda k: k not in ("front", "back")), not_a_number)
        )
        return d, "faults[0].motor"
    if kind == "kind":
        d["faults"][1]["kind"] = draw(
            identifier.filter(
                lambda k: (
                    k not in ("persistent", "intermittent", "incipient", "oscillatory", "bias")
                )
            )
        )
        return d, "faults[1].kind"
    if kind == "mu":
        d["actuator"]["mu"] = draw(st.one_of(negative, non_finite, not_a_number))
        return d, "actuator.mu"
    if kind == "gyro_noise":
        d["sensors"]["gyro_noise"] = draw(st.one_of(negative, non_finite, not_a_number))
        return d, "sensors.gyro_noise"
    d["differentiator"]["L"] = draw(
        st.one_of(bad_positive, st.lists(st.floats(1, 10), min_size=1, max_size=2))
    )
    return d, "differentiator.L"


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(invalid_scenarios())
@pytest.mark.slow
def test_every_invalid_scenario_is_refused_with_its_key(case):
    data, key = case
    try:
        scenario_from_dict(data, source="<fuzz>")
    except ScenarioError as exc:
        assert str(exc).startswith("<fuzz>: ")
        assert exc.key.startswith(key.split(".")[0].split("[")[0]), (key, str(exc))
    else:
        raise AssertionError(f"accepted an invalid value at {key}: {data}")


junk_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10, 10**6), st.floats(), st.text(max_size=6)),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)
keys = st.one_of(st.sampled_from(list(BASE)), st.text(max_size=8))


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(keys, junk_values, max_size=6))
@pytest.mark.slow
def test_arbitrary_input_gives_a_scenario_error_or_a_valid_scenario(data):
    try:
        sc = scenario_from_dict(data, source="<junk>", default_id="junk")
    except ScenarioError:
        return
    assert isinstance(sc, Scenario)
    assert sc.duration > 0 and sc.dt > 0 and math.isfinite(sc.duration)
    assert all(0 < f.gamma <= 1 for f in sc.faults)
    assert scenario_from_dict(sc.to_dict(), source="<again>") == sc
