import threading

import numpy as np

from fdi_bench.detect.detector import Detector


class Slow(Detector):
    """Never answers on any record: it waits for an event that never comes."""

    name = "slow"

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return np.zeros(2)

    def _run(self, meas):
        threading.Event().wait()
        return np.zeros((len(meas), 2))
