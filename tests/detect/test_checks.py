import numpy as np
import pytest

from fdi_bench.detect.checks import check_detector, run_checks
from fdi_bench.detect.detector import Detector
from fdi_bench.detect.registry import list_detectors

REGISTERED = [e for e in list_detectors() if e.ok]


@pytest.mark.parametrize("entry", REGISTERED, ids=[e.name for e in REGISTERED])
def test_every_registered_detector_passes_the_checks(entry):
    check_detector(entry.cls())


def test_sm_uio_passes_the_checks_with_gyros():
    cls = {e.name: e.cls for e in REGISTERED}["sm-uio"]
    check_detector(cls(), gyros=True)


class Peeking(Detector):
    """Looks one sample ahead in batch mode: not causal, and run differs from update."""

    name = "peeking"

    def __init__(self, *, gain=1.0):
        self.gain = gain

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return np.array([u[0], u[1]]) * self.gain

    def _run(self, meas):
        u = np.roll(meas.inputs, -1, axis=0)
        return u * self.gain


class Sloppy(Detector):
    """Keeps state across reset and does not refuse update before reset."""

    name = "sloppy"

    def __init__(self):
        self.total = 0.0

    def _reset(self, info):
        pass

    def update(self, t, y, u):
        self.total += u[0]
        return np.array([self.total, 0.0])

    def _update(self, t, y, u):
        return self.update(t, y, u)


def test_a_non_causal_detector_fails_causality_and_run_equals_update():
    failed = {r.name for r in run_checks(Peeking()) if not r.passed}
    assert {"check_causal", "check_run_equals_update"} <= failed


def test_a_stateful_detector_fails_reset_and_update_before_reset():
    results = {r.name: r for r in run_checks(Sloppy())}
    assert not results["check_update_before_reset_raises"].passed
    assert not results["check_reset_clears_state"].passed
    with pytest.raises(AssertionError, match="sloppy: check_update_before_reset_raises"):
        check_detector(Sloppy())
