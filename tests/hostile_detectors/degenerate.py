"""Detectors that would rank well if the ranking ignored false alarms or counted an alarm
carried over from earlier as a detection."""

import numpy as np

from fdi_bench.detect.detector import Detector


class Constant(Detector):
    """The same score on every sample of every record."""

    name = "constant"

    def __init__(self, *, value=1.0):
        self.value = value

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return np.full(2, float(self.value))

    def _run(self, meas):
        return np.full((len(meas.t), 2), float(self.value))


class ZeroThenOne(Detector):
    """0 on the first ``first`` records its process sees (the check record and the
    fault-free calibration runs, which the harness scores first), 1 on every sample of
    every later one: a threshold calibrated on the zeros is 0, and every evaluation
    sample is above it."""

    name = "zero-then-one"

    def __init__(self, *, first=3):
        self.first = first
        self._seen = 0

    def _reset(self, info):
        self._seen += 1

    def _update(self, t, y, u):
        return np.full(2, 0.0 if self._seen <= self.first else 1.0)

    def _run(self, meas):  # reset (which counts the record) came first
        return np.full((len(meas.t), 2), 0.0 if self._seen <= self.first else 1.0)
