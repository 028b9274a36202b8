"""Page-Hinkley through river (optional extra): a third-party detector plugged in."""

from __future__ import annotations

import numpy as np

from fdi_bench.evaluate.evaluator import Evaluator


class PageHinkley(Evaluator):
    """``river.drift.PageHinkley`` per channel on the normalized residual (needs
    ``pip install ".[river]"``).

    On z = (r - m) / s (fault-free mean and deviation), river's Page-Hinkley test
    accumulates the deviations of z from its running mean beyond ``delta``, with
    forgetting ``alpha``, and signals a change when they exceed ``threshold`` (Page 1954;
    Basseville & Nikiforov 1993, §2.2); it then restarts. The alarm is held ``hold``
    seconds after each signal; the statistic is 1 on the samples where river signals.
    The threshold is a parameter (not calibrated to a rate: each candidate would be a
    pass of river's pure-Python loop over the calibration data). Pure Python: about
    0.6 us per sample and channel here, some 100 times slower than ``cusum``.

    Parameters
    ----------
    threshold, delta, alpha : float
        river's parameters, in deviations of the fault-free score (``delta = 0.5``, like
        CUSUM's drift k: river's own 0.005 signals every few hundred samples of white
        noise at ``threshold = 50``).
    min_instances : int
        Samples before river tests for a change.
    hold : float
        Seconds an alarm is held after a signal.
    """

    name = "page-hinkley"

    def __init__(self, *, threshold=50.0, delta=0.5, alpha=0.9999, min_instances=30, hold=1.0):
        self.threshold = threshold
        self.delta = delta
        self.alpha = alpha
        self.min_instances = min_instances
        self.hold = hold

    def _river(self):
        try:
            from river import drift
        except ImportError:
            raise ValueError(
                f'{self.display_name} needs river: pip install ".[river]" (or river>=0.21)'
            ) from None
        return drift

    def _calibrate(self, records, dt):
        self._river()
        self._check_number("threshold", strict=True)
        self._check_number("delta")
        self._check_number("hold")
        self.mean_, self.std_ = records.mean_std()
        self.calibration_["method"] = "given"
        return [float(self.threshold)] * records.width

    def _reset(self):
        drift = self._river()
        self._tests = [
            drift.PageHinkley(
                min_instances=self.min_instances,
                delta=float(self.delta),
                threshold=float(self.threshold),
                alpha=float(self.alpha),
            )
            for _ in range(self.channels)
        ]
        self._hold_n = int(round(float(self.hold) / self.dt_))
        self._state = np.zeros((self.channels, 2))  # per channel: hold samples left, statistic

    def _update(self, row):
        out = np.zeros(self.channels, dtype=np.bool_)
        for i, test in enumerate(self._tests):
            test.update(float((row[i] - self.mean_[i]) / self.std_[i]))
            hit = test.drift_detected
            self._state[i, 1] = 1.0 if hit else 0.0
            if hit:
                self._state[i, 0] = self._hold_n + 1
            out[i] = self._state[i, 0] > 0
            if self._state[i, 0] > 0:
                self._state[i, 0] -= 1
        return out

    def last_statistic(self):
        return self._state[:, 1].copy()
