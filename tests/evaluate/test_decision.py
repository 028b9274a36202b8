import numpy as np
import pytest

from fdi_bench.evaluate.decision import Decision, alarms, calibrate, motor_alarms


def test_max_rule_is_margin_times_the_largest_calibration_score():
    d = Decision(rule="max", margin=1.5)
    assert calibrate([np.array([0.1, -0.4]), np.array([0.3])], d) == pytest.approx(0.6)


def test_quantile_rule_uses_the_pooled_quantile():
    d = Decision(rule="quantile", quantile=0.9, margin=1.0)
    v = np.arange(1, 101, dtype=float)
    assert calibrate([v[:50], v[50:]], d) == pytest.approx(np.quantile(v, 0.9))


def test_alarm_is_abs_score_over_threshold_by_default():
    s = np.array([0.0, 2.0, -2.0, 0.5, 3.0])
    assert alarms(s, 1.0, 0.1, Decision()).tolist() == [False, True, True, False, True]


def test_confirmation_delays_and_hold_extends_the_alarm():
    s = np.array([0, 2, 2, 2, 0, 0, 0, 0, 2, 0], dtype=float)
    d = Decision(confirm=0.2, hold=0.2)  # 2 samples each at dt = 0.1
    got = alarms(s, 1.0, 0.1, d).tolist()
    assert got == [False, False, True, True, True, True, False, False, False, False]


def _rule(score, threshold, confirm_n, hold_n):
    """The rule written out plainly: rise after confirm_n exceedances in a row, fall
    hold_n samples after the last."""
    out, run, since, on = [], 0, hold_n + 1, False
    for x in score:
        run = run + 1 if abs(x) > threshold else 0
        if run >= confirm_n:
            on, since = True, 0
        elif on:
            since += 1
            on = since <= hold_n
        out.append(on)
    return out


@pytest.mark.parametrize("confirm, hold", [(0.0, 0.0), (0.01, 0.0), (0.0, 0.03), (0.05, 0.02)])
def test_alarms_follow_the_rule_on_noise_and_strided_columns(confirm, hold):
    rng = np.random.default_rng(4)
    scores = rng.normal(0, 1, (5000, 2))
    d = Decision(confirm=confirm, hold=hold)
    dt = 0.01
    got = alarms(scores[:, 1], 1.2, dt, d)  # a column read in place
    want = _rule(scores[:, 1], 1.2, max(1, round(confirm / dt)), round(hold / dt))
    assert got.tolist() == want


@pytest.mark.parametrize("columns", [2, 3])
@pytest.mark.parametrize("confirm, hold", [(0.0, 0.0), (0.01, 0.0), (0.0, 0.03), (0.05, 0.02)])
def test_the_alarms_of_all_motors_in_one_pass_are_each_columns_rule(confirm, hold, columns):
    rng = np.random.default_rng(7)
    scores = rng.normal(0, 1, (4000, columns))
    thr = (1.1, 0.6, 2.0)[:columns]
    d = Decision(confirm=confirm, hold=hold)
    got = motor_alarms(scores, thr, 0.01, d)
    assert got.shape == scores.shape and got.dtype == np.bool_
    for j in range(columns):
        want = _rule(scores[:, j], thr[j], max(1, round(confirm / 0.01)), round(hold / 0.01))
        assert got[:, j].tolist() == want, j
        assert np.array_equal(got[:, j], alarms(scores[:, j], thr[j], 0.01, d))


@pytest.mark.parametrize(
    "kw, fragment",
    [
        ({"rule": "mean"}, "rule"),
        ({"margin": 0}, "margin"),
        ({"quantile": 1.0}, "quantile"),
        ({"confirm": -1}, "confirm"),
    ],
)
def test_bad_decision_settings_are_named(kw, fragment):
    with pytest.raises(ValueError, match=fragment):
        Decision(**kw)
