import numpy as np
import pytest

from fdi_bench.sim.faults import fault_profiles, make_fault

T = np.arange(0, 100, 0.01)
MOTORS = ("front", "back")  # the helicopter's channels, in its order


def at(t):
    return int(round(t / 0.01))


def test_persistent_fault_is_a_step_at_its_start():
    g, b, a = fault_profiles([make_fault("back", "persistent", gamma=0.7, start=30)], T, MOTORS)
    assert g[1, at(29.99)] == 1.0 and g[1, at(30)] == 0.7 and g[1, -1] == 0.7
    assert np.all(g[0] == 1.0) and np.all(b == 0)
    assert not a[1, at(29.99)] and a[1, at(30)]


def test_intermittent_fault_is_on_only_inside_its_intervals():
    f = make_fault("front", "intermittent", gamma=0.6, intervals=((10, 20), (50, 55)))
    g, _, a = fault_profiles([f], T, MOTORS)
    assert g[0, at(15)] == 0.6 and g[0, at(25)] == 1.0 and g[0, at(52)] == 0.6
    assert g[0, at(55)] == 1.0
    assert a[0].sum() == at(10) + at(5)


def test_incipient_fault_ramps_linearly_to_its_gamma():
    g, _, _ = fault_profiles(
        [make_fault("back", "incipient", gamma=0.7, start=30, ramp=30)], T, MOTORS
    )
    assert g[1, at(45)] == pytest.approx(0.85)
    assert g[1, at(60)] == pytest.approx(0.7) and g[1, at(90)] == pytest.approx(0.7)


def test_oscillatory_fault_swings_between_one_and_gamma():
    f = make_fault("front", "oscillatory", gamma=0.7, start=30, end=70, frequency=0.1)
    g, _, _ = fault_profiles([f], T, MOTORS)
    assert g[0, at(30)] == pytest.approx(1.0)
    assert g[0, at(35)] == pytest.approx(0.7)  # half a period later
    assert g[0, at(32.5)] == pytest.approx(0.85)
    assert g[0, at(80)] == 1.0


def test_bias_fault_adds_volts_and_leaves_gamma():
    g, b, _ = fault_profiles([make_fault("front", "bias", bias=1.5, start=30, end=60)], T, MOTORS)
    assert np.all(g == 1.0)
    assert b[0, at(40)] == 1.5 and b[0, at(60)] == 0.0


def test_unknown_motor_or_kind_is_rejected():
    with pytest.raises(ValueError, match="front, back"):
        make_fault("middle")
    with pytest.raises(ValueError, match="persistent"):
        make_fault("front", kind="sudden")
