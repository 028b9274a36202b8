"""Two-sided Page CUSUM per channel on the normalized residual."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fdi_bench.evaluate.evaluator import Evaluator

BISECTIONS = 40  # halvings of the log-level interval for a restarted CUSUM's level
SPAN = 1e6  # the bisection starts from the unrestarted level / SPAN


class Cusum(Evaluator):
    """Page's CUSUM (Basseville & Nikiforov, *Detection of Abrupt Changes*, 1993, §2.2).

    With z = (r - m) / s, m and s the fault-free mean and deviation of the score,

        S+ <- min(max(0, S+ + z - k), c h),   S- <- min(max(0, S- - z - k), c h),
        g = max(S+, S-),

    a signal is g > h. k is the drift (half the mean shift, in deviations, that it is
    tuned for); c = ``cap`` bounds the statistic at c times the level, so that after a
    fault ends g falls back to 0 in about c h / k samples (without a cap it falls from
    wherever the fault drove it, which may take longer than the run). Two ways to end an
    alarm:

    - ``restart=False`` (default): the alarm rises at a signal and falls when g returns
      to 0 (a latched alarm that clears; its clear level is 0);
    - ``restart=True``: Page's restart, S+ and S- set to 0 at each signal; the alarm is
      on from a signal until ``hold`` seconds after the last one (during a fault the
      statistic signals again every few h / z samples, so a hold longer than that keeps
      the alarms of two simultaneous faults on together). The statistic then depends on
      the level, so the harness does not sweep it for the trade-off curve.

    h is calibrated so that the fault-free records give ``per_hour`` false alarms per
    channel (:func:`~fdi_bench.evaluate.calibration.rate_level`, clearing at 0), unless it
    is given. The cap acts above the level only and is left out of that calibration; with
    restarts the level is found by bisection, each candidate run over the records (twice:
    the unbiased level lies between two excursions), and when the records hold less than
    one allowed alarm it is the unrestarted statistic's (which a restarted one never
    exceeds sooner).

    Parameters
    ----------
    k : float
        Drift, in deviations of the fault-free score (>= 0).
    per_hour : float
        Target false alarms per hour and channel for the calibration of h.
    h : float, optional
        Decision threshold in deviations; default calibrated.
    cap : float, optional
        c: the statistic is held at or below c h (c >= 1); None for no cap.
    restart : bool
        Page's restart after each signal, the alarm held ``hold`` seconds.
    hold : float
        Seconds the alarm stays on after a signal (with ``restart``).
    """

    name = "cusum"
    clear = 0.0

    def __init__(self, *, k=0.5, per_hour=1.0, h=None, cap=2.0, restart=False, hold=0.5):
        self.k = k
        self.per_hour = per_hour
        self.h = h
        self.cap = cap
        self.restart = restart
        self.hold = hold

    @property
    def level_free(self) -> bool:
        """Whether the statistic is the same at every level (it is not with restarts)."""
        return not self.restart

    def _settings(self, dt: float) -> tuple[float, float, bool, int]:
        """(k, cap factor, restart, hold in samples), checked."""
        k = self._check_number("k")
        cap = math.inf if self.cap is None else float(self._check_number("cap"))
        if cap < 1.0:
            raise ValueError(f"{self.display_name}: cap must be None or a number >= 1")
        if not isinstance(self.restart, bool):
            raise ValueError(f"{self.display_name}: restart must be true or false")
        hold = self._check_number("hold")
        hold_n = int(round(hold / dt))
        if hold_n > 10**9:
            raise ValueError(f"{self.display_name}: hold is over 10^9 samples")
        return float(k), cap, self.restart, hold_n

    def _calibrate(self, records, dt):
        k, _, restart, hold_n = self._settings(dt)
        self.mean_, self.std_ = m, s = records.mean_std()
        width = records.width
        inf = np.full(width, math.inf)
        run = cusum_run if width == 2 else cusum_run_any
        # The unrestarted, uncapped statistic: the level for a latched alarm clearing at 0.
        levels = self._levels_for_rate(
            records,
            dt,
            lambda: _fresh(width),
            lambda r, st: run(r, st, m, s, k, inf, inf, False, 0)[1],
        )
        if not restart or self.calibration_.get("method") == "given":
            return levels
        return [self._restarted_level(records, dt, i, levels[i], hold_n) for i in range(width)]

    def _restarted_level(self, records, dt: float, channel: int, start: float, hold_n: int):
        """Channel ``channel``'s level for ``per_hour`` alarm onsets with restarts, unbiased as
        :class:`~fdi_bench.evaluate.calibration.LevelFinder`'s (between the j-th and
        (j + 1)-th largest excursion for j <= a < j + 1 allowed alarms), each found by
        bisection (log scale); ``start`` (the unrestarted level) where the records hold
        less than one allowed alarm."""
        a = float(self.per_hour) * records.n * dt / 3600.0
        if a < 1.0:
            self.calibration_[f"method_{channel}"] = "unrestarted"
            return start

        def onsets(level: float) -> int:
            n = 0
            for i in range(len(records)):
                state = _fresh(records.width)
                for piece in records.pieces(i):
                    n += _onsets_restarted(piece, state, self.mean_, self.std_, float(self.k),
                                           level, channel, hold_n)  # fmt: skip
            return n

        def lowest(allowed: int) -> float:
            """The lowest level found from which on at most ``allowed`` onsets occur."""
            # Invariant: onsets at exp(hi) within the allowed ones, at exp(lo) not.
            hi = math.log(start) if start > 0 else 0.0
            for _ in range(200):
                if onsets(math.exp(hi)) <= allowed:
                    break
                hi += math.log(2.0)  # the restarted alarm rises more often: go higher
            lo = hi - math.log(SPAN)
            if onsets(math.exp(lo)) <= allowed:
                return math.exp(lo)  # even far below: the statistic hardly moves
            for _ in range(BISECTIONS):
                mid = 0.5 * (lo + hi)
                if onsets(math.exp(mid)) > allowed:
                    lo = mid
                else:
                    hi = mid
            return math.exp(hi)

        j = int(math.floor(a))
        top, below = lowest(j - 1), lowest(j)
        w = math.log(a / j) / math.log((j + 1) / j)
        level = top if w == 0.0 else top + w * (below - top)
        self.calibration_[f"method_{channel}"] = "bisection"
        self.calibration_[f"alarms_{channel}"] = onsets(level)
        if channel == 0:
            self.calibration_["method"] = "bisection"
        return level

    def _reset(self):
        k, cap, restart, hold_n = self._settings(self.dt_)
        self._state = _fresh(self.channels)
        self._out = np.zeros(self.channels, dtype=np.bool_)
        caps = np.full(self.channels, math.inf) if math.isinf(cap) else self.thresholds_ * cap
        self._params = (k, caps, restart, hold_n)

    def _update(self, row):
        k, cap, restart, hold_n = self._params
        step = cusum_step if self.channels == 2 else cusum_step_any
        step(self._state, row, self.mean_, self.std_, k, self.thresholds_, cap, restart,
                   hold_n, self._out)  # fmt: skip
        return self._out.copy()

    def last_statistic(self):
        return self._state[:, 3].copy()

    def _run(self, scores):
        k, cap, restart, hold_n = self._params
        run = cusum_run if self.channels == 2 else cusum_run_any
        return run(
            scores, self._state, self.mean_, self.std_, k, self.thresholds_, cap, restart, hold_n
        )


def _fresh(k: int) -> np.ndarray:
    return np.zeros((k, 5))  # per channel: S+, S-, on, g, samples since the last signal


@njit(cache=True, inline="always")
def _page(x, mean, std, k, sp, sm, on, since, level, cap, restart, hold_n):
    """One sample of one channel: the new S+, S-, alarm, g and samples since a signal."""
    z = (x - mean) / std
    sp = min(max(0.0, sp + z - k), cap)
    sm = min(max(0.0, sm - z - k), cap)
    g = max(sp, sm)
    if restart:
        if g > level:  # a signal: Page's restart
            sp = 0.0
            sm = 0.0
            on = True
            since = 0.0
        elif on:
            since += 1.0
            if since > hold_n:
                on = False
    elif on:
        if g <= 0.0:
            on = False
    elif g > level:
        on = True
    return sp, sm, on, g, since


# Two channels (the helicopter's) have kernels of their own: the loop over any number
# (the *_any kernels, bit for bit the same) is about 1.3 times slower per sample at two
# (2e6 samples, best of 5, side by side on the reference machine).
@njit(cache=True, inline="always")
def cusum_step(state, row, mean, std, k, h, cap, restart, hold_n, out):
    """One sample of two channels (a constant 2); :func:`cusum_step_any` for others."""
    for i in range(2):
        sp, sm, on, g, since = _page(
            row[i], mean[i], std[i], k, state[i, 0], state[i, 1], state[i, 2] != 0.0,
            state[i, 4], h[i], cap[i], restart, hold_n,
        )  # fmt: skip
        state[i, 0], state[i, 1], state[i, 2], state[i, 3] = sp, sm, 1.0 if on else 0.0, g
        state[i, 4] = since
        out[i] = on


@njit(cache=True, error_model="numpy")
def cusum_run(scores, state, mean, std, k, h, cap, restart, hold_n):
    """:func:`cusum_step` over a record of two channels, the state in scalars (registers,
    not the state array): the same operations in the same order, the loop about 2.5 times
    faster (:func:`cusum_run_any` for other numbers of channels)."""
    n = scores.shape[0]
    alarms = np.zeros((n, 2), dtype=np.bool_)
    stat = np.empty((n, 2))
    p0, q0, on0, g0, w0 = state[0, 0], state[0, 1], state[0, 2] != 0.0, state[0, 3], state[0, 4]
    p1, q1, on1, g1, w1 = state[1, 0], state[1, 1], state[1, 2] != 0.0, state[1, 3], state[1, 4]
    m0, m1, s0, s1, h0, h1 = mean[0], mean[1], std[0], std[1], h[0], h[1]
    c0, c1 = cap[0], cap[1]
    for t in range(n):
        p0, q0, on0, g0, w0 = _page(scores[t, 0], m0, s0, k, p0, q0, on0, w0, h0, c0, restart,
                                    hold_n)  # fmt: skip
        p1, q1, on1, g1, w1 = _page(scores[t, 1], m1, s1, k, p1, q1, on1, w1, h1, c1, restart,
                                    hold_n)  # fmt: skip
        alarms[t, 0] = on0
        alarms[t, 1] = on1
        stat[t, 0] = g0
        stat[t, 1] = g1
    state[0, 0], state[0, 1], state[0, 2], state[0, 3] = p0, q0, 1.0 if on0 else 0.0, g0
    state[1, 0], state[1, 1], state[1, 2], state[1, 3] = p1, q1, 1.0 if on1 else 0.0, g1
    state[0, 4], state[1, 4] = w0, w1
    return alarms, stat


@njit(cache=True, inline="always")
def cusum_step_any(state, row, mean, std, k, h, cap, restart, hold_n, out):
    """:func:`cusum_step` for any number of channels (of ``h``)."""
    for i in range(h.shape[0]):
        sp, sm, on, g, since = _page(
            row[i], mean[i], std[i], k, state[i, 0], state[i, 1], state[i, 2] != 0.0,
            state[i, 4], h[i], cap[i], restart, hold_n,
        )  # fmt: skip
        state[i, 0], state[i, 1], state[i, 2], state[i, 3] = sp, sm, 1.0 if on else 0.0, g
        state[i, 4] = since
        out[i] = on


@njit(cache=True, error_model="numpy")
def cusum_run_any(scores, state, mean, std, k, h, cap, restart, hold_n):
    """:func:`cusum_run` for any number of channels (the columns of ``scores``): a loop
    over them at each sample, the state in its array (the same operations, in order)."""
    n, m = scores.shape
    alarms = np.zeros((n, m), dtype=np.bool_)
    stat = np.empty((n, m))
    out = np.zeros(m, dtype=np.bool_)
    for t in range(n):
        cusum_step_any(state, scores[t], mean, std, k, h, cap, restart, hold_n, out)
        for i in range(m):
            alarms[t, i] = out[i]
            stat[t, i] = state[i, 3]
    return alarms, stat


@njit(cache=True, error_model="numpy")
def _onsets_restarted(scores, state, mean, std, k, level, channel, hold_n):
    """Alarm onsets of one channel's restarted, held CUSUM at ``level`` over a piece
    (``state`` carried over, the channel's row of :func:`_fresh`): the calibration's count."""
    sp, sm, on, since = (
        state[channel, 0],
        state[channel, 1],
        state[channel, 2] != 0.0,
        state[channel, 4],
    )
    m, s = mean[channel], std[channel]
    n_on = 0
    for t in range(scores.shape[0]):
        was = on
        sp, sm, on, _, since = _page(scores[t, channel], m, s, k, sp, sm, on, since, level,
                                     np.inf, True, hold_n)  # fmt: skip
        if on and not was:
            n_on += 1
    state[channel, 0], state[channel, 1], state[channel, 2], state[channel, 4] = (
        sp, sm, 1.0 if on else 0.0, since,
    )  # fmt: skip
    return n_on
