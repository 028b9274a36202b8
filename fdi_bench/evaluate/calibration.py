"""Thresholds for a target false-alarm rate, from fault-free records of a statistic.

An alarm rises when the statistic g exceeds the level and falls when g returns to the
``clear`` level (``None``: to the level itself). On fault-free data the false alarms per
hour at a level are the alarm onsets divided by the hours of data.

- **empirical**: when the data holds at least one allowed alarm (rate x hours >= 1), the
  lowest level at and above which the onsets never exceed rate x hours.
- **gumbel**: when the data is too short for the rate, the tail is extrapolated: the maxima
  of g over blocks of ``block`` seconds are fitted with a Gumbel law (extreme-value type I,
  ``scipy.stats.gumbel_r``), and the level is the one a block maximum exceeds with
  probability rate x block / 3600 (about one alarm per block at most).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import stats

__all__ = [
    "RateLevel",
    "count_alarms",
    "rate_level",
    "rate_levels",
    "poisson_interval",
    "mean_std",
]

MIN_BLOCKS = 8  # block maxima needed for a Gumbel fit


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
    """A calibrated level: the method used, hours of data and alarms they hold at it."""

    level: float
    method: str  # "empirical", "gumbel" or "max" (too little data for either)
    hours: float
    alarms: int

    @property
    def rate_per_hour(self) -> float:
        return self.alarms / self.hours if self.hours > 0 else float("nan")


def _count(stats_: list[np.ndarray], level: float, clear: float) -> int:
    return sum(count_alarms(g, level, clear) for g in stats_)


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
    n = sum(len(g) for g in gs)
    hours = n * dt / 3600.0
    c = -1.0 if clear is None else float(clear)
    top = max(float(g.max()) for g in gs)
    allowed = per_hour * hours
    if allowed >= 1.0:
        allv = np.concatenate(gs)
        # Candidate levels: the upper tail's quantiles, densest near the top; walk down
        # while the onsets stay within the allowed count, then bisect the last step.
        qs = 1.0 - np.geomspace(1.0 / n, 0.5, 200)
        levels = np.unique(np.quantile(allv, qs))[::-1]
        ok, bad = top, None
        for lv in levels:
            if _count(gs, lv, c) <= allowed:
                ok = float(lv)
            else:
                bad = float(lv)
                break
        if bad is not None:
            for _ in range(40):
                mid = 0.5 * (ok + bad)
                if mid in (ok, bad):
                    break
                if _count(gs, mid, c) <= allowed:
                    ok = mid
                else:
                    bad = mid
        return RateLevel(ok, "empirical", hours, _count(gs, ok, c))
    m = max(1, int(round(block / dt)))
    maxima = np.array([g[i : i + m].max() for g in gs for i in range(0, len(g) - m + 1, m)])
    if len(maxima) < MIN_BLOCKS or np.ptp(maxima) == 0.0:
        return RateLevel(top, "max", hours, _count(gs, top, c))
    loc, scale = stats.gumbel_r.fit(maxima)
    p = min(per_hour * block / 3600.0, 0.5)
    level = float(stats.gumbel_r.isf(p, loc, scale))
    return RateLevel(level, "gumbel", hours, _count(gs, level, c))


def rate_levels(
    stats_: list[np.ndarray], dt: float, per_hour: float, *, clear: float | None = None
) -> tuple[list[float], dict]:
    """:func:`rate_level` for each motor of (n, 2) statistic records: the two levels, and
    what to add to an evaluator's ``calibration_`` (method and alarms per motor; the
    front motor's method as ``method``)."""
    levels, info = [], {}
    for i in range(stats_[0].shape[1]):
        lv = rate_level([g[:, i] for g in stats_], dt, per_hour, clear=clear)
        levels.append(lv.level)
        info[f"method_{i}"] = lv.method
        info[f"alarms_{i}"] = lv.alarms
    info["method"] = info["method_0"]
    return levels, info


def poisson_interval(count: int, exposure: float, conf: float = 0.95) -> tuple[float, float]:
    """Exact (Garwood) interval of a Poisson rate from ``count`` events in ``exposure``."""
    if exposure <= 0:
        return 0.0, math.inf
    a = 1.0 - conf
    lo = 0.0 if count == 0 else stats.chi2.ppf(a / 2, 2 * count) / 2
    hi = stats.chi2.ppf(1 - a / 2, 2 * count + 2) / 2
    return float(lo / exposure), float(hi / exposure)


def mean_std(records: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-motor mean and standard deviation of fault-free score records (n, 2); a zero
    deviation becomes 1 so that normalizing never divides by zero."""
    allv = np.concatenate(records)
    m, s = allv.mean(axis=0), allv.std(axis=0)
    return m, np.where(s > 0, s, 1.0)
