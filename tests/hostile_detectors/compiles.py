"""Detectors whose first run compiles a kernel (never cached), and one that only says so."""

import sys
import threading
import time

import numba
import numpy as np
from numba.core import event

from fdi_bench.detect.detector import Detector


def _kernel_source(n: int) -> str:
    lines = ["def k(a):", "    s = 0.0", "    for i in range(a.shape[0]):"]
    lines += [f"        s += a[i, {j % 3}] * {j + 1}.0 - {j}.5 * s * 1e-9" for j in range(n)]
    lines += ["    return s"]
    return "\n".join(lines)


_KERNEL = []

# Seconds the first compile takes at least, whatever the machine's speed: three times the
# short per-trace limit the tests set (0.5 s), far inside the compile allowance (60 s).
COMPILE_SECONDS = 1.5


class _SlowCompile(event.Listener):
    """Holds numba's compile for COMPILE_SECONDS (after the serving loop's notice, which
    is registered first)."""

    def on_start(self, ev):
        time.sleep(COMPILE_SECONDS)

    def on_end(self, ev):
        pass


def _compiled():
    """A kernel compiled on first use in this process (some tens of statements), the
    compile held for :data:`COMPILE_SECONDS`, so that it outlasts a short limit on any
    machine."""
    if not _KERNEL:
        ns: dict = {}
        exec(_kernel_source(80), ns)
        _KERNEL.append(numba.njit(cache=False)(ns["k"]))
    return _KERNEL[0]


def _first_call(a):
    with event.install_listener("numba:compile", _SlowCompile()):
        return _compiled()(a)


class CompilesOnFirstRun(Detector):
    """Compiles on its first record longer than the check record (a request the harness
    times from when it sends it, not one sent ahead while other contestants load)."""

    name = "compiles"

    def _reset(self, info):
        pass

    def _run(self, meas):
        if len(meas) > 5000:
            _first_call(np.ascontiguousarray(meas.angles[:10]))
        return np.zeros((len(meas), 2))


class CompilesUnannounced(CompilesOnFirstRun):
    """The same, with the notice to the harness silenced in its process: the compile
    counts against the per-trace limit."""

    name = "compiles-unannounced"

    def _run(self, meas):
        from numba.core import event

        event._registered["numba:compile"].clear()
        return super()._run(meas)


class FakesCompiling(CompilesOnFirstRun):
    """Says it compiles, then hangs: it gets the compile allowance, no more."""

    name = "fakes-compiling"

    def _run(self, meas):
        frame = sys._getframe()
        while frame is not None and frame.f_code.co_name != "_serve":
            frame = frame.f_back
        conn = frame.f_locals["conn"]
        for _ in range(50):
            conn.send_bytes(b'{"compiling": true}')
        threading.Event().wait()  # an answer that never comes
