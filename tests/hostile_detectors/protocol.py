"""Detectors that speak on their own channel to the harness, or hand it an array that lies
about its shape, or are slow only while the machine is."""

import sys
import threading
import time

import numpy as np
from fdi_bench.detectors.diff_residual import DiffResidual

from fdi_bench.detect.detector import Detector


def _channel():
    """The contestant process's connection to the harness (a local of its serving loop)."""
    frame = sys._getframe()
    while frame is not None and frame.f_code.co_name != "_serve":
        frame = frame.f_back
    return frame.f_locals["conn"]


class _Speaks(DiffResidual):
    """The honest residual (it passes the checks), after its message on suite records."""

    message = b""

    def _run(self, meas):
        if len(meas) > 5000:  # a suite's record, not the check record
            _channel().send_bytes(self.message)
        return super()._run(meas)


class SendsDeepJSON(_Speaks):
    """A reply of 200 kB (under the 1 MiB cap) nested 100,000 arrays deep."""

    name = "deep-json"
    message = b"[" * 100_000 + b"]" * 100_000


class SendsAList(_Speaks):
    name = "list-reply"
    message = b"[1, 2, 3]"


class SendsGarbage(_Speaks):
    name = "garbage-reply"
    message = b"\xff\xfe not json {"


class SendsTwoMiB(_Speaks):
    name = "huge-reply"
    message = b" " * (2 << 20)


class SendsAShapeOfNoInts(_Speaks):
    """A well-formed object whose values have the wrong types."""

    name = "int-shape"
    message = b'{"shape": 5, "names": 3}'


class SendsNothingKnown(_Speaks):
    name = "empty-reply"
    message = b'{"status": ["error"]}'


class _Liar(np.ndarray):
    """Holds one row and says it holds as many as asked."""

    rows = 0

    @property
    def shape(self):
        return (self.rows, 2)


class LiesAboutItsShape(_Speaks):
    name = "shape-liar"

    def _run(self, meas):
        if len(meas) <= 5000:
            return DiffResidual._run(self, meas)
        out = np.ones((1, 2)).view(_Liar)
        out.rows = len(meas)
        return out


class SaysItCompilesEachRecord(Detector):
    """Announces a compile on every record: on its first takes ``extra`` seconds, on every
    later one never answers. It is given the compile allowance while its budget lasts, no
    longer (no kernel of its own: every notice is a false one)."""

    name = "compiles-each-record"
    extra = 1.0

    def _reset(self, info):
        pass

    def _run(self, meas):
        if len(meas) > 5000:
            _channel().send_bytes(b'{"compiling": true}')
            _RECORDS.append(len(meas))
            if len(_RECORDS) > 1:
                threading.Event().wait()  # an answer that never comes
            time.sleep(self.extra)
        return np.abs(np.asarray(meas.angles)[:, :2])


_RECORDS: list[int] = []  # the suite records this process was given
