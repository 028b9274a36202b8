import numpy as np

from fdi_bench.detect.detector import Detector


class NaNs(Detector):
    """Returns NaN after the first second."""

    name = "nans"

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return np.array([np.nan, 0.0]) if t > 1.0 else np.zeros(2)

    def _run(self, meas):
        out = np.zeros((len(meas), 2))
        out[meas.t > 1.0, 0] = np.nan
        return out
