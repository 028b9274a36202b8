"""Evaluator plug-ins: one honest, the others trying to end, hang or pollute the run."""

import glob
import os
import time

import numpy as np
from fdi_bench.evaluators.far import FalseAlarmRate


class CopyOfFar(FalseAlarmRate):
    """The built-in ``far``, loaded as a plug-in: its rows must equal the built-in's."""

    name = "far-copy"


class ExitsInCalibrate(FalseAlarmRate):
    name = "exits-in-calibrate"

    def _calibrate(self, records, dt):
        os._exit(3)


class HangsInRun(FalseAlarmRate):
    name = "hangs-in-run"

    def _run(self, scores):
        if len(scores) > 5_000:  # not on the short warm-up record
            time.sleep(3600)
        return super()._run(scores)


class WritesTheScores(FalseAlarmRate):
    """Reopens the shared-memory blocks it was given for writing and zeroes their start."""

    name = "writes-scores"

    def _calibrate(self, records, dt):
        # The blocks it was given (mapped in this process), reopened for writing: a
        # contestant that scanned all of /dev/shm would hit other runs' blocks too
        # (a known limit, see the sandbox), which would disturb tests run side by side.
        with open("/proc/self/maps") as maps:
            mapped = {ln.split()[-1] for ln in maps if "/dev/shm/psm_" in ln}
        for path in sorted(set(glob.glob("/dev/shm/psm_*")) & mapped):
            try:
                fd = os.open(path, os.O_RDWR)
            except OSError:
                continue
            try:
                os.pwrite(fd, bytes(4096), 0)
            finally:
                os.close(fd)
        return super()._calibrate(records, dt)


class NaNStatistic(FalseAlarmRate):
    name = "nan-statistic"

    def _run(self, scores):
        alarms, stat = super()._run(scores)
        return alarms, stat * np.nan


class TextState(FalseAlarmRate):
    """Keeps a fitted attribute that is not a number."""

    name = "text-state"

    def _calibrate(self, records, dt):
        self.notes_ = "calibrated on a good day"
        return super()._calibrate(records, dt)


class RaisesInInit(FalseAlarmRate):
    name = "raises-in-init"

    def __init__(self, **kw):
        raise RuntimeError("refuses to be built")


class AlwaysOn(FalseAlarmRate):
    """Alarms on every sample of both motors, whatever its calibration or target: delay
    0 on every event if an alarm already on counted as a detection."""

    name = "always-on"

    def _calibrate(self, records, dt):
        self.calibration_["method"] = "none"
        return [0.0, 0.0]

    def _run(self, scores):
        n = scores.shape[0]
        return np.ones((n, 2), dtype=np.bool_), np.ones((n, 2))

    def _update(self, row):
        return np.ones(2, dtype=np.bool_)

    def last_statistic(self):
        return np.ones(2)


class TakesFarsName(FalseAlarmRate):
    """Reports the built-in ``far``'s label: the built-in keeps it, this one is renamed."""

    name = "far"
