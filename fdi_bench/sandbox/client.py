"""The harness side of a contestant process: :class:`Sandbox` starts it, loads the
contestant in it, warms it up on the public check record, sends it requests and reads its
replies; :func:`sandbox_for` keeps one per contestant per harness process, and
:func:`begin_loading` begins their loads without waiting.

Each contestant gets its own process, so that one cannot patch another's code. The
harness puts a record's measurement arrays in shared memory
(:mod:`~fdi_bench.sandbox.transport`), which the contestant process maps read-only, and
asks it to run the detector (:mod:`~fdi_bench.sandbox.server`); what it sends back is read
as data, never run. The harness ends a contestant process when it runs past the time limit
(no cooperation needed), starts a new one when it dies, and kills it with everything it
started (threads, subprocesses) at the end of the run.
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
import signal
import sys
import time
from multiprocessing import reduction, util
from pathlib import Path

import numpy as np
from numba import njit

from fdi_bench.processes import children_of, context, start_process
from fdi_bench.sandbox import containment, transport
from fdi_bench.sandbox.entrants import Contestant, DetectorFailure
from fdi_bench.sandbox.server import _serve
from fdi_bench.sandbox.transport import (
    _COMPILING,
    _HEADER_BYTES,
    _REASON_CHARS,
    _STATUSES,
    MAX_COLUMNS,
    SharedRecord,
    SharedScores,
    _ScoresBlock,
    _SharedArrays,
    parse_reply,
)

__all__ = [
    "Sandbox",
    "sandbox_for",
    "begin_loading",
    "contestants_cpu",
    "compile_seconds",
    "sandbox_reports",
    "close_all",
    "limit_for_loading",
]

# A contestant killed by a resource limit's signal: the status that names the limit.
_LIMIT_SIGNALS = {signal.SIGXCPU: "cpu-limit", signal.SIGXFSZ: "file-size-limit"}
COMPILE_ALLOWANCE = 60.0  # seconds a request may take beyond its limit while numba compiles
# What a contestant may take beyond its limits over a run (per worker) by saying it
# compiles (any contestant can say so): its first compiles, not a free pass on each record.
COMPILE_BUDGET = 180.0


# What reading a reply of the right syntax but the wrong types raises (``{"shape": 5}``).
_READING_ERRORS = (TypeError, ValueError, KeyError, IndexError, AttributeError, OverflowError)


def _replies_checked(method):
    """``method`` of :class:`Sandbox`, where a reply it cannot read (a well-formed object
    with values of the wrong types) ends the contestant with status ``protocol``, never
    the run. Its own refusals (DetectorFailure, a spec error) pass through."""

    @functools.wraps(method)
    def checked(self, *args, **kwargs):
        from fdi_bench.detect.registry import DetectorSpecError

        try:
            return method(self, *args, **kwargs)
        except (DetectorFailure, DetectorSpecError):
            raise
        except _READING_ERRORS as exc:
            self.discard()
            why = f"its process sent a reply the harness cannot read ({type(exc).__name__})"
            raise DetectorFailure("protocol", why) from None

    return checked


# This process's contestants' compiles: [said so on stderr, seconds of requests that
# compiled]. The first run after an install or an edit compiles for a minute or more.
_COMPILED = [False, 0.0]


def _compiling_noticed(target: str | None) -> None:
    import multiprocessing

    # Said by the command's own process (a worker compiles the same kernels meanwhile).
    if _COMPILED[0] or not sys.stderr or multiprocessing.parent_process() is not None:
        return
    _COMPILED[0] = True
    who = (target or "").rpartition(":")[2] or "a contestant"
    print(f"fdi-bench: compiling numba kernels ({who} first): the first run after an "
          "install or an edit of a kernel; they are cached on disk after", file=sys.stderr,
          flush=True)  # fmt: skip


def compile_seconds() -> float:
    """Wall seconds this process's contestant requests took while they compiled."""
    return _COMPILED[1]


def _ended(code) -> str:
    if code is None:
        return "its process stopped answering"
    if code is not None and code < 0 and -code in _LIMIT_SIGNALS:
        return f"its process reached its {_LIMIT_SIGNALS[-code].replace('-', ' ')}"
    if code < 0:
        try:
            return f"its process was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"its process was killed by signal {-code}"
    if code == containment.FAILED_EXIT:
        return (
            "its sandbox could not be set up (the machine refused a step; its stderr says which)"
        )
    return f"its process ended with exit code {code}"


class Sandbox:
    """A contestant process for one detector (or, with ``target=None``, for listing)."""

    def __init__(
        self, target: str | None = None, params: dict | None = None, kind: str = "detector"
    ):
        self.target, self.params, self.kind = target, dict(params or {}), kind
        self._proc = None
        self._conn = None
        self.description: dict | None = None
        self.failure: DetectorFailure | None = None  # its warm-up already failed
        self._out: _ScoresBlock | None = None  # where it writes its scores
        # A request sent without waiting, whose answer is still to be read: ("load", warm)
        # (with the warm-up run after it, or not), ("checks",) or ("entries", module).
        self._pending: tuple | None = None
        self._compile_left = COMPILE_BUDGET  # what its processes may still claim

    # process life ------------------------------------------------------------------

    _spawned = 0
    _token = 0

    def _spawn(self) -> None:
        Sandbox._spawned += 1
        self._token = Sandbox._spawned  # which process has which record buffer mapped
        ctx = context()
        mine, theirs = ctx.Pipe(duplex=True)
        named = not transport.SEAL_RECORDS  # its records and scores: named blocks in /dev/shm
        self._proc = start_process(ctx, _serve, (theirs, self.target, self.kind, named),
                                   "fdi-bench-contestant")  # fmt: skip
        theirs.close()
        self._conn = mine

    def _start(self, limit: float | None) -> None:
        self._spawn()
        if self.target is not None:
            header = self._ask(
                ("load", self.target, self.params, self.kind), limit, " while loading"
            )
            self._loaded(header)

    def _loaded(self, header: dict) -> None:
        """The answer to the load request: what the contestant says about itself, or the
        process is discarded and the failure raised."""
        if "spec_error" not in header and not header.get("status"):
            self.description = header
            return
        self.discard()
        if "spec_error" in header:
            from fdi_bench.detect.registry import DetectorSpecError

            raise DetectorSpecError(str(header["spec_error"])[:_REASON_CHARS])
        raise DetectorFailure("failed-to-load", str(header.get("reason", ""))[:_REASON_CHARS])

    def _alive(self) -> bool:
        return self._proc is not None and self._proc.is_alive()

    def discard(self) -> None:
        """Kill the contestant process and everything it started: its outer process is
        asked first (a subreaper, it kills what its inner one left, a ``setsid`` daemon
        included), then its group and its cgroups are killed."""
        proc, conn = self._proc, self._conn
        self._proc = self._conn = None
        self._pending = None
        self._drop_block()
        if proc is None:
            return
        groups = containment.cgroups_of(proc.pid)
        if proc.is_alive():
            try:
                os.kill(proc.pid, signal.SIGTERM)
                proc.join(1.0)
            except OSError:
                pass
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except OSError:  # not yet its own group, or already gone
            pass
        proc.kill()
        proc.join(5)
        conn.close()
        containment.remove_cgroup(groups)

    def close(self) -> None:
        """Ask the process to quit; kill it (and what it started) if it does not."""
        if self._proc is None:
            return
        try:
            self._conn.send(("quit",))
            self._proc.join(1.0)
        except OSError:
            pass
        self.discard()

    # requests ----------------------------------------------------------------------

    def _crashed(self, what: str) -> DetectorFailure:
        """The failure of a process that is gone (or stopped answering); it is discarded.
        One that a resource limit ended has the status that names the limit."""
        self._proc.join(2)
        code = self._proc.exitcode
        lim = self._limits()
        reached = containment.limit_reached(self._cgroups(), lim)
        self.discard()
        if code is not None and code < 0 and -code in _LIMIT_SIGNALS:
            amount = (f"{lim.cpu_seconds} CPU seconds" if -code == signal.SIGXCPU
                      else f"a {(lim.file_size or 0) / 2**20:g} MiB file")  # fmt: skip
            return DetectorFailure(_LIMIT_SIGNALS[-code], f"{_ended(code)} ({amount}){what}")
        if reached is not None:
            status, why = reached
            return DetectorFailure(status, f"{why}{what}")
        return DetectorFailure("crashed", f"{_ended(code)}{what}")

    def _limits(self) -> containment.Limits:
        return containment.Limits.from_env(os.environ.get(containment.LIMITS_ENV))

    def _cgroups(self) -> list[str]:
        """The cgroups its process made for itself (named by its pid), if any."""
        return containment.cgroups_of(self._proc.pid) if self._proc is not None else []

    def _header(self, limit: float | None, what: str) -> dict:
        """The reply to the last request, within ``limit`` seconds, and up to
        :data:`COMPILE_ALLOWANCE` more once the contestant says it compiles a kernel (what
        its process used of :data:`COMPILE_BUDGET` is taken from it)."""
        start = time.monotonic()
        end = None if limit is None else start + limit
        compiling, more = False, 0.0
        try:
            while True:
                wait = None if end is None else max(0.0, end - time.monotonic())
                if not self._conn.poll(wait):
                    self.discard()
                    also = f" (+{round(more, 1):g} s as it compiled)" if more else ""
                    raise DetectorFailure(
                        "timeout", f"ran longer than the {limit:g} s limit{also}{what}"
                    )
                header = self._reply(what)
                if header is None:  # it compiles: once per request, within its budget
                    if end is not None and not compiling:
                        more = min(COMPILE_ALLOWANCE, self._compile_left)
                        end += more
                    if not compiling:
                        _compiling_noticed(self.target)
                    compiling = True
                    continue
                return header
        finally:
            if compiling:
                _COMPILED[1] += time.monotonic() - start
            if end is not None and more:
                used = time.monotonic() - (start + limit)
                self._compile_left = max(0.0, self._compile_left - max(0.0, min(used, more)))

    def _reply(self, what: str) -> dict | None:
        """The next message of the contestant's process: its reply, or None for a notice
        that it compiles. A malformed one discards the process (status ``protocol``)."""
        try:
            raw = self._conn.recv_bytes(_HEADER_BYTES)
        except EOFError:
            raise self._crashed(what) from None
        except OSError as exc:
            if exc.args != ("bad message length",):
                raise self._crashed(what) from None
            self.discard()
            why = f"its process sent a reply over {_HEADER_BYTES >> 20} MiB{what}"
            raise DetectorFailure("protocol", why) from None
        if raw == _COMPILING:
            return None
        header, why = parse_reply(raw)
        if header is None:
            self.discard()
            raise DetectorFailure("protocol", f"its process sent {why}{what}")
        return header

    def _send(self, msg: tuple, block: _SharedArrays | _ScoresBlock | None = None) -> None:
        """Send a request, and after it the descriptor of the memory file it names where
        the process has none yet (a scores block's is closed here at once)."""
        if block is None:
            self._conn.send(msg)
            return
        fd = block.handle_for(self._token)
        desc = block.request(fd >= 0)
        self._conn.send(tuple(desc if a is block.descriptor else a for a in msg))
        if fd >= 0:
            reduction.send_handle(self._conn, fd, self._proc.pid)
            block.handed(self._token)

    def _ask(self, msg: tuple, limit: float | None, what: str = "",
             block: _SharedArrays | _ScoresBlock | None = None) -> dict:  # fmt: skip
        try:
            self._send(msg, block)
        except OSError:
            raise self._crashed(what) from None
        return self._header(limit, what)

    def begin_load(self, record: SharedRecord | None = None) -> bool:
        """Start the process and send it the load request, and with ``record`` (the public
        check record, kept mapped until :meth:`load` returns) the warm-up run, without
        waiting: contestants begun one after the other load at the same time, and
        :meth:`load` reads the answers. False (nothing sent) if it is up or has failed."""
        if self.target is None or self.failure is not None or self._alive():
            return False
        self.discard()
        self._spawn()
        warm = record is not None and self.kind != "evaluator"
        try:
            self._conn.send(("load", self.target, self.params, self.kind))
            if warm:
                self._send(("run", record.descriptor), record)
        except OSError:
            pass  # a process gone already: reading the answer says so
        self._pending = ("load", warm)
        return True

    def _finish_load(self, limit: float | None) -> None:
        warm = self._pending[1]
        self._pending = None
        self._loaded(self._header(limit_for_loading(limit), " while loading"))
        if not warm:
            self._warm_up(limit)
            return
        try:  # the warm-up run's answer, as _warm_up reads it
            self._header(limit, " (on the check record)")
        except DetectorFailure as exc:
            self.failure = exc
            raise

    def _ready(self, limit: float | None) -> None:
        if self._pending and self._pending[0] == "load":
            self._finish_load(limit)
            return
        if self.failure is not None:
            raise self.failure
        if not self._alive():
            self.discard()
            self._start(limit_for_loading(limit))
            self._warm_up(limit)

    def _warm_up(self, limit: float | None) -> None:
        """A first run on the public check record: its kernels compile (or load from the
        disk cache) here, so that compile time stays out of the timed runs. One that runs
        past the limit or kills its process there is not tried again."""
        if self.kind == "evaluator":
            try:  # its kernels may compile here: the loading allowance, not one trace's
                header = self._ask(("warm",), limit_for_loading(limit), " (on the check scores)")
            except DetectorFailure as exc:
                self.failure = exc
                raise
            if header.get("ok") is not True:
                self.failure = self._failed(header, " (on the check scores)")
                raise self.failure
            return
        from fdi_bench.detect.checks import check_trace

        with SharedRecord.of_trace(check_trace(False)) as record:
            try:
                self._ask(("run", record.descriptor), limit, " (on the check record)", record)
            except DetectorFailure as exc:
                self.failure = exc
                raise

    def _failed(self, header: dict, what: str = ""):
        """The failure a reply reports; one that came as its process reached a limit of its
        cgroup (a fork refused past its processes, say) is named by that limit, and the
        process is ended with everything it started."""
        reached = containment.limit_reached(self._cgroups(), self._limits())
        if reached is not None:
            self.discard()
            status, why = reached
            return DetectorFailure(status, f"{why}{what}")
        status = header.get("status")
        if not (isinstance(status, str) and status in _STATUSES):  # not the serving loop's
            self.discard()
            return DetectorFailure(
                "protocol", f"its process sent a reply with neither a result nor a status{what}"
            )
        if status in ("process-limit", "memory-limit"):
            # What it started holds the limit (at the seccomp level a normal user's
            # processes share one count): gone at once, not when the run ends.
            self.discard()
        return DetectorFailure(status, f"{str(header.get('reason', ''))[:_REASON_CHARS]}{what}")

    @_replies_checked
    def load(self, limit: float | None = None) -> dict:
        """Start the process and load the detector: what it says about itself."""
        self._ready(limit)
        return dict(self.description or {})

    @_replies_checked
    def run(self, record: SharedRecord, limit: float | None = None, resume: bool = False):
        """Scores (n, channels) as float64, estimates and microseconds per sample on
        ``record`` (its plant's channels)
        (with ``resume``: the next piece of the record the last call scored).

        Raises
        ------
        DetectorFailure
            If the detector raises, exits, crashes, runs past ``limit`` seconds, or returns
            scores of the wrong shape or with NaN/inf.
        """
        if resume and not self._alive():  # a new process has nothing to continue
            raise self.failure or DetectorFailure("crashed", "its process ended mid-record")
        self._ready(limit)
        t0 = time.perf_counter()
        try:
            header = self._ask(("run", record.descriptor, bool(resume)), limit, "", record)
            wall = time.perf_counter() - t0
        finally:
            tampered = not record.intact()
        if tampered:
            self.discard()  # with whatever it left running
            raise DetectorFailure("error", "wrote into the shared measurements")
        if "shape" not in header:
            raise self._failed(header)
        n, k = record.n, record.channels
        shape, names = header.get("shape"), header.get("names")
        if not (
            isinstance(shape, list)
            and len(shape) == 2
            and all(isinstance(x, int) and not isinstance(x, bool) for x in shape)
        ):  # the serving loop sends the shape of a real array: a forged reply
            self.discard()
            raise DetectorFailure(
                "protocol", f"its process sent a shape that is not two integers: {shape!s:.40}"
            )
        if shape[0] != n or not k <= shape[1] <= MAX_COLUMNS:
            raise DetectorFailure("wrong-shape", f"returned {tuple(shape)}, expected ({n}, >={k})")
        scores, columns, bad = self._collect(n, shape[1], k, limit)
        if bad >= 0:
            raise DetectorFailure(
                "non-finite", f"NaN or inf in the scores, first at t = {record.time[bad]:.4f} s"
            )
        names = [x for x in names if isinstance(x, str)] if isinstance(names, list) else []
        est = {nm: columns[i] for i, nm in enumerate(names[k : shape[1]])}
        return scores, est, wall / max(n, 1) * 1e6

    @_replies_checked
    def calibrate(
        self, block: SharedScores, dt: float, piece: int | None, limit: float | None = None
    ) -> dict[str, np.ndarray]:
        """Calibrate the evaluator on ``block``'s records: its fitted state as arrays (the
        store's format for a fit), checked to be finite numbers with one level per
        channel (the records' columns).

        Raises
        ------
        DetectorFailure
            If it raises, exits, crashes, runs past ``limit``, writes into the scores or
            returns a state that is not one.
        """
        self._ready(limit)
        try:
            header = self._ask(("calibrate", block.descriptor, float(dt), piece), limit,
                               " in calibrate()", block)  # fmt: skip
        finally:
            tampered = not block.intact()
        if tampered:
            self.discard()
            raise DetectorFailure("error", "wrote into the shared calibration scores")
        if "fitted" not in header:
            raise self._failed(header, " in calibrate()")
        return _fitted_state(header, block.width)

    @_replies_checked
    def evaluate(self, state: dict[str, np.ndarray], block: SharedScores,
                 limit: float | None = None, stream: str | None = None,
                 resume: bool = False) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """Alarms (n, k) bool and statistic (n, k) of the fitted evaluator on ``block``'s
        one record, or (``resume``) on the next piece of the record ``stream`` begun by an
        earlier call with that name, from the state its last piece left (raises
        DetectorFailure as :meth:`calibrate` does; a process replaced in between has no
        state to resume: a failure)."""
        if resume and not self._alive():  # a new process has nothing to continue
            raise self.failure or DetectorFailure("crashed", "its process ended mid-record")
        self._ready(limit)
        fitted = {
            "state": {k: {"shape": list(v.shape), "data": v.ravel().tolist()}
                      for k, v in state.items() if k != "calibration_"},
            "calibration": json.loads(str(state["calibration_"])),
        }  # fmt: skip
        try:
            msg = ("evaluate", fitted, block.descriptor, stream, bool(resume))
            header = self._ask(msg, limit, "", block)
        finally:
            tampered = not block.intact()
        if tampered:
            self.discard()
            raise DetectorFailure("error", "wrote into the shared scores")
        n, k = block.n, block.width
        if header.get("shape") != [n, 2 * k]:
            raise (
                self._failed(header)
                if "shape" not in header
                else DetectorFailure(
                    "wrong-shape",
                    f"returned {header.get('shape')!s:.40}, expected [{n}, {2 * k}]",
                )
            )
        alarms, stat, _ = self._collect(n, 2 * k, k, limit)
        stat = stat.T
        if not np.all((alarms == 0.0) | (alarms == 1.0)):
            raise DetectorFailure("wrong-type", "alarms that are not booleans")
        if not np.all(np.isfinite(stat)):
            raise DetectorFailure("non-finite", "NaN or inf in the statistic")
        return alarms.astype(np.bool_), stat

    def _collect(self, n: int, k: int, m: int, limit: float | None):
        """The (n, k) values just computed, copied out of a block made here (never a
        pickle): the first ``m`` columns as an (n, m) array, the others as the rows of a
        (k - m, n) array, and the first row whose first ``m`` are not all finite (-1:
        none). The block is kept for the next record while it is large enough."""
        if self._out is None or self._out.size < n * k * 8:
            self._drop_block()
            self._out = _ScoresBlock(n * k * 8)
        block = self._out
        try:
            header = self._ask(
                ("put", block.descriptor), None if limit is None else max(limit, 10.0), "", block
            )
        finally:
            block.sent()  # sent, or the process is gone: either way, closed here
        if header.get("ok") is not True:
            raise self._failed(header)
        view = np.ndarray((n, k), np.float64, buffer=block.buf)
        first, rest = np.empty((n, m)), np.empty((k - m, n))
        bad = _unpack(view, first, rest)
        del view
        return first, rest, bad

    def _drop_block(self) -> None:
        if self._out is not None:
            self._out.close()
            self._out = None

    def begin_checks(self) -> None:
        """Ask for the conformance checks without waiting (:meth:`checks` reads the
        answer), so that several contestants run theirs at once."""
        if self._alive() and self._pending is None:
            try:
                self._conn.send(("checks",))
                self._pending = ("checks",)
            except OSError:
                pass

    @_replies_checked
    def checks(self, limit: float | None = None) -> list[tuple[str, str]]:
        """The conformance checks that fail, as (name, message)."""
        if self._pending == ("checks",):
            self._pending = None
            header = self._header(limit, " in the conformance checks")
        else:
            self._ready(limit)
            header = self._ask(("checks",), limit, " in the conformance checks")
        failed = header.get("failed")
        if not isinstance(failed, list):
            raise self._failed(header, " in the conformance checks")
        return [(str(f[0]), str(f[1])) for f in failed if isinstance(f, list) and len(f) == 2]

    def begin_entries(self, module: str | None) -> None:
        """Start the process and ask for ``module``'s entries without waiting
        (:meth:`entries` with the same module reads them)."""
        self.discard()
        self._spawn()
        try:
            self._conn.send(("entries", module, self.kind))
        except OSError:
            pass
        self._pending = ("entries", module)

    @_replies_checked
    def entries(self, module: str | None, limit: float | None = None) -> list[dict]:
        """Registry entries of one built-in module (or of the entry points; for an
        evaluator sandbox, those of the evaluators)."""
        sent, self._pending = self._pending, None
        if sent == ("entries", module) and self._alive():
            header = self._header(limit, " while importing")
        else:
            if not self._alive():
                self.discard()
                self._start(limit)
            header = self._ask(("entries", module, self.kind), limit, " while importing")
        found = header.get("entries")
        if not isinstance(found, list):
            raise self._failed(header, " while importing")
        return [e for e in found if isinstance(e, dict)]


@njit(cache=True)
def _unpack(values, first, rest):
    """Copy (n, k) ``values`` into ``first`` (n, m) and the rows of ``rest`` (k - m, n) in
    one pass over the block (three strided copies cost three); the first row whose first
    ``m`` values are not all finite, or -1."""
    bad = -1
    m = first.shape[1]
    for i in range(values.shape[0]):
        finite = True
        for j in range(m):
            a = values[i, j]
            first[i, j] = a
            finite = finite and math.isfinite(a)
        if bad < 0 and not finite:
            bad = i
        for j in range(rest.shape[0]):
            rest[j, i] = values[i, m + j]
    return bad


# -- one process per contestant, per harness process -------------------------------------

_SANDBOXES: dict[tuple[int, str], Sandbox] = {}
_FINALIZER = None


def sandbox_for(c: Contestant) -> Sandbox:
    """This process's sandbox for ``c`` (started on first use)."""
    global _FINALIZER
    key = (os.getpid(), c.key)
    box = _SANDBOXES.get(key)
    if box is None:
        box = _SANDBOXES[key] = Sandbox(c.target, dict(c.params), c.kind)
        if _FINALIZER is None:
            # Before multiprocessing joins its children at exit: a contestant that
            # ignores SIGTERM must not hold the exit up.
            _FINALIZER = util.Finalize(None, close_all, exitpriority=10)
    return box


_BEGUN_ON: list = []  # the check record the loads begun here warm up on, kept mapped


def begin_loading(contestants) -> None:
    """Begin each contestant's load and warm-up run on the check record in this process,
    without waiting (:meth:`Sandbox.begin_load`): a pool worker that does so as it starts
    has them ready for its first task, whose first run reads the answers. (The check
    record's simulation loads the closed loop's kernel here too.)"""
    from fdi_bench.detect.checks import check_trace

    record = SharedRecord.of_trace(check_trace(False), reuse=False)
    _BEGUN_ON.append(record)
    for c in contestants:
        sandbox_for(c).begin_load(record)


def contestants_cpu() -> float:
    """CPU seconds used so far by this process's live contestant processes (user + system,
    read from ``/proc``; 0 where it cannot be read). For ``--profile``."""
    total = 0.0
    for (pid, _), box in list(_SANDBOXES.items()):
        proc = box._proc if pid == os.getpid() else None
        if proc is None or proc.pid is None:
            continue
        # Its outer process and the inner one that serves (and what they reaped).
        for p in (proc.pid, *children_of(proc.pid)):
            try:
                fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
                total += sum(int(f) for f in fields[11:15]) / _CLOCK_TICKS
            except (OSError, IndexError, ValueError):
                continue
    return total


_CLOCK_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


_REPORTED = {"sandbox": "process", "files": "open"}  # what a contestant that said nothing had


def sandbox_reports(key: str) -> set[str]:
    """What this process's contestant processes said of their containment when they
    loaded: ``"sandbox"``, the level each reached; ``"files"``, whether Landlock confined
    its files (``landlock``) or not (``open``)."""
    return {str(box.description.get(key, _REPORTED[key]))
            for (pid, _), box in list(_SANDBOXES.items())
            if pid == os.getpid() and box.description}  # fmt: skip


def close_all() -> None:
    """End every contestant process this process started."""
    for key in [k for k in _SANDBOXES if k[0] == os.getpid()]:
        _SANDBOXES.pop(key).close()
    for key in [k for k in _SANDBOXES if k[0] != os.getpid()]:
        _SANDBOXES.pop(key)  # inherited entries of a parent: not ours to close
    containment.sweep_cgroups()  # those of contestants killed with a worker
    containment.sweep_private_dirs()


_FITTED_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,62}_$")


def _fitted_state(header: dict, channels: int) -> dict[str, np.ndarray]:
    """A plug-in evaluator's reply to ``calibrate`` on records of ``channels`` columns as
    a fit record, or DetectorFailure."""

    def bad(why: str) -> DetectorFailure:
        return DetectorFailure("wrong-type", f"its fitted state: {why}"[:_REASON_CHARS])

    fitted, calibration = header.get("fitted"), header.get("calibration")
    if not isinstance(fitted, dict) or not isinstance(calibration, dict):
        raise bad("not an object")
    state: dict[str, np.ndarray] = {}
    for name, v in fitted.items():
        if not isinstance(name, str) or not _FITTED_NAME.match(name):
            raise bad(f"attribute name {name!r:.40}")
        shape = v.get("shape") if isinstance(v, dict) else None
        data = v.get("data") if isinstance(v, dict) else None
        if (
            not isinstance(shape, list)
            or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in shape)
            or not isinstance(data, list)
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in data)
            or math.prod(shape) != len(data)
        ):
            raise bad(f"{name} is not an array of numbers")
        a = np.asarray(data, dtype=np.float64).reshape(shape)
        if np.isnan(a).any():
            raise bad(f"{name} holds NaN")
        state[name] = a
    thr = state.get("thresholds_")
    if thr is None or thr.shape != (channels,):
        raise bad(f"thresholds_ must hold one level per channel ({channels})")
    if "dt_" not in state or state["dt_"].shape != ():
        raise bad("no dt_")
    state["calibration_"] = np.array(json.dumps(calibration))
    return state


def limit_for_loading(limit: float | None) -> float | None:
    """Time allowed to import, build and warm up a detector (kernels may compile)."""
    return None if limit is None else max(60.0, 20 * limit)
