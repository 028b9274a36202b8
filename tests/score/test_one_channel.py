"""Scoring a plant of one channel: its counts are those of its one channel, counted
directly (the kernels count two channels, the second of a one-channel plant never on)."""

import numpy as np

from fdi_bench.score.metrics import TRADEOFF_FACTORS
from fdi_bench.score.scoring import sample_metrics, tradeoff_curve
from fdi_bench.sim.signals import Channel, Signal, SignalSpec

SPEC = SignalSpec("one", (Signal("y", "m"),), (Signal("y_dot", "m/s"),),
                  (Channel("drive", "d", "V_d"),))  # fmt: skip
DT = 0.01


def _record(seed=3, n=4000):
    rng = np.random.default_rng(seed)
    g = np.abs(np.cumsum(rng.normal(size=n)) * 0.05) + rng.uniform(0, 0.3, n)
    truth = np.zeros((n, 1), dtype=bool)
    truth[2500:] = True
    return np.arange(n) * DT, g[:, None], truth


def _onsets(on, healthy):
    """Rises of ``on`` in healthy stretches, one on at a stretch's start included."""
    n, was, prev = 0, False, False
    for x, h in zip(on, healthy, strict=True):
        if not h:
            was = False
            continue
        if not was:
            prev = False
        n += bool(x and not prev)
        prev, was = x, True
    return n


def test_the_confusion_matrix_of_one_channel_counts_each_sample_in_its_cell():
    t, g, truth = _record()
    alarm = g > 0.8
    got = sample_metrics(t, alarm, truth, settling=1.0, transition=0.5, dt=DT, spec=SPEC)
    assert SPEC.classes == ("none", "drive")
    mask = (t >= 1.0) & ~((t >= 25.0) & (t < 25.5))  # settled, off the fault's onset
    f, a = truth[:, 0], alarm[:, 0]
    for name_f, want_f in (("none", False), ("drive", True)):
        for name_a, want_a in (("none", False), ("drive", True)):
            expected = int(np.sum(mask & (f == want_f) & (a == want_a)))
            assert got[f"conf_{name_f}_{name_a}"] == expected, (name_f, name_a)
    assert got["false_alarms"] == _onsets(a, mask & ~f)


def test_a_one_channel_curve_is_each_levels_direct_count():
    t, g, truth = _record()
    healthy = ~truth[:, 0] & (t >= 1.0)
    thr = 0.7
    out = tradeoff_curve(t, g, [thr], None, healthy, [], DT, spec=SPEC)
    expected = [_onsets(g[:, 0] / thr > f, healthy) for f in TRADEOFF_FACTORS]
    assert out["false_alarms_drive"] == expected and out["false_alarms"] == expected
    assert set(out) == {"healthy_hours", "false_alarms", "false_alarms_drive", "events_drive",
                        "detected_drive", "delay_sum_drive"}  # fmt: skip
    # Two thresholds for one channel: no curve.
    assert tradeoff_curve(t, g, [thr, thr], None, healthy, [], DT, spec=SPEC) is None
