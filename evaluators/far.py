"""A threshold on |score| set for a target false-alarm rate per hour."""

from __future__ import annotations

import numpy as np
from numba import njit

from fdi_bench.evaluate.evaluator import Evaluator


class FalseAlarmRate(Evaluator):
    """Threshold on |r| per motor for ``per_hour`` false alarms on fault-free data.

    With an optional confirmation window of m = confirm / dt samples, the statistic is
    g_t = min(|r_{t-m+1}|, ..., |r_t|) (|r| has exceeded theta for m samples exactly when
    g_t > theta); the alarm is on while g > theta. theta is the level at which the
    calibration records give ``per_hour`` alarm onsets per hour: read off the data when it
    is long enough, else from a Gumbel fit of its block maxima
    (:func:`~fdi_bench.evaluate.calibration.rate_level`; ``calibration_["method"]``).

    Parameters
    ----------
    per_hour : float
        Target false alarms per hour (> 0).
    confirm : float
        Seconds above the threshold before the alarm rises.
    """

    name = "far"

    def __init__(self, *, per_hour=1.0, confirm=0.0):
        self.per_hour = per_hour
        self.confirm = confirm

    def _m(self, dt: float) -> int:
        c = self._check_number("confirm")
        m = max(1, int(round(c / dt)))
        if m > 10_000_000:
            raise ValueError(f"{self.display_name}: confirm is over 10^7 samples")
        return m

    def _calibrate(self, records, dt):
        m = self._m(dt)
        inf = np.full(2, np.inf)
        return self._levels_for_rate(
            records, dt, lambda: _fresh(m), lambda r, st: far_run(r, *st, inf)[1]
        )

    def _reset(self):
        self._state, self._ring = _fresh(self._m(self.dt_))
        self._out = np.zeros(2, dtype=np.bool_)

    def _update(self, row):
        far_step(self._state, self._ring, row, self.thresholds_, self._out)
        return self._out.copy()

    def last_statistic(self):
        return self._state[1].copy()

    def _run(self, scores):
        return far_run(scores, self._state, self._ring, self.thresholds_)


def _fresh(m: int):
    # per motor: [t, head, tail] (int) and g; the ring (values, times) is a monotone deque
    # of the window's |r|, increasing from head to tail, so its head is the window minimum.
    return (np.zeros((2, 3), dtype=np.int64), np.zeros(2)), np.zeros((2, 2, m + 1))


@njit(cache=True, inline="always")
def far_step(state, ring, row, theta, out):
    pos, g = state
    cap = ring.shape[2]
    m = cap - 1
    for i in range(2):
        x = abs(row[i])
        if m == 1:  # no confirmation: g = |r|
            g[i] = x
            out[i] = x > theta[i]
            continue
        t, head, tail = pos[i, 0], pos[i, 1], pos[i, 2]
        while tail != head:
            back = tail - 1 if tail > 0 else cap - 1
            if ring[i, 0, back] < x:
                break
            tail = back
        ring[i, 0, tail] = x
        ring[i, 1, tail] = t
        tail = tail + 1 if tail + 1 < cap else 0
        while ring[i, 1, head] <= t - m:
            head = head + 1 if head + 1 < cap else 0
        g[i] = ring[i, 0, head] if t >= m - 1 else 0.0  # a full window first
        pos[i, 0] = t + 1
        pos[i, 1] = head
        pos[i, 2] = tail
        out[i] = g[i] > theta[i]


@njit(cache=True, error_model="numpy")
def far_run(scores, state, ring, theta):
    n = scores.shape[0]
    alarms = np.zeros((n, 2), dtype=np.bool_)
    stat = np.empty((n, 2))
    out = np.zeros(2, dtype=np.bool_)
    for t in range(n):
        far_step(state, ring, scores[t], theta, out)
        for i in range(2):
            alarms[t, i] = out[i]
            stat[t, i] = state[1][i]
    return alarms, stat
