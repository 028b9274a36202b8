"""A threshold on |score| set for a target false-alarm rate per hour."""

from __future__ import annotations

import numpy as np
from numba import njit

from fdi_bench.evaluate.evaluator import Evaluator


class FalseAlarmRate(Evaluator):
    """Threshold on |r| per channel for ``per_hour`` false alarms on fault-free data.

    With an optional confirmation window of m = confirm / dt samples, w_t =
    min(|r_{t-m+1}|, ..., |r_t|) (|r| has exceeded theta for m samples exactly when
    w_t > theta); with a hold of l = hold / dt samples, the statistic is g_t =
    max(w_{t-l}, ..., w_t) (the alarm stays on l samples after w last exceeded theta);
    the alarm is on while g > theta. This is the suites' ``[decision]`` rule with its
    level set for a rate, which is how the harness sets that rule to a suite's
    false-alarm budget. theta is the level at which the calibration records give
    ``per_hour`` alarm onsets per hour: read off the data when it is long enough, else
    from a generalized Pareto tail fitted to its largest excursions
    (:func:`~fdi_bench.evaluate.calibration.rate_level`; ``calibration_["method"]``).

    Parameters
    ----------
    per_hour : float
        Target false alarms per hour (> 0).
    confirm : float
        Seconds above the threshold before the alarm rises.
    hold : float
        Seconds the alarm stays on after |r| was last above the threshold (confirmed).
    """

    name = "far"

    def __init__(self, *, per_hour=1.0, confirm=0.0, hold=0.0):
        self.per_hour = per_hour
        self.confirm = confirm
        self.hold = hold

    def _windows(self, dt: float) -> tuple[int, int]:
        """(m, l + 1): the confirmation and hold windows in samples."""
        out = []
        for name, least in (("confirm", 1), ("hold", 0)):
            w = max(least, int(round(self._check_number(name) / dt)))
            if w > 10_000_000:
                raise ValueError(f"{self.display_name}: {name} is over 10^7 samples")
            out.append(w)
        return out[0], out[1] + 1

    def _calibrate(self, records, dt):
        m, h = self._windows(dt)
        k = records.width
        inf = np.full(k, np.inf)
        run = far_run if k == 2 else far_run_any
        return self._levels_for_rate(
            records, dt, lambda: _fresh(k, m, h), lambda r, st: run(r, *st, inf)[1]
        )

    def _reset(self):
        self._state, self._ring, self._held = _fresh(self.channels, *self._windows(self.dt_))
        self._out = np.zeros(self.channels, dtype=np.bool_)

    def _update(self, row):
        step = far_step if self.channels == 2 else far_step_any
        step(self._state, self._ring, self._held, row, self.thresholds_, self._out)
        return self._out.copy()

    def last_statistic(self):
        return self._state[1].copy()

    def _run(self, scores):
        run = far_run if self.channels == 2 else far_run_any
        return run(scores, self._state, self._ring, self._held, self.thresholds_)


def _fresh(k: int, m: int, h: int = 1):
    # per channel (k): [t, head, tail, head, tail] (int: the time and the two deques' ends)
    # and g; each ring (values, times) is a monotone deque: of the confirmation window's
    # |r| (increasing from head to tail: its head is the window's minimum w) and of the
    # hold window's w (decreasing: its head is their maximum).
    pos = np.zeros((k, 5), dtype=np.int64)
    return (pos, np.zeros(k)), np.zeros((k, 2, m + 1)), np.zeros((k, 2, h + 1))


@njit(cache=True, inline="always")
def _window(ring, i, x, t, head, tail, size, lowest):
    """Push ``x`` (time ``t``) into channel ``i``'s monotone deque over the last ``size``
    samples, keeping its minimum (``lowest``) or maximum at the head: (head, tail)."""
    cap = ring.shape[2]
    while tail != head:
        back = tail - 1 if tail > 0 else cap - 1
        if (ring[i, 0, back] < x) if lowest else (ring[i, 0, back] > x):
            break
        tail = back
    ring[i, 0, tail] = x
    ring[i, 1, tail] = t
    tail = tail + 1 if tail + 1 < cap else 0
    while ring[i, 1, head] <= t - size:
        head = head + 1 if head + 1 < cap else 0
    return head, tail


# Two channels (the helicopter's) have kernels of their own: the loop over any number
# (the *_any kernels, bit for bit the same) is about 1.15 times slower per sample at two
# (2e6 samples, best of 5, side by side on the reference machine).
@njit(cache=True, inline="always")
def far_step(state, ring, held, row, theta, out):
    """One sample of two channels (a constant 2: unrolled); :func:`far_step_any` for others."""
    pos, g = state
    m = ring.shape[2] - 1
    h = held.shape[2] - 1
    for i in range(2):
        x = abs(row[i])
        if m == 1 and h == 1:  # no confirmation, no hold: g = |r|
            g[i] = x
            out[i] = x > theta[i]
            continue
        t = pos[i, 0]
        w = x
        if m > 1:
            pos[i, 1], pos[i, 2] = _window(ring, i, x, t, pos[i, 1], pos[i, 2], m, True)
            w = ring[i, 0, pos[i, 1]] if t >= m - 1 else 0.0  # a full window first
        if h > 1:
            pos[i, 3], pos[i, 4] = _window(held, i, w, t, pos[i, 3], pos[i, 4], h, False)
            w = held[i, 0, pos[i, 3]]
        g[i] = w
        pos[i, 0] = t + 1
        out[i] = w > theta[i]


@njit(cache=True, error_model="numpy")
def far_run(scores, state, ring, held, theta):
    n = scores.shape[0]
    alarms = np.zeros((n, 2), dtype=np.bool_)
    stat = np.empty((n, 2))
    out = np.zeros(2, dtype=np.bool_)
    for t in range(n):
        far_step(state, ring, held, scores[t], theta, out)
        for i in range(2):
            alarms[t, i] = out[i]
            stat[t, i] = state[1][i]
    return alarms, stat


@njit(cache=True, inline="always")
def far_step_any(state, ring, held, row, theta, out):
    """:func:`far_step` for any number of channels (of ``theta``)."""
    pos, g = state
    m = ring.shape[2] - 1
    h = held.shape[2] - 1
    for i in range(theta.shape[0]):
        x = abs(row[i])
        if m == 1 and h == 1:  # no confirmation, no hold: g = |r|
            g[i] = x
            out[i] = x > theta[i]
            continue
        t = pos[i, 0]
        w = x
        if m > 1:
            pos[i, 1], pos[i, 2] = _window(ring, i, x, t, pos[i, 1], pos[i, 2], m, True)
            w = ring[i, 0, pos[i, 1]] if t >= m - 1 else 0.0  # a full window first
        if h > 1:
            pos[i, 3], pos[i, 4] = _window(held, i, w, t, pos[i, 3], pos[i, 4], h, False)
            w = held[i, 0, pos[i, 3]]
        g[i] = w
        pos[i, 0] = t + 1
        out[i] = w > theta[i]


@njit(cache=True, error_model="numpy")
def far_run_any(scores, state, ring, held, theta):
    """:func:`far_run` for any number of channels (the columns of ``scores``)."""
    n, k = scores.shape
    alarms = np.zeros((n, k), dtype=np.bool_)
    stat = np.empty((n, k))
    out = np.zeros(k, dtype=np.bool_)
    for t in range(n):
        far_step_any(state, ring, held, scores[t], theta, out)
        for i in range(k):
            alarms[t, i] = out[i]
            stat[t, i] = state[1][i]
    return alarms, stat
