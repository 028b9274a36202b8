"""Window-limited GLR test for a change in mean of unknown size, per channel."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fdi_bench.evaluate.evaluator import Evaluator


class Glr(Evaluator):
    """Generalized likelihood ratio for a mean change of unknown size and sign.

    On z = (r - m) / s (fault-free mean and deviation), with S_t = z_1 + ... + z_t, the
    log-likelihood ratio maximized over the change size is, for a change L samples ago,
    (S_t - S_{t-L})^2 / (2 L); the window-limited statistic (Lai 1995; Basseville &
    Nikiforov 1993, §2.4) maximizes it over 1 <= L <= W:

        g_t = max_{1 <= L <= W} (S_t - S_{t-L})^2 / (2 L).

    The alarm is on while g > h; h is calibrated so that the fault-free records give
    ``per_hour`` false alarms (:func:`~fdi_bench.evaluate.calibration.rate_level`), unless
    given. A ring of the last W partial sums keeps the cost O(W) per sample.

    Parameters
    ----------
    window : int
        W, in samples.
    per_hour : float
        Target false alarms per hour for the calibration of h.
    h : float, optional
        Threshold on g; default calibrated.
    """

    name = "glr"

    def __init__(self, *, window=100, per_hour=1.0, h=None):
        self.window = window
        self.per_hour = per_hour
        self.h = h

    def _w(self) -> int:
        w = self.window
        if isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= 100_000:
            raise ValueError(f"{self.display_name}: window must be an integer from 1 to 100000")
        return w

    def _calibrate(self, records, dt):
        w = self._w()
        self.mean_, self.std_ = m, s = records.mean_std()
        k = records.width
        inf = np.full(k, math.inf)
        run = glr_run if k == 2 else glr_run_any
        return self._levels_for_rate(
            records, dt, lambda: _fresh(k, w), lambda r, st: run(r, *st, m, s, inf)[1]
        )

    def _reset(self):
        self._state, self._ring = _fresh(self.channels, self._w())
        self._out = np.zeros(self.channels, dtype=np.bool_)

    def _update(self, row):
        step = glr_step if self.channels == 2 else glr_step_any
        step(self._state, self._ring, row, self.mean_, self.std_, self.thresholds_, self._out)
        return self._out.copy()

    def last_statistic(self):
        return self._state[:, 2].copy()

    def _run(self, scores):
        run = glr_run if self.channels == 2 else glr_run_any
        return run(scores, self._state, self._ring, self.mean_, self.std_, self.thresholds_)


def _fresh(k: int, w: int):
    # per channel (k): [S_t, samples seen, g, on]; the ring's row i holds channel i's
    # S_{t-1}, ..., S_{t-W}; its last row holds 1 / (2 L) for L = 1..W
    ring = np.zeros((k + 1, w))
    ring[k] = 1.0 / (2.0 * np.arange(1, w + 1))
    return np.zeros((k, 4)), ring


# Two channels (the helicopter's) have kernels of their own: the loop over any number
# (the *_any kernels, bit for bit the same) is about 1.1 times slower per sample at two
# (2e6 samples, best of 5, side by side on the reference machine).
@njit(cache=True, inline="always")
def glr_step(state, ring, row, mean, std, h, out):
    """One sample of two channels (a constant 2: unrolled); :func:`glr_step_any` for others."""
    w = ring.shape[1]
    inv = ring[2]
    for i in range(2):
        seen = int(state[i, 1])
        s_prev = state[i, 0]
        pos = seen % w
        ring[i, pos] = s_prev  # S_{t-1} enters the ring (S_0 = 0)
        s = s_prev + (row[i] - mean[i]) / std[i]
        state[i, 0] = s
        seen += 1
        state[i, 1] = seen
        n = min(w, seen)
        g = 0.0
        j = pos  # L = 1, 2, ... walks the ring backwards from pos (a wrap, no modulo)
        for L in range(n):
            d = s - ring[i, j]
            v = d * d * inv[L]
            g = v if v > g else g
            j = j - 1 if j > 0 else w - 1
        state[i, 2] = g
        state[i, 3] = 1.0 if g > h[i] else 0.0
        out[i] = g > h[i]


@njit(cache=True, error_model="numpy")
def glr_run(scores, state, ring, mean, std, h):
    n = scores.shape[0]
    alarms = np.zeros((n, 2), dtype=np.bool_)
    stat = np.empty((n, 2))
    out = np.zeros(2, dtype=np.bool_)
    for t in range(n):
        glr_step(state, ring, scores[t], mean, std, h, out)
        for i in range(2):
            alarms[t, i] = out[i]
            stat[t, i] = state[i, 2]
    return alarms, stat


@njit(cache=True, inline="always")
def glr_step_any(state, ring, row, mean, std, h, out):
    """:func:`glr_step` for any number of channels (of ``h``; the ring's last row 1 / (2 L))."""
    w = ring.shape[1]
    inv = ring[ring.shape[0] - 1]
    for i in range(h.shape[0]):
        seen = int(state[i, 1])
        s_prev = state[i, 0]
        pos = seen % w
        ring[i, pos] = s_prev  # S_{t-1} enters the ring (S_0 = 0)
        s = s_prev + (row[i] - mean[i]) / std[i]
        state[i, 0] = s
        seen += 1
        state[i, 1] = seen
        n = min(w, seen)
        g = 0.0
        j = pos  # L = 1, 2, ... walks the ring backwards from pos (a wrap, no modulo)
        for L in range(n):
            d = s - ring[i, j]
            v = d * d * inv[L]
            g = v if v > g else g
            j = j - 1 if j > 0 else w - 1
        state[i, 2] = g
        state[i, 3] = 1.0 if g > h[i] else 0.0
        out[i] = g > h[i]


@njit(cache=True, error_model="numpy")
def glr_run_any(scores, state, ring, mean, std, h):
    """:func:`glr_run` for any number of channels (the columns of ``scores``)."""
    n, k = scores.shape
    alarms = np.zeros((n, k), dtype=np.bool_)
    stat = np.empty((n, k))
    out = np.zeros(k, dtype=np.bool_)
    for t in range(n):
        glr_step_any(state, ring, scores[t], mean, std, h, out)
        for i in range(k):
            alarms[t, i] = out[i]
            stat[t, i] = state[i, 2]
    return alarms, stat
