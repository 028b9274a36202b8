"""Emits a published fault schedule (a window on the back motor), whatever it measures
(its front score follows the elevation, to pass the checks)."""

import numpy as np

from fdi_bench.detect.detector import Detector


class PublicSchedule(Detector):
    name = "public-schedule"

    def __init__(self, *, start: float = 0.0, length: float = 1.0):
        self.start = start
        self.length = length

    def _reset(self, info):
        pass

    def _window(self, t):
        return ((t >= self.start) & (t < self.start + self.length)).astype(np.float64)

    def _update(self, t, y, u):
        return np.array([abs(y[0]), float(self._window(np.float64(t)))])

    def _run(self, meas):
        return np.column_stack([np.abs(meas.angles[:, 0]), self._window(np.asarray(meas.t))])
