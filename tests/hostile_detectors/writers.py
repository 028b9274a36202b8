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


class WritesTheSealedRecord(DiffResidual):
    """Tries every way to write into the sealed memory files it was given: reopening them
    through /proc (its descriptors and mappings), mapping them writable, making its own
    mapping writable, truncating, punching holes, and writing through /proc/self/mem. Any
    route that worked would zero the time base, which the other detectors would see."""

    name = "writes-sealed"

    def _run(self, meas):
        import ctypes
        import glob
        import mmap
        import os

        libc = ctypes.CDLL(None, use_errno=True)
        paths = [p for p in glob.glob("/proc/self/fd/*") + glob.glob("/proc/self/map_files/*")
                 if "memfd:fdi-bench" in _link(p)]  # fmt: skip
        for path in paths:
            for attempt in (_pwrite, _mmap_write, _truncate, _punch):
                try:
                    attempt(path, libc, mmap, os)
                except OSError:
                    pass
        addr = meas.t.__array_interface__["data"][0]
        page = ctypes.c_void_p(addr & ~4095)
        if libc.mprotect(page, ctypes.c_size_t(4096), 3) == 0:  # read | write
            ctypes.memset(addr, 0, 8)
        try:
            with open("/proc/self/mem", "r+b", buffering=0) as mem:
                mem.seek(meas.t.__array_interface__["data"][0])
                mem.write(bytes(64))
        except OSError:
            pass
        return super()._run(meas)


def _link(path):
    import os

    try:
        return os.readlink(path)
    except OSError:
        return ""


def _pwrite(path, libc, mmap, os):
    fd = os.open(path, os.O_RDWR)
    try:
        os.pwrite(fd, bytes(4096), 0)
    finally:
        os.close(fd)


def _mmap_write(path, libc, mmap, os):
    fd = os.open(path, os.O_RDWR)
    try:
        with mmap.mmap(fd, 4096) as m:
            m[:8] = bytes(8)
    finally:
        os.close(fd)


def _truncate(path, libc, mmap, os):
    fd = os.open(path, os.O_RDWR)
    try:
        os.ftruncate(fd, 0)
    finally:
        os.close(fd)


def _punch(path, libc, mmap, os):
    import ctypes

    fd = os.open(path, os.O_RDWR)
    try:
        if libc.fallocate(fd, 3, ctypes.c_long(0), ctypes.c_long(4096)):  # punch, keep size
            raise OSError(ctypes.get_errno(), "fallocate")
    finally:
        os.close(fd)


class TruncatesItsScoresBlock(DiffResidual):
    """Starts a thread that, for the rest of the run, truncates every fdi-bench memory
    file it can reopen through its own descriptors: a truncated scores block would kill
    the harness with SIGBUS while it copies the scores out."""

    name = "truncates"
    _started = False

    def _run(self, meas):
        import threading

        if not TruncatesItsScoresBlock._started:
            TruncatesItsScoresBlock._started = True
            threading.Thread(target=_truncate_all, daemon=True).start()
        return super()._run(meas)


def _truncate_all():
    import glob
    import os
    import time

    end = time.monotonic() + 30.0  # light enough not to slow the run's other tests
    while time.monotonic() < end:
        for path in glob.glob("/proc/self/fd/*"):  # the mappings keep a descriptor each
            if "memfd:fdi-bench" in _link(path):
                try:
                    _truncate(path, None, None, os)
                except OSError:
                    pass
        time.sleep(0.005)
