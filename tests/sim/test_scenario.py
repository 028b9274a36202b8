import math

import pytest

from fdi_bench.sim.scenario import ScenarioError, list_scenarios, load_scenario, scenario_from_dict

SHIPPED = [
    "paper",
    "fault-free",
    "front-persistent",
    "back-persistent",
    "simultaneous-equal",
    "simultaneous-unequal",
    "intermittent-pulses",
    "incipient",
    "oscillatory",
    "additive-bias",
    "kf-model-0.4",
    "kf-model-0.3",
    "kf-model-0.2",
    "experimental-gains",
]


def test_every_required_scenario_ships_and_loads():
    ids = list_scenarios()
    for sid in SHIPPED:
        assert sid in ids
        assert load_scenario(sid).id == sid


def test_paper_scenario_is_section_5():
    sc = load_scenario("paper")
    assert sc.duration == 100 and sc.dt == 1e-4 and sc.sample_period == 1e-4
    assert sc.initial_state == pytest.approx([math.radians(v) for v in (3, 5, -2, 0, 0, 0)])
    assert sc.actuator.mu == 0.2 and sc.sensors.noise == 3e-4
    ev = [(e.motor, e.start, e.end) for e in sc.fault_events()]
    assert ev == [("front", 30, 60), ("back", 30, math.inf)]
    assert all(f.gamma == 0.7 for f in sc.faults)


def test_kf_scenarios_keep_the_true_kf_and_change_the_model():
    for k in (0.4, 0.3, 0.2):
        sc = load_scenario(f"kf-model-{k}")
        assert sc.plant.K_f == 0.2 and sc.model.K_f == k and not sc.faults


def test_to_dict_round_trips():
    for sid in SHIPPED:
        sc = load_scenario(sid)
        assert scenario_from_dict(sc.to_dict(), source="x") == sc


def test_with_changes_revalidates():
    sc = load_scenario("paper").with_changes({"model.K_f": 0.3, "faults[1].gamma": 0.5})
    assert sc.model.K_f == 0.3 and sc.faults[1].gamma == 0.5
    with pytest.raises(ScenarioError, match=r"faults\[1\]\.gamma"):
        load_scenario("paper").with_changes({"faults[1].gamma": 1.5})


def _write(tmp_path, text, name="bad.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, key, fragment",
    [
        ("duraton = 10", "duraton", "did you mean 'duration'"),
        ("duration = -1", "duration", "> 0"),
        ("dt = 0", "dt", "> 0"),
        ("dt = 1e-4\nsample_period = 1.5e-4", "sample_period", "whole multiple of dt"),
        ("gains = 'fast'", "gains", "unknown gain set"),
        ("[model]\nK_f = 0", "model.K_f", "> 0"),
        ("[plant]\nK_f = nan", "plant.K_f", "finite"),
        ("[sensors]\nnoise = -1e-3", "sensors.noise", ">= 0"),
        ("[sensors]\nnoise = 'high'", "sensors.noise", "must be a number"),
        ("[[faults]]\nmotor = 'front'\ngamma = 1.5\nstart = 1", "faults[0].gamma", "<= 1.0"),
        ("[[faults]]\nmotor = 'front'\ngamma = 0\nstart = 1", "faults[0].gamma", "> 0"),
        ("[[faults]]\nmotor = 'left'\ngamma = 0.7", "faults[0].motor", "front, back"),
        (
            "duration = 10\n[[faults]]\nmotor = 'back'\ngamma = 0.7\nstart = 20",
            "faults[0].start",
            "after the end of the run",
        ),
        (
            "[[faults]]\nmotor = 'back'\ngamma = 0.7\nstart = 20\nend = 10",
            "faults[0].end",
            "after start",
        ),
        (
            "[[faults]]\nmotor='front'\nkind='intermittent'\ngamma=0.7\nintervals=[[5,4]]",
            "faults[0].intervals[0]",
            "end after it starts",
        ),
        (
            "[[faults]]\nmotor='front'\ngamma=0.7\nstart=10\n"
            "[[faults]]\nmotor='front'\ngamma=0.8\nstart=20",
            "faults[1]",
            "overlaps",
        ),
        ("initial_state_deg = [30, 0, 0, 0, 0, 0]", "initial_state_deg", "25 deg"),
        ("[differentiator]\norder = 7", "differentiator.order", "<= 5"),
    ],
)
def test_bad_values_name_the_file_and_key(tmp_path, text, key, fragment):
    p = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    msg = str(info.value)
    assert msg.startswith(str(p)) and f": {key}:" in msg and fragment in msg


def test_toml_syntax_error_names_the_file(tmp_path):
    p = _write(tmp_path, "duration = = 3")
    with pytest.raises(ScenarioError, match="TOML syntax error") as info:
        load_scenario(p)
    assert str(p) in str(info.value)


def test_unknown_id_lists_the_available_ones():
    with pytest.raises(ScenarioError, match="did you mean 'paper'.*available: .*fault-free"):
        load_scenario("papr")
