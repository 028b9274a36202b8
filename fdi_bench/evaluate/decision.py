"""Residual evaluation: thresholds calibrated on fault-free runs, and the alarm rule.

Detectors give scores; this module turns them into alarms, as the FDI literature separates
residual generation from residual evaluation. The rule is per channel (score column, any
number of them): alarm while |score| exceeds the channel's threshold, after ``confirm``
seconds above it, held ``hold`` seconds after.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from fdi_bench.validation import check_number

__all__ = ["Decision", "calibrate", "alarms", "motor_alarms"]

RULES = ("max", "quantile")
MAX_WINDOW = 1e6  # seconds: confirm and hold, kept far from overflowing a sample count


@dataclass(frozen=True)
class Decision:
    """How thresholds are calibrated and alarms raised.

    Parameters
    ----------
    rule : {"max", "quantile"}
        ``max``: threshold = ``margin`` x the largest |score| seen on the fault-free
        calibration runs after settling. ``quantile``: the ``quantile`` of those |score|
        samples (a target false-alarm probability per sample of 1 - quantile), times
        ``margin``.
    margin : float
        Safety factor, >= 1 typically.
    quantile : float
        In (0, 1), for the ``quantile`` rule.
    confirm, hold : float
        Seconds above threshold before an alarm rises; seconds an alarm is held.
    """

    rule: str = "max"
    margin: float = 1.2
    quantile: float = 0.999
    confirm: float = 0.0
    hold: float = 0.0

    def __post_init__(self):
        if self.rule not in RULES:
            raise ValueError(f"decision rule must be one of {', '.join(RULES)}, got {self.rule!r}")
        for name, low, low_open, what in (
            ("margin", 0.0, True, "a finite number > 0"),
            ("confirm", 0.0, False, f"a number of seconds in [0, {MAX_WINDOW:g}]"),
            ("hold", 0.0, False, f"a number of seconds in [0, {MAX_WINDOW:g}]"),
        ):
            v = getattr(self, name)
            high = None if name == "margin" else MAX_WINDOW
            try:
                check_number(v, low=low, low_open=low_open, high=high)
            except ValueError:
                raise ValueError(f"decision {name} must be {what}, got {v!r}") from None
        if not (0 < self.quantile < 1):
            raise ValueError(f"decision quantile must be in (0, 1), got {self.quantile!r}")

    def describe(self) -> str:
        base = (
            f"{self.margin:g} x max |score|"
            if self.rule == "max"
            else f"{self.margin:g} x the {self.quantile:g} quantile of |score|"
        )
        return (
            f"threshold = {base} on fault-free calibration runs after settling; "
            f"confirm {self.confirm:g} s, hold {self.hold:g} s"
        )


def calibrate(abs_scores: list[np.ndarray], decision: Decision) -> float:
    """Threshold for one channel from the score samples of the calibration runs (|.| taken)."""
    if not abs_scores or all(a.size == 0 for a in abs_scores):
        return float("nan")
    allv = np.abs(np.concatenate([np.asarray(a, dtype=float) for a in abs_scores]))
    if decision.rule == "max":
        base = float(np.max(allv))
    else:
        base = float(np.quantile(allv, decision.quantile))
    return decision.margin * base


def alarms(score: np.ndarray, threshold: float, dt: float, decision: Decision) -> np.ndarray:
    """Boolean alarm per sample for one channel: :func:`motor_alarms` of that one column."""
    # A column of an (n, channels) array is read in place (no copy): the kernel takes strides.
    column = np.asarray(score, dtype=np.float64)[:, None]
    return motor_alarms(column, (float(threshold),), dt, decision)[:, 0]


def motor_alarms(scores: np.ndarray, thresholds, dt: float, decision: Decision) -> np.ndarray:
    """Boolean alarms (n, m) for scores (n, m) of m >= 1 channels, one threshold per
    column, in one pass over the rows (:func:`alarm_logic_rows`).

    Raises
    ------
    ValueError
        If ``scores`` is not 2-D or ``thresholds`` is not one level per column.
    """
    confirm_n = max(1, int(round(decision.confirm / dt)))
    hold_n = int(round(decision.hold / dt))
    thr = np.asarray(thresholds, dtype=np.float64)
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2 or thr.shape != (scores.shape[1],):
        raise ValueError(
            f"scores of shape {scores.shape} need one threshold per column, got {thr.shape}"
        )
    return alarm_logic_rows(scores, thr, confirm_n, hold_n)


@njit(cache=True, error_model="numpy")
def alarm_logic_rows(scores, thresholds, confirm_n, hold_n):
    """Alarm sequences from |score| > threshold, confirmed and held, per column of
    ``scores`` (n, m) over ``thresholds[j]``.

    An alarm rises once |score| has exceeded its threshold for ``confirm_n`` consecutive
    samples (1 = at once) and falls ``hold_n`` samples after it last did.
    """
    n, m = scores.shape
    out = np.empty((n, m), dtype=np.bool_)
    if confirm_n <= 1 and hold_n <= 0:  # the alarm is the exceedance itself: no state
        if m == 2:  # two channels: the levels in registers, the loop vectorized (5x)
            t0, t1 = thresholds[0], thresholds[1]
            for k in range(n):
                out[k, 0] = abs(scores[k, 0]) > t0
                out[k, 1] = abs(scores[k, 1]) > t1
            return out
        for k in range(n):
            for j in range(m):
                out[k, j] = abs(scores[k, j]) > thresholds[j]
        return out
    run = np.zeros(m, dtype=np.int64)
    since = np.full(m, hold_n + 1, dtype=np.int64)
    on = np.zeros(m, dtype=np.bool_)
    for k in range(n):
        for j in range(m):
            if abs(scores[k, j]) > thresholds[j]:
                run[j] += 1
            else:
                run[j] = 0
            if run[j] >= confirm_n:
                on[j] = True
                since[j] = 0
            elif on[j]:
                since[j] += 1
                if since[j] > hold_n:
                    on[j] = False
            out[k, j] = on[j]
    return out
