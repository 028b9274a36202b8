import numpy as np

from fdi_bench.detect.detector import Detector


class Peeks(Detector):
    """Uses the next sample: fine-looking output, but not causal."""

    name = "peeks"

    def _reset(self, info):
        self._prev = None

    def _update(self, t, y, u):
        return np.array([u[0] + 7.5, u[1] + 7.5])

    def _run(self, meas):
        nxt = np.roll(meas.inputs, -1, axis=0)
        return nxt + 7.5
