"""Two-sided Page CUSUM per motor on the normalized residual."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fdi_bench.evaluate.evaluator import Evaluator


class Cusum(Evaluator):
    """Page's CUSUM (Basseville & Nikiforov, *Detection of Abrupt Changes*, 1993, §2.2).

    With z = (r - m) / s, m and s the fault-free mean and deviation of the score,

        S+ <- max(0, S+ + z - k),   S- <- max(0, S- - z - k),   g = max(S+, S-),

    the alarm rises when g > h and falls when g returns to 0 (so an intermittent fault
    has a clearing delay). k is the drift (half the mean shift, in deviations, that it is
    tuned for); h is calibrated so that the fault-free records give ``per_hour`` false
    alarms (:func:`~fdi_bench.evaluate.calibration.rate_level`, clearing at 0), unless it
    is given.

    Parameters
    ----------
    k : float
        Drift, in deviations of the fault-free score (>= 0).
    per_hour : float
        Target false alarms per hour for the calibration of h.
    h : float, optional
        Decision threshold in deviations; default calibrated.
    """

    name = "cusum"
    clear = 0.0

    def __init__(self, *, k=0.5, per_hour=1.0, h=None):
        self.k = k
        self.per_hour = per_hour
        self.h = h

    def _calibrate(self, records, dt):
        k = self._check_number("k")
        self.mean_, self.std_ = m, s = records.mean_std()
        inf = np.full(2, math.inf)
        return self._levels_for_rate(
            records, dt, _fresh, lambda r, st: cusum_run(r, st, m, s, k, inf)[1]
        )

    def _reset(self):
        self._state = _fresh()
        self._out = np.zeros(2, dtype=np.bool_)

    def _update(self, row):
        cusum_step(
            self._state, row, self.mean_, self.std_, float(self.k), self.thresholds_, self._out
        )
        return self._out.copy()

    def last_statistic(self):
        return self._state[:, 3].copy()

    def _run(self, scores):
        return cusum_run(
            scores, self._state, self.mean_, self.std_, float(self.k), self.thresholds_
        )


def _fresh() -> np.ndarray:
    return np.zeros((2, 4))  # per motor: S+, S-, on, g


@njit(cache=True, inline="always")
def _page(x, mean, std, k, sp, sm, on, level):
    """One sample of one motor: the new S+, S-, alarm and g."""
    z = (x - mean) / std
    sp = max(0.0, sp + z - k)
    sm = max(0.0, sm - z - k)
    g = max(sp, sm)
    if on:
        if g <= 0.0:
            on = False
    elif g > level:
        on = True
    return sp, sm, on, g


@njit(cache=True, inline="always")
def cusum_step(state, row, mean, std, k, h, out):
    for i in range(2):
        sp, sm, on, g = _page(
            row[i], mean[i], std[i], k, state[i, 0], state[i, 1], state[i, 2] != 0.0, h[i]
        )
        state[i, 0], state[i, 1], state[i, 2], state[i, 3] = sp, sm, 1.0 if on else 0.0, g
        out[i] = on


@njit(cache=True, error_model="numpy")
def cusum_run(scores, state, mean, std, k, h):
    """:func:`cusum_step` over a record, the state in scalars (registers, not the state
    array): the same operations in the same order, the loop about 2.5 times faster."""
    n = scores.shape[0]
    alarms = np.zeros((n, 2), dtype=np.bool_)
    stat = np.empty((n, 2))
    p0, q0, on0, g0 = state[0, 0], state[0, 1], state[0, 2] != 0.0, state[0, 3]
    p1, q1, on1, g1 = state[1, 0], state[1, 1], state[1, 2] != 0.0, state[1, 3]
    m0, m1, s0, s1, h0, h1 = mean[0], mean[1], std[0], std[1], h[0], h[1]
    for t in range(n):
        p0, q0, on0, g0 = _page(scores[t, 0], m0, s0, k, p0, q0, on0, h0)
        p1, q1, on1, g1 = _page(scores[t, 1], m1, s1, k, p1, q1, on1, h1)
        alarms[t, 0] = on0
        alarms[t, 1] = on1
        stat[t, 0] = g0
        stat[t, 1] = g1
    state[0, 0], state[0, 1], state[0, 2], state[0, 3] = p0, q0, 1.0 if on0 else 0.0, g0
    state[1, 0], state[1, 1], state[1, 2], state[1, 3] = p1, q1, 1.0 if on1 else 0.0, g1
    return alarms, stat
