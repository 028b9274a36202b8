"""Thresholds for a target false-alarm rate, from fault-free records of a statistic.

An alarm rises when the statistic g exceeds the level and falls when g returns to the
``clear`` level (``None``: to the level itself). On fault-free data the false alarms per
hour at a level are the alarm onsets divided by the hours of data.

- **empirical**: when the data holds at least one allowed alarm (rate x hours >= 1), the
  lowest level at and above which the onsets never exceed rate x hours (exact).
- **gumbel**: when the data is too short for the rate, the tail is extrapolated: the maxima
  of g over blocks of ``block`` seconds are fitted with a Gumbel law (extreme-value type I,
  ``scipy.stats.gumbel_r``), and the level is the one a block maximum exceeds with
  probability rate x block / 3600 (about one alarm per block at most).

Records may be far longer than memory (hours at 10 kHz): :class:`CalibrationData` hands
them out in pieces, and :class:`LevelFinder` reads a statistic piece by piece keeping
only what the levels near the answer depend on: the rising steps (g[k-1], g[k]) above a
floor (or, for a clear level, the maxima of the excursions above it) and the block maxima.
The floor rises as the data comes in, to where more than ``rate x hours + 100`` alarms
would occur; the answer and the onsets at it lie above the floor, so they are exact.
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

MIN_BLOCKS = 8  # block maxima needed for a Gumbel fit
MARGIN = 100  # alarms beyond the allowed ones below which the finder forgets the data
_CAPACITY = 1 << 16


class CalibrationData(Sequence):
    """Fault-free score records (each (n_i, 2)) for calibrating an evaluator.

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
        """:func:`mean_std` over every sample, piece by piece when the records are long."""
        if not self.in_pieces:
            return mean_std(self.records)
        n, mean, m2 = 0, np.zeros(2), np.zeros(2)
        for i in range(len(self)):
            for p in self.pieces(i):  # Chan et al.'s pairwise update of (n, mean, M2)
                k = p.shape[0]
                if k == 0:
                    continue
                pm = p.mean(axis=0)
                pm2 = ((p - pm) ** 2).sum(axis=0)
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
    (``exact`` False: at least that many; a Gumbel level far below the data's tail)."""

    level: float
    method: str  # "empirical", "gumbel" or "max" (too little data for either)
    hours: float
    alarms: int
    exact: bool = True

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


@njit(cache=True)
def _blocks(g, m, state, out):
    """Maxima of the blocks of ``m`` samples that complete in ``g``, into ``out``;
    ``state`` = [samples in the open block, its maximum]. Returns how many."""
    c = 0
    pos = int(state[0])
    mx = state[1]
    for k in range(g.shape[0]):
        x = g[k]
        if pos == 0 or x > mx:
            mx = x
        pos += 1
        if pos == m:
            out[c] = mx
            c += 1
            pos = 0
    state[0] = pos
    state[1] = mx
    return c


def _pairs_level(lo: np.ndarray, hi: np.ndarray, allowed: int) -> float:
    """The lowest level from which on #{k: lo_k <= c < hi_k} (the onsets of g > c) never
    exceeds ``allowed``; the smallest step value if it never does."""
    v = np.concatenate([lo, hi])
    d = np.concatenate([np.ones(lo.size, np.int64), -np.ones(hi.size, np.int64)])
    order = np.argsort(v, kind="stable")
    v, d = v[order], d[order]
    uniq, first = np.unique(v, return_index=True)
    onsets = np.cumsum(np.add.reduceat(d, first))  # on [uniq[i], uniq[i+1])
    over = np.flatnonzero(onsets > allowed)
    if over.size == 0:
        finite = uniq[np.isfinite(uniq)]
        return float(finite[0]) if finite.size else -math.inf
    return float(uniq[over[-1] + 1])


class LevelFinder:
    """The level for ``per_hour`` false alarms, from one motor's statistic read piece by
    piece (see the module docstring). ``n_total``: samples that will be fed, over every
    record; call :meth:`start` before each record, :meth:`feed` with its pieces in order,
    :meth:`end` after it, then :meth:`result`.
    """

    def __init__(
        self, n_total: int, dt: float, per_hour: float, *, clear: float | None = None,
        block: float = 10.0,
    ):  # fmt: skip
        self.n_total, self.dt, self.per_hour = int(n_total), float(dt), float(per_hour)
        self.allowed = per_hour * self.n_total * dt / 3600.0
        self.keep = int(math.floor(self.allowed)) + MARGIN
        self.latch = clear is not None
        self.clear = float(clear) if self.latch else 0.0
        self.m = max(1, int(round(block / dt)))
        self.block = block
        self.floor = -math.inf
        self.top = -math.inf
        self.fed = 0
        self.maxima: list[np.ndarray] = []
        self.count = 0
        self.buf = np.empty((1 if self.latch else 2, _CAPACITY))
        self._rec = np.zeros(2)  # excursion state
        self._blk = np.zeros(2)  # block state
        self._prev = -math.inf

    def start(self) -> None:
        self._rec[:] = 0.0
        self._blk[:] = 0.0
        self._prev = -math.inf

    def feed(self, g: np.ndarray) -> None:
        g = np.ascontiguousarray(g, dtype=np.float64)
        if g.size == 0:
            return
        self.fed += g.size
        self.top = max(self.top, float(g.max()))
        out = np.empty(g.size // self.m + 1)
        k = _blocks(g, self.m, self._blk, out)
        if k:
            self.maxima.append(out[:k].copy())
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

    def _level(self, allowed: int) -> float:
        n = self.count
        if self.latch:
            v = np.sort(self.buf[0, :n])[::-1]
            return float(v[allowed]) if n > allowed else self.clear
        return _pairs_level(self.buf[0, :n], self.buf[1, :n], allowed)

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
        if self.allowed >= 1.0:
            level = self._level(int(math.floor(self.allowed)))
            return RateLevel(level, "empirical", hours, *self.alarms_at(level))
        maxima = np.concatenate(self.maxima) if self.maxima else np.zeros(0)
        if len(maxima) < MIN_BLOCKS or np.ptp(maxima) == 0.0:
            return RateLevel(self.top, "max", hours, *self.alarms_at(self.top))
        from scipy import stats  # here: scipy.stats takes ~0.5 s to import

        loc, scale = stats.gumbel_r.fit(maxima)
        p = min(self.per_hour * self.block / 3600.0, 0.5)
        level = float(stats.gumbel_r.isf(p, loc, scale))
        return RateLevel(level, "gumbel", hours, *self.alarms_at(level))


def rate_level(
    stats_: list[np.ndarray],
    dt: float,
    per_hour: float,
    *,
    clear: float | None = None,
    block: float = 10.0,
) -> RateLevel:
    """The level of ``g`` that gives ``per_hour`` false alarms on fault-free records.

    Parameters
    ----------
    stats_ : list of 1-D arrays
        The statistic on each fault-free record (one motor).
    dt : float
        Sample period, seconds.
    per_hour : float
        Target false alarms per hour (> 0).
    clear : float, optional
        Level at which an alarm falls (e.g. 0 for CUSUM); default the level itself.
    block : float
        Block length in seconds for the Gumbel fit.
    """
    gs = [np.ascontiguousarray(g, dtype=np.float64) for g in stats_ if len(g)]
    finder = LevelFinder(sum(g.size for g in gs), dt, per_hour, clear=clear, block=block)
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
    info["method"] = info["method_0"]
    return [lv.level for lv in levels], info


def rate_levels(
    stats_: list[np.ndarray], dt: float, per_hour: float, *, clear: float | None = None
) -> tuple[list[float], dict]:
    """:func:`rate_level` for each motor of (n, 2) statistic records: the two levels, and
    what to add to an evaluator's ``calibration_`` (method and alarms per motor; the
    front motor's method as ``method``)."""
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
    (m, 2) on the next piece (the state carried over, updated in place)."""
    finders = [LevelFinder(data.n, dt, per_hour, clear=clear) for _ in range(2)]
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
    """Per-motor mean and standard deviation of fault-free score records (n, 2); a zero
    deviation becomes 1 so that normalizing never divides by zero.

    The values of ``mean(axis=0)`` and ``std(axis=0)`` of the records joined: numpy
    reduces an (n, 2) array over its rows in row order, and so do the two passes here,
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
