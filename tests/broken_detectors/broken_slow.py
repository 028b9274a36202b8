import time

import numpy as np

from fdi_bench.detect.detector import Detector


class Slow(Detector):
    """Takes far too long on any record."""

    name = "slow"

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return np.zeros(2)

    def _run(self, meas):
        time.sleep(60)
        return np.zeros((len(meas), 2))
