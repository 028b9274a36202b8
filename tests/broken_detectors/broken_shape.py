import numpy as np

from fdi_bench.detect.detector import Detector


class WrongShape(Detector):
    """Returns one column instead of two."""

    name = "wrong-shape"

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return np.array([0.0])

    def _run(self, meas):
        return np.zeros((len(meas), 1))
