"""Alarm episodes as ``fdi-bench detect`` prints and writes them: one per rise of a
motor's alarm, from its first sample on to its first sample off (NaN while still on),
ordered by onset; and the file they go to beside ``--out``."""

import numpy as np
import pytest

from fdi_bench.evaluate.episodes import alarm_episodes, episodes_path


def test_each_rise_is_an_episode_ending_at_the_first_sample_off_or_open_at_the_end():
    t = 10.0 + 0.1 * np.arange(10)
    a = np.zeros((10, 2), dtype=bool)
    a[2:4, 1] = True  # back: 10.2 to 10.4
    a[2, 0] = True  # front: 10.2 to 10.3
    a[8:, 0] = True  # front: from 10.8, still on
    ep = alarm_episodes(t, a)
    assert list(ep.columns) == ["onset", "end", "motor"]
    assert ep.motor.tolist() == ["front", "back", "front"]  # by onset, then motor
    assert np.allclose(ep.onset, [10.2, 10.2, 10.8])
    assert np.allclose(ep.end[:2], [10.3, 10.4]) and np.isnan(ep.end[2])
    none = alarm_episodes(t, np.zeros((10, 2), dtype=bool))
    assert none.empty and list(none.columns) == ["onset", "end", "motor"]
    with pytest.raises(ValueError, match="shape"):
        alarm_episodes(t, a[:5])


@pytest.mark.parametrize(
    "out,want",
    [("r.csv", "r-alarms.csv"), ("d/r.csv.gz", "d/r-alarms.csv.gz"), ("r", "r-alarms.csv")],
)
def test_the_episodes_file_is_named_after_out(out, want):
    assert episodes_path(out) == want
