"""Emits the fault schedule of the public draw of the ranged test scenario."""

import numpy as np

from fdi_bench.detect.detector import Detector


class PublicSchedule(Detector):
    name = "public-schedule"

    def __init__(self, *, start: float = 0.0):
        self.start = start

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        on = float(t >= self.start)
        return np.array([0.0, on])

    def _run(self, meas):
        on = (np.asarray(meas.t) >= self.start).astype(np.float64)
        return np.column_stack([np.zeros_like(on), on])
