import numpy as np

from fdi_bench.detect.detector import Detector


class Raises(Detector):
    """Raises on every record."""

    name = "raises"

    def _reset(self, info):
        self.k = 0

    def _update(self, t, y, u):
        raise RuntimeError("boom: this detector always fails")

    def _run(self, meas):
        raise RuntimeError("boom: this detector always fails")


class RaisesLate(Detector):
    """Fine on short records, raises on long ones (passes the checks, fails in the run)."""

    name = "raises-late"

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return np.array([u[0] + 7.5, u[1] + 7.5])

    def _run(self, meas):
        if len(meas) > 10_000:
            raise ValueError("too many samples for me")
        return np.column_stack([meas.inputs[:, 0] + 7.5, meas.inputs[:, 1] + 7.5])
