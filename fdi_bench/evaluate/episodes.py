"""Alarm episodes: the stretches in which an actuator channel's alarm is on, as
``fdi-bench detect`` prints and writes them.

An episode begins at its *onset*, the time of the first sample with the alarm on, and
ends at its *end*, the time of the first sample with it off again (NaN when the alarm is
still on at the record's last sample). The false alarms of the leaderboard are counted
by these onsets (:mod:`fdi_bench.score.scoring`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from fdi_bench.sim.plant import DEFAULT_PLANT, get_plant

__all__ = ["EPISODE_COLUMNS", "alarm_episodes", "episodes_path"]

EPISODE_COLUMNS = ("onset", "end", "motor")


def alarm_episodes(t, alarms, plant: str = DEFAULT_PLANT) -> pd.DataFrame:
    """One row per episode of any channel's alarm: ``onset`` and ``end`` in the record's
    time (seconds), ``motor`` (the channel's name in the plant's spec); ordered by onset,
    then channel. ``t`` is (n,), ``alarms`` (n, channels) bool, one column per actuator
    channel of ``plant`` (its kind)."""
    motors = get_plant(plant).spec.motors
    t = np.asarray(t, dtype=np.float64)
    a = np.asarray(alarms, dtype=np.bool_)
    if a.ndim != 2 or a.shape != (t.shape[0], len(motors)):
        raise ValueError(f"alarms must have shape ({t.shape[0]}, {len(motors)}), got {a.shape}")
    rows = []
    for m, motor in enumerate(motors):
        edges = np.diff(np.concatenate([[0], a[:, m].astype(np.int8), [0]]))
        for k0, k1 in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
            rows.append((float(t[k0]), float(t[k1]) if k1 < len(t) else np.nan, m, motor))
    rows.sort(key=lambda r: (r[0], r[2]))
    return pd.DataFrame(
        {
            "onset": np.array([r[0] for r in rows], dtype=np.float64),
            "end": np.array([r[1] for r in rows], dtype=np.float64),
            "motor": pd.Series([r[3] for r in rows], dtype=object),
        }
    )


_SUFFIXES = (".csv.gz", ".csv.bz2", ".csv.xz", ".csv")


def episodes_path(out: str) -> str:
    """Where ``fdi-bench detect --out FILE`` writes the alarm episodes: FILE with
    ``-alarms`` before its suffix (``r.csv``: ``r-alarms.csv``; ``r.csv.gz``:
    ``r-alarms.csv.gz``; another name gets ``-alarms.csv`` appended)."""
    low = out.lower()
    for suffix in _SUFFIXES:
        if low.endswith(suffix):
            return f"{out[: -len(suffix)]}-alarms{out[-len(suffix) :]}"
    return f"{out}-alarms.csv"
