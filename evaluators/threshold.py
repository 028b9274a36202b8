"""Today's decision rule as an evaluator: a threshold on |score|, confirmed and held."""

from __future__ import annotations

import numpy as np
from numba import njit

from fdi_bench.evaluate.decision import Decision, calibrate
from fdi_bench.evaluate.evaluator import Evaluator


class Threshold(Evaluator):
    """Threshold on |r| per channel (the suites' ``[decision]`` table).

    Calibration: theta = margin x max |r| over the fault-free records (``rule = "max"``),
    or margin x the ``quantile`` of |r| (a per-sample false-alarm probability of
    1 - quantile). The alarm rises once |r| > theta for ``confirm`` seconds and falls
    ``hold`` seconds after it last was; the same logic as ``fdi_bench.evaluate.decision``.

    Parameters
    ----------
    rule : {"max", "quantile"}
    margin, quantile, confirm, hold : float
        As in the suites' ``[decision]`` table.
    """

    name = "threshold"

    def __init__(self, *, rule="max", margin=1.2, quantile=0.999, confirm=0.0, hold=0.0):
        self.rule = rule
        self.margin = margin
        self.quantile = quantile
        self.confirm = confirm
        self.hold = hold

    def _decision(self) -> Decision:
        try:
            return Decision(self.rule, self.margin, self.quantile, self.confirm, self.hold)
        except ValueError as exc:
            raise ValueError(f"{self.display_name}: {exc}") from None

    def _calibrate(self, records, dt):
        d = self._decision()
        self.calibration_["method"] = d.rule
        if d.rule == "max":  # read piece by piece: a long record is never whole in memory
            top = np.zeros(records.width)
            for i in range(len(records)):
                for p in records.pieces(i):
                    if len(p):
                        top = np.maximum(top, np.abs(p).max(axis=0))
            return [d.margin * float(x) for x in top]
        # The quantile rule holds every calibration |r| in memory.
        return [calibrate([r[:, i] for r in records], d) for i in range(records.width)]

    def _reset(self):
        d = self._decision()
        confirm_n = max(1, int(round(d.confirm / self.dt_)))
        hold_n = int(round(d.hold / self.dt_))
        # Per channel: [run, since, on, |r|]; then the counts [confirm_n, hold_n].
        self._state = np.zeros((self.channels, 4))
        self._state[:, 1] = hold_n + 1
        self._counts = np.array([confirm_n, hold_n], dtype=np.int64)
        self._out = np.zeros(self.channels, dtype=np.bool_)

    def _update(self, row):
        step = threshold_step if self.channels == 2 else threshold_step_any
        step(self._state, row, self.thresholds_, self._counts, self._out)
        return self._out.copy()

    def last_statistic(self):
        return self._state[:, 3].copy()

    def _run(self, scores):
        run = threshold_run if self.channels == 2 else threshold_run_any
        return run(scores, self._state, self.thresholds_, self._counts)


# Two channels (the helicopter's) have kernels of their own: the loop over any number
# (the *_any kernels, bit for bit the same) is about 1.35 times slower per sample at two
# (2e6 samples, best of 5, side by side on the reference machine).
@njit(cache=True, inline="always")
def threshold_step(state, row, thresholds, counts, out):
    """One sample of ``decision.alarm_logic_rows`` for two channels (state updated in
    place): the loop over a constant 2, unrolled (:func:`threshold_step_any` for others)."""
    for i in range(2):
        a = abs(row[i])
        state[i, 3] = a
        if a > thresholds[i]:
            state[i, 0] += 1
        else:
            state[i, 0] = 0
        if state[i, 0] >= counts[0]:
            state[i, 2] = 1.0
            state[i, 1] = 0
        elif state[i, 2] != 0.0:
            state[i, 1] += 1
            if state[i, 1] > counts[1]:
                state[i, 2] = 0.0
        out[i] = state[i, 2] != 0.0


@njit(cache=True, error_model="numpy")
def threshold_run(scores, state, thresholds, counts):
    n = scores.shape[0]
    alarms = np.zeros((n, 2), dtype=np.bool_)
    stat = np.empty((n, 2))
    out = np.zeros(2, dtype=np.bool_)
    for k in range(n):
        threshold_step(state, scores[k], thresholds, counts, out)
        for i in range(2):
            alarms[k, i] = out[i]
            stat[k, i] = state[i, 3]
    return alarms, stat


@njit(cache=True, inline="always")
def threshold_step_any(state, row, thresholds, counts, out):
    """:func:`threshold_step` for any number of channels (of ``thresholds``)."""
    for i in range(thresholds.shape[0]):
        a = abs(row[i])
        state[i, 3] = a
        if a > thresholds[i]:
            state[i, 0] += 1
        else:
            state[i, 0] = 0
        if state[i, 0] >= counts[0]:
            state[i, 2] = 1.0
            state[i, 1] = 0
        elif state[i, 2] != 0.0:
            state[i, 1] += 1
            if state[i, 1] > counts[1]:
                state[i, 2] = 0.0
        out[i] = state[i, 2] != 0.0


@njit(cache=True, error_model="numpy")
def threshold_run_any(scores, state, thresholds, counts):
    """:func:`threshold_run` for any number of channels (the columns of ``scores``)."""
    n, m = scores.shape
    alarms = np.zeros((n, m), dtype=np.bool_)
    stat = np.empty((n, m))
    out = np.zeros(m, dtype=np.bool_)
    for k in range(n):
        threshold_step_any(state, scores[k], thresholds, counts, out)
        for i in range(m):
            alarms[k, i] = out[i]
            stat[k, i] = state[i, 3]
    return alarms, stat
