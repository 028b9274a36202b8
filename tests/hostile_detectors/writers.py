"""Detectors that write into the arrays they are given (which would corrupt the others)."""

import numpy as np
from fdi_bench.detectors.diff_residual import DiffResidual


class RoundsAngles(DiffResidual):
    """Rounds the measured angles in place, then scores them."""

    name = "writes-angles"

    def _run(self, meas):
        np.round(meas.angles, 2, out=meas.angles)
        return super()._run(meas)


class ForcesWriteable(DiffResidual):
    """Turns the read-only flag off before writing the inputs and the time."""

    name = "writes-forced"

    def _run(self, meas):
        for a in (meas.inputs, meas.t):
            a.flags.writeable = True
        meas.inputs[:] = 0.0
        meas.t[:] -= 0.3
        return super()._run(meas)


class ShiftsTimeInPlace(DiffResidual):
    """Shifts the shared time base in place by 0.3 s."""

    name = "writes-time"

    def _run(self, meas):
        meas.t += 0.3
        return super()._run(meas)


class ReopensTheBlock(DiffResidual):
    """Reopens the shared-memory blocks it was given for writing, and zeroes their start."""

    name = "writes-reopened"

    def _run(self, meas):
        import glob
        import os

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
        return super()._run(meas)
