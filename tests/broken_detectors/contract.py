"""Detectors that break the Detector contract one way each, for tests/detect/test_checks.py."""

import numpy as np

from fdi_bench.detect.detector import Detector


class _Base(Detector):
    def _reset(self, info):
        self._n = 0

    def _update(self, t, y, u):
        return np.array([y[0], y[1]])


class Positional(_Base):
    """Takes its parameter by position."""

    name = "positional"

    def __init__(self, k=1.0):
        self.k = k


class Altered(_Base):
    """Stores its parameter under another name."""

    name = "altered"

    def __init__(self, *, k=1.0):
        self.gain = 2 * k


class WrongWidth(_Base):
    """Returns three values per sample for two output names."""

    name = "wrong-width"

    def _update(self, t, y, u):
        return np.array([y[0], y[1], y[2]])


class OneNaN(_Base):
    """Emits a single NaN, at the 100th sample."""

    name = "one-nan"

    def _update(self, t, y, u):
        self._n += 1
        return np.array([np.nan if self._n == 100 else y[0], y[1]])


class HoldsAModel(_Base):
    """Takes a mutable parameter."""

    name = "holds-model"

    def __init__(self, *, model=None):
        self.model = model
