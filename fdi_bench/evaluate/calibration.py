"""Thresholds for a target false-alarm rate, from fault-free records of a statistic.

An alarm rises when the statistic g exceeds the level and falls when g returns to the
``clear`` level (``None``: to the level itself). On fault-free data the false alarms per
hour at a level are the alarm onsets divided by the hours of data. With a = rate x hours
allowed alarms:

- **empirical** (a >= 1): read off the data, unbiased. Let c_j be the j-th largest
  excursion (the lowest level from which on at most j - 1 onsets occur). On fresh data of
  the same length, c_j gives j alarms on average (the expected number of new maxima above
  the j-th largest of N is j N / (N + 1)), so the level is c_j for a = j, and for
  j < a < j + 1 it lies between c_j and c_(j+1), a fraction log(a / j) / log((j + 1) / j)
  of the way (the count of a light tail falls geometrically with the level). The level
  that allows a alarms *on the calibration data itself*, c_(floor(a) + 1), would give
  floor(a) + 1 on fresh data: twice the target at a = 1.
- **gpd** (a < 1, the data too short for the rate): a generalized Pareto tail fitted to
  the :data:`TAIL_PEAKS` largest excursions over the next one (probability-weighted
  moments, Hosking & Wallis 1987), extrapolated to the rate; the rate the level gives
  under the fitted tail is reported with a bootstrap 95 % interval (``rate_lo``,
  ``rate_hi``: how far the extrapolation may be off).
- **max** (too few excursions for a tail): the largest value seen.

Records may be far longer than memory (hours at 10 kHz): :class:`CalibrationData` hands
them out in pieces, and :class:`LevelFinder` reads a statistic piece by piece keeping
only what the levels near the answer depend on: the rising steps (g[k-1], g[k]) above a
floor (or, for a clear level, the maxima of the excursions above it). The floor rises as
the data comes in, to where more than ``rate x hours + 100`` alarms would occur; the
answer and the onsets at it lie above the floor, so they are exact.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = [
    "CalibrationData",
    "LevelFinder",
    "RateLevel",
    "count_alarms",
    "rate_level",
    "rate_levels",
    "stream_levels",
    "poisson_interval",
    "mean_std",
]

TAIL_PEAKS = 40  # excursions a tail is fitted to (over the next one)
MIN_TAIL = 10  # fewer excursions than this above the floor: no tail fit
TAIL_RESAMPLES = 200  # bootstrap resamples of the tail fit's interval
MARGIN = 100  # alarms beyond the allowed ones below which the finder forgets the data
_CAPACITY = 1 << 16


class CalibrationData(Sequence):
    """Fault-free score records (each (n_i, k), one k: the channels) for calibrating an
    evaluator.

    ``records`` are arrays or read-only memory maps, used as given; ``piece`` is how many
    samples :meth:`pieces` hands out at a time (default: each record whole). Indexing
    gives a whole record as an array (for evaluators that need it at once; it then is
    in memory), :meth:`pieces` the same samples in order, piece by piece.
    """

    def __init__(self, records: Sequence[np.ndarray], piece: int | None = None):
        self.records = list(records)
        self.piece = piece
        self.lengths = [int(r.shape[0]) for r in self.records]
        self.n = sum(self.lengths)

    def __len__(self) -> int:
        return len(self.records)

    @property
    def width(self) -> int:
        """The number of channels k: the records' columns (those of the first record)."""
        return int(self.records[0].shape[1]) if self.records else 0

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        return np.ascontiguousarray(self.records[i], dtype=np.float64)

    def pieces(self, i: int) -> Iterator[np.ndarray]:
        """Record ``i`` in consecutive pieces of at most ``piece`` samples."""
        r, n = self.records[i], self.lengths[i]
        step = n if not self.piece else self.piece
        for a in range(0, n, max(step, 1)):
            yield np.ascontiguousarray(r[a : a + step], dtype=np.float64)

    @property
    def in_pieces(self) -> bool:
        return bool(self.piece) and any(n > self.piece for n in self.lengths)

    def mean_std(self) -> tuple[np.ndarray, np.ndarray]:
        """:func:`mean_std` over every sample, piece by piece when the records are long
        (computed once: evaluators calibrated on the same records share it)."""
        if getattr(self, "_mean_std", None) is None:
            self._mean_std = self._compute_mean_std()
        mean, std = self._mean_std
        return mean.copy(), std.copy()

    def _compute_mean_std(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.in_pieces:
            return mean_std(self.records)
        width = self.width
        n, mean, m2 = 0, np.zeros(width), np.zeros(width)
        for i in range(len(self)):
            for p in self.pieces(i):  # Chan et al.'s pairwise update of (n, mean, M2)
                k = p.shape[0]
                if k == 0:
                    continue
                total = np.zeros(width)
                _add_rows(p, total)  # compiled passes: numpy's axis-0 ones are strided
                pm = total / k
                pm2 = np.zeros(width)
                _add_square_deviations(p, pm, pm2)
                delta = pm - mean
                tot = n + k
                mean = mean + delta * (k / tot)
                m2 = m2 + pm2 + delta**2 * (n * k / tot)
                n = tot
        s = np.sqrt(m2 / n)
        return mean, np.where(s > 0, s, 1.0)


@njit(cache=True)
def count_alarms(g, level, clear):
    """Alarm onsets of ``g > level``, cleared when ``g <= clear`` (clear < 0: at level)."""
    c = 0
    on = False
    off = level if clear < 0.0 else clear
    for k in range(g.shape[0]):
        x = g[k]
        if on:
            if x <= off:
                on = False
        elif x > level:
            on = True
            c += 1
    return c


@dataclass(frozen=True)
class RateLevel:
    """A calibrated level: the method used, hours of data and alarms they hold at it
    (``exact`` False: at least that many). For a fitted tail, ``rate_lo`` and ``rate_hi``
    bound the rate the level gives under the fit (bootstrap 95 %)."""

    level: float
    method: str  # "empirical", "gpd" or "max" (too little data for either)
    hours: float
    alarms: int
    exact: bool = True
    rate_lo: float | None = None
    rate_hi: float | None = None

    @property
    def rate_per_hour(self) -> float:
        return self.alarms / self.hours if self.hours > 0 else float("nan")


@njit(cache=True)
def _rising(g, start, prev, floor, lo, hi, count):
    """Append the rising steps (g[k-1], g[k]) with g[k] > floor, from sample ``start``;
    stop early when the buffer is full. Returns (next sample, previous value, count)."""
    cap = lo.shape[0]
    for k in range(start, g.shape[0]):
        x = g[k]
        if x > prev and x > floor:
            if count == cap:
                return k, prev, count
            lo[count] = prev
            hi[count] = x
            count += 1
        prev = x
    return g.shape[0], prev, count


@njit(cache=True)
def _excursions(g, start, state, clear, floor, buf, count):
    """Append the maxima above ``floor`` of the excursions of g above ``clear`` that end,
    from sample ``start``; ``state`` = [inside one (0/1), its maximum so far]. Stops early
    when the buffer is full. Returns (next sample, count)."""
    cap = buf.shape[0]
    for k in range(start, g.shape[0]):
        x = g[k]
        if x > clear:
            if state[0] == 0.0:
                state[0] = 1.0
                state[1] = x
            elif x > state[1]:
                state[1] = x
        elif state[0] != 0.0:
            if state[1] > floor:
                if count == cap:
                    return k, count
                buf[count] = state[1]
                count += 1
            state[0] = 0.0
    return g.shape[0], count


def _pairs_levels(lo: np.ndarray, hi: np.ndarray, count: int) -> np.ndarray:
    """For j = 0 .. count - 1, the lowest level from which on #{k: lo_k <= c < hi_k} (the
    onsets of g > c) never exceeds j: the (j + 1)-th largest excursion; the smallest
    finite step value where it never does."""
    v = np.concatenate([lo, hi])
    d = np.concatenate([np.ones(lo.size, np.int64), -np.ones(hi.size, np.int64)])
    order = np.argsort(v, kind="stable")
    v, d = v[order], d[order]
    uniq, first = np.unique(v, return_index=True)
    onsets = np.cumsum(np.add.reduceat(d, first))  # on [uniq[i], uniq[i+1])
    finite = uniq[np.isfinite(uniq)]
    low = float(finite[0]) if finite.size else -math.inf
    # From index i on, at most suffix[i] onsets: non-increasing; the level for j is the
    # value where it first drops to j or below.
    suffix = np.maximum.accumulate(onsets[::-1])[::-1]
    at = np.searchsorted(-suffix, -np.arange(count), side="left")
    return np.array([low if i == 0 else float(uniq[i]) for i in at])


def _gpd_pwm(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scale and shape (xi) of a generalized Pareto law fitted to each row of exceedances
    ``y`` (rows, n) by probability-weighted moments (Hosking & Wallis 1987):
    a0 = E[Y], a1 = E[Y (1 - F(Y))], xi = 2 - a0 / (a0 - 2 a1), scale = 2 a0 a1 / (a0 - 2 a1)."""
    y = np.sort(y, axis=1)
    n = y.shape[1]
    a0 = y.mean(axis=1)
    a1 = (y * ((n - 1 - np.arange(n)) / (n - 1))).mean(axis=1)
    den = a0 - 2.0 * a1
    with np.errstate(divide="ignore", invalid="ignore"):
        return 2.0 * a0 * a1 / den, 2.0 - a0 / den


def _gpd_rate(base_rate, u, scale, xi, level):
    """The rate of excursions above ``level`` under the tail fitted over ``u``."""
    z = (level - u) / scale
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        gpd = np.where(np.abs(xi) < 1e-9, np.exp(-z),
                       np.maximum(1.0 + xi * z, 0.0) ** (-1.0 / xi))  # fmt: skip
    return base_rate * gpd


class LevelFinder:
    """The level for ``per_hour`` false alarms, from one channel's statistic read piece by
    piece (see the module docstring). ``n_total``: samples that will be fed, over every
    record; call :meth:`start` before each record, :meth:`feed` with its pieces in order,
    :meth:`end` after it, then :meth:`result`.
    """

    def __init__(self, n_total: int, dt: float, per_hour: float, *, clear: float | None = None):
        self.n_total, self.dt, self.per_hour = int(n_total), float(dt), float(per_hour)
        self.allowed = per_hour * self.n_total * dt / 3600.0
        self.keep = int(math.floor(self.allowed)) + MARGIN
        self.latch = clear is not None
        self.clear = float(clear) if self.latch else 0.0
        self.floor = -math.inf
        self.top = -math.inf
        self.fed = 0
        self.count = 0
        self.buf = np.empty((1 if self.latch else 2, _CAPACITY))
        self._rec = np.zeros(2)  # excursion state
        self._prev = -math.inf

    def start(self) -> None:
        self._rec[:] = 0.0
        self._prev = -math.inf

    def feed(self, g: np.ndarray) -> None:
        g = np.ascontiguousarray(g, dtype=np.float64)
        if g.size == 0:
            return
        self.fed += g.size
        self.top = max(self.top, float(g.max()))
        start = 0
        while start < g.size:
            if self.latch:
                start, self.count = _excursions(
                    g, start, self._rec, self.clear, self.floor, self.buf[0], self.count
                )
            else:
                start, self._prev, self.count = _rising(
                    g, start, self._prev, self.floor, self.buf[0], self.buf[1], self.count
                )
            if start < g.size:
                self._make_room()

    def end(self) -> None:
        if self.latch and self._rec[0] != 0.0:  # the record ends inside an excursion
            if self._rec[1] > self.floor:
                if self.count == self.buf.shape[1]:
                    self._make_room()
                self.buf[0, self.count] = self._rec[1]
                self.count += 1
            self._rec[0] = 0.0

    def _levels(self, count: int) -> np.ndarray:
        """c_1 .. c_count: for j = 0 .. count - 1, the lowest level from which on at most j
        onsets occur (the (j + 1)-th largest excursion); exact where above the floor."""
        n = self.count
        if self.latch:
            v = np.sort(self.buf[0, :n])[::-1]
            out = np.full(count, self.clear)
            out[: min(n, count)] = v[:count]
            return out
        return _pairs_levels(self.buf[0, :n], self.buf[1, :n], count)

    def _level(self, allowed: int) -> float:
        return float(self._levels(allowed + 1)[allowed])

    def _make_room(self) -> None:
        """Raise the floor to where more than ``keep`` alarms occur and forget what lies
        below it; grow the buffer if that frees too little."""
        self.floor = max(self.floor, self._level(self.keep))
        n = self.count
        top = self.buf[0, :n] if self.latch else self.buf[1, :n]
        kept = np.flatnonzero(top > self.floor)
        self.buf[:, : kept.size] = self.buf[:, kept]
        self.count = kept.size
        if self.count > self.buf.shape[1] // 2:
            grown = np.empty((self.buf.shape[0], 2 * self.buf.shape[1]))
            grown[:, : self.count] = self.buf[:, : self.count]
            self.buf = grown

    def alarms_at(self, level: float) -> tuple[int, bool]:
        """Onsets at ``level`` on the data fed, and whether that count is exact."""
        n = self.count
        if self.latch:
            c = int(np.count_nonzero(self.buf[0, :n] > level))
        else:
            lo, hi = self.buf[0, :n], self.buf[1, :n]
            c = int(np.count_nonzero((lo <= level) & (level < hi)))
        return c, level >= self.floor

    def result(self) -> RateLevel:
        if self.fed != self.n_total:
            raise ValueError(f"fed {self.fed} samples, expected {self.n_total}")
        hours = self.fed * self.dt / 3600.0
        a = self.allowed
        if a >= 1.0:
            j = int(math.floor(a))
            c = self._levels(j + 1)  # c[j - 1]: the j-th largest excursion
            w = math.log(a / j) / math.log((j + 1) / j)
            level = float(c[j - 1]) if w == 0.0 else float(c[j - 1] + w * (c[j] - c[j - 1]))
            return RateLevel(level, "empirical", hours, *self.alarms_at(level))
        fit = self._tail(hours)
        if fit is None:
            return RateLevel(self.top, "max", hours, *self.alarms_at(self.top))
        level, lo, hi = fit
        return RateLevel(level, "gpd", hours, *self.alarms_at(level), rate_lo=lo, rate_hi=hi)

    def _tail(self, hours: float) -> tuple[float, float, float] | None:
        """(level, rate_lo, rate_hi) from a generalized Pareto tail over the excursions, or
        None where they are too few (or alike) to fit one."""
        c = self._levels(TAIL_PEAKS + 1)
        c = c[np.isfinite(c) & (c > self.floor)] if self.floor > -math.inf else c[np.isfinite(c)]
        if c.size < MIN_TAIL + 1 or hours <= 0:
            return None
        k = c.size - 1
        u = float(c[-1])
        y = c[:-1] - u  # the k largest excursions over the next one
        if not np.all(y > 0):
            return None
        scale, xi = (float(v[0]) for v in _gpd_pwm(y[None, :]))
        if not (np.isfinite(scale) and scale > 0 and np.isfinite(xi)):
            return None
        base = k / hours  # excursions above u per hour
        ratio = base / self.per_hour
        level = u + (scale * math.log(ratio) if abs(xi) < 1e-9 else scale / xi * (ratio**xi - 1))
        rng = np.random.default_rng(0)
        boot = y[rng.integers(0, k, size=(TAIL_RESAMPLES, k))]
        bs, bx = _gpd_pwm(boot)
        ok = np.isfinite(bs) & (bs > 0) & np.isfinite(bx)
        rates = _gpd_rate(base, u, bs[ok], bx[ok], level)
        if rates.size == 0:
            return None
        lo, hi = np.quantile(rates, [0.025, 0.975])
        return float(level), float(lo), float(hi)


def rate_level(
    stats_: list[np.ndarray],
    dt: float,
    per_hour: float,
    *,
    clear: float | None = None,
) -> RateLevel:
    """The level of ``g`` that gives ``per_hour`` false alarms on fault-free records.

    Parameters
    ----------
    stats_ : list of 1-D arrays
        The statistic on each fault-free record (one channel).
    dt : float
        Sample period, seconds.
    per_hour : float
        Target false alarms per hour (> 0).
    clear : float, optional
        Level at which an alarm falls (e.g. 0 for CUSUM); default the level itself.
    """
    gs = [np.ascontiguousarray(g, dtype=np.float64) for g in stats_ if len(g)]
    finder = LevelFinder(sum(g.size for g in gs), dt, per_hour, clear=clear)
    for g in gs:
        finder.start()
        finder.feed(g)
        finder.end()
    return finder.result()


def _info(levels: list[RateLevel]) -> tuple[list[float], dict]:
    info: dict = {}
    for i, lv in enumerate(levels):
        info[f"method_{i}"] = lv.method
        info[f"alarms_{i}"] = lv.alarms
        if not lv.exact:
            info[f"alarms_{i}_at_least"] = True
        if lv.rate_lo is not None:  # a fitted tail: the rate its level gives, bounded
            info[f"rate_lo_{i}"], info[f"rate_hi_{i}"] = lv.rate_lo, lv.rate_hi
    info["method"] = info["method_0"]
    return [lv.level for lv in levels], info


def rate_levels(
    stats_: list[np.ndarray], dt: float, per_hour: float, *, clear: float | None = None
) -> tuple[list[float], dict]:
    """:func:`rate_level` for each channel of (n, channels) statistic records: the levels,
    and what to add to an evaluator's ``calibration_`` (method and alarms per channel;
    the first channel's method as ``method``)."""
    return _info(
        [
            rate_level([g[:, i] for g in stats_], dt, per_hour, clear=clear)
            for i in range(stats_[0].shape[1])
        ]
    )


def stream_levels(
    data: CalibrationData,
    dt: float,
    per_hour: float,
    fresh: Callable[[], object],
    statistic: Callable[[np.ndarray, object], np.ndarray],
    *,
    clear: float | None = None,
) -> tuple[list[float], dict]:
    """:func:`rate_levels` of a statistic computed piece by piece: ``fresh()`` is the
    statistic's state at the start of a record, ``statistic(piece, state)`` its values
    (m, channels) on the next piece (the state carried over, updated in place)."""
    finders = [LevelFinder(data.n, dt, per_hour, clear=clear) for _ in range(data.width)]
    for i in range(len(data)):
        state = fresh()
        for f in finders:
            f.start()
        for piece in data.pieces(i):
            g = statistic(piece, state)
            for m, f in enumerate(finders):
                f.feed(g[:, m])
        for f in finders:
            f.end()
    return _info([f.result() for f in finders])


def poisson_interval(count: int, exposure: float, conf: float = 0.95) -> tuple[float, float]:
    """Exact (Garwood) interval of a Poisson rate from ``count`` events in ``exposure``."""
    from scipy import stats

    if exposure <= 0:
        return 0.0, math.inf
    a = 1.0 - conf
    lo = 0.0 if count == 0 else stats.chi2.ppf(a / 2, 2 * count) / 2
    hi = stats.chi2.ppf(1 - a / 2, 2 * count + 2) / 2
    return float(lo / exposure), float(hi / exposure)


def mean_std(records: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel mean and standard deviation of fault-free score records (n, k); a zero
    deviation becomes 1 so that normalizing never divides by zero.

    The values of ``mean(axis=0)`` and ``std(axis=0)`` of the records joined: numpy
    reduces an (n, k) array over its rows in row order, and so do the two passes here,
    record after record, without joining them (several times faster)."""
    recs = [np.asarray(r, dtype=np.float64) for r in records]
    k = recs[0].shape[1] if recs and recs[0].ndim == 2 else -1
    if k < 0 or any(r.ndim != 2 or r.shape[1] != k for r in recs):
        raise ValueError("mean_std: records must be 2-D arrays with the same columns")
    n = sum(r.shape[0] for r in recs)
    total = np.zeros(k)
    for r in recs:
        _add_rows(r, total)
    m = total / n
    squares = np.zeros(k)
    for r in recs:
        _add_square_deviations(r, m, squares)
    s = np.sqrt(squares / n)
    return m, np.where(s > 0, s, 1.0)


@njit(cache=True)
def _add_rows(a, acc):
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            acc[j] += a[i, j]


@njit(cache=True)
def _add_square_deviations(a, mean, acc):
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            d = a[i, j] - mean[j]
            acc[j] += d * d
