"""Where contestant code runs: a process of its own that sees measurements only.

Detector code (plug-ins and built-ins alike) never runs in a process that holds a trace.
Each contestant gets its own process, so that one cannot patch another's code. The
harness side (:class:`Sandbox`) puts a record's measurement arrays in shared memory,
which the contestant process maps read-only, and asks it to run the detector through the
base class's batch path (``Detector.run``, never an override). The contestant process
has no trace, scenario, truth array or record store; a record's ``source`` is opaque.

Replies come back as JSON, and scores as float64 written into a shared block the harness
made for them, never as pickles (unpickling runs code), so nothing a contestant sends can
execute in the harness. On Linux a record is written into a sealed memory file
(``memfd_create`` with ``F_SEAL_FUTURE_WRITE``, Linux 5.1 on; else one file per record
with ``F_SEAL_WRITE``), passed to the contestant as a file descriptor: the kernel refuses
every write to it by any other process, whatever route it takes (reopening it through
``/proc``, mapping it writable, ``mprotect``, truncating it); the harness writes the next
record through the one writable mapping it made before the seal, and each contestant
keeps its read-only mapping from record to record. Elsewhere it is a named shared-memory
block, compared with the harness's own arrays after each run (a contestant runs as the same
user and could reopen the block by name): one that wrote into it is marked and the record
restored before the next contestant reads it.
The harness ends a contestant process when it runs past the time limit (no cooperation
needed), starts a new one when it dies, and kills it with everything it started (threads,
subprocesses) at the end of the run. Output a contestant prints goes to stderr.
"""

from __future__ import annotations

import errno
import functools
import hashlib
import inspect
import json
import math
import mmap
import os
import re
import signal
import sys
import threading
import time
from multiprocessing import reduction, shared_memory, util
from pathlib import Path

import numpy as np
from numba import njit

from fdi_bench.bench import containment
from fdi_bench.bench.entrants import Contestant, DetectorFailure
from fdi_bench.detect.measurements import OPAQUE_SOURCE
from fdi_bench.scale.processes import context, start_process, watch_parent

__all__ = [
    "SharedRecord",
    "SharedScores",
    "Sandbox",
    "sandbox_for",
    "begin_loading",
    "contestants_cpu",
    "close_all",
    "OPAQUE_SOURCE",
]

MAX_COLUMNS = 64
_HEADER_BYTES = 1 << 20
_REASON_CHARS = 600
_STATUSES = {"error", "exited", "wrong-shape", "wrong-type", "failed-to-load", "memory-limit",
             "process-limit", "file-size-limit"}  # fmt: skip
# A contestant killed by a resource limit's signal: the status that names the limit.
_LIMIT_SIGNALS = {signal.SIGXCPU: "cpu-limit", signal.SIGXFSZ: "file-size-limit"}


def _block(nbytes: int) -> shared_memory.SharedMemory:
    """A new shared-memory block of ``nbytes``, its pages reserved (ENOSPC now, rather
    than SIGBUS on a full /dev/shm later)."""
    shm = shared_memory.SharedMemory(create=True, size=max(nbytes, 8))
    fd = getattr(shm, "_fd", -1)
    if fd >= 0 and hasattr(os, "posix_fallocate"):
        try:
            os.posix_fallocate(fd, 0, shm.size)
        except OSError:
            _release(shm)
            raise
    return shm


try:
    import fcntl

    _SEALS = fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_GROW | fcntl.F_SEAL_WRITE | fcntl.F_SEAL_SEAL
except (ImportError, AttributeError):  # pragma: no cover - not Linux
    fcntl, _SEALS = None, 0


def _sealing_works() -> bool:
    """Whether this system makes and seals memory files (Linux; a container's syscall
    filter may still refuse them): one :func:`_sealed_file` made and dropped."""
    if _SEALS == 0 or not hasattr(os, "memfd_create") or not hasattr(os, "MFD_ALLOW_SEALING"):
        return False
    try:
        os.close(_sealed_file(8, lambda buf: None))
    except OSError:
        return False
    return True


def _sealed_file(size: int, fill) -> int:
    """A memory file of ``size`` bytes, ``fill(buffer)`` written into it, then sealed: no
    process can write, shrink or grow it from then on. Its descriptor."""
    fd = os.memfd_create("fdi-bench-record", os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING)
    try:
        os.posix_fallocate(fd, 0, size)  # ENOSPC now rather than SIGBUS later
        with mmap.mmap(fd, size) as buf:
            fill(buf)
        # Refused (EBUSY) while a writable mapping of it is left anywhere.
        fcntl.fcntl(fd, fcntl.F_ADD_SEALS, _SEALS)
        if fcntl.fcntl(fd, fcntl.F_GET_SEALS) & _SEALS != _SEALS:
            raise OSError("the shared record could not be sealed")
    except BaseException:
        os.close(fd)
        raise
    return fd


# Records as sealed memory files (Linux); else named blocks checked after each request.
SEAL_RECORDS = _sealing_works()

# F_SEAL_FUTURE_WRITE (Linux 5.1): no new writable mapping and no write(2), from any
# process; the one writable mapping made before the seal keeps working. Python's fcntl
# names it from 3.12 on.
_FUTURE_WRITE = getattr(fcntl, "F_SEAL_FUTURE_WRITE", 0x10) if fcntl is not None else 0
_BUFFER_SEALS = (
    _FUTURE_WRITE | fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_GROW | fcntl.F_SEAL_SEAL
    if fcntl is not None
    else 0
)
_BUFFER_GRAIN = 1 << 20  # buffer sizes in whole MiB: records of nearby lengths share one


class _RecordBuffer:
    """A memory file that this process writes records into, one after another, sealed
    with ``F_SEAL_FUTURE_WRITE`` (and against shrinking and growing): only the writable
    mapping made here before the seal can change it, so a contestant maps it read-only
    once, with the first request that reads it, and keeps that mapping for the next
    records. A new memory file per record cost its pages' faults twice per record (here
    as it was filled, in each contestant as it read it), several times the copy itself."""

    _made = 0

    def __init__(self, size: int):
        _RecordBuffer._made += 1
        self.id = f"{os.getpid()}-{_RecordBuffer._made}"
        self.size = size
        self.busy = False
        self.handed: set[int] = set()  # the contestant processes (tokens) that map it
        self.buf = None
        self.fd = os.memfd_create("fdi-bench-records", os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING)
        try:
            os.posix_fallocate(self.fd, 0, size)  # ENOSPC now rather than SIGBUS later
            self.buf = mmap.mmap(self.fd, size)
            fcntl.fcntl(self.fd, fcntl.F_ADD_SEALS, _BUFFER_SEALS)
            if fcntl.fcntl(self.fd, fcntl.F_GET_SEALS) & _BUFFER_SEALS != _BUFFER_SEALS:
                raise OSError("the record buffer could not be sealed")
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        if self.buf is not None:
            self.buf.close()
            self.buf = None
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def _buffers_work() -> bool:
    """Whether this kernel keeps a record buffer's seal: once sealed, mapping it writable
    again must be refused (a kernel without ``F_SEAL_FUTURE_WRITE`` refuses the seal)."""
    if not SEAL_RECORDS:
        return False
    try:
        b = _RecordBuffer(mmap.PAGESIZE)
    except OSError:
        return False
    try:
        mmap.mmap(b.fd, b.size).close()
    except OSError:
        return True  # refused, as it must be
    finally:
        b.close()
    return False


# Records written into kept, sealed buffers (Linux 5.1 on), else one sealed file each.
REUSE_RECORDS = _buffers_work()
_BUFFERS: list[_RecordBuffer] = []  # this process's record buffers
_BUFFERS_LOCK = threading.Lock()


def _take_buffer(nbytes: int) -> _RecordBuffer:
    """The smallest free record buffer of at least ``nbytes``, or a new one (then the
    free ones too small for it are dropped)."""
    with _BUFFERS_LOCK:
        free = [b for b in _BUFFERS if not b.busy and b.size >= nbytes]
        if free:
            b = min(free, key=lambda b: b.size)
        else:
            for old in [b for b in _BUFFERS if not b.busy]:
                _BUFFERS.remove(old)
                old.close()
            b = _RecordBuffer(-(-max(nbytes, 8) // _BUFFER_GRAIN) * _BUFFER_GRAIN)
            _BUFFERS.append(b)
        b.busy = True
        return b


def _give_back(b: _RecordBuffer) -> None:
    with _BUFFERS_LOCK:
        b.busy = False


def _live_buffers() -> list[str]:
    """The ids of this process's record buffers: a contestant drops its mappings of
    any other."""
    with _BUFFERS_LOCK:
        return [b.id for b in _BUFFERS]


def _release(shm: shared_memory.SharedMemory) -> None:
    shm.close()
    try:
        shm.unlink()
    except FileNotFoundError:
        pass


def _map(fd: int, size: int, writable: bool = False):
    """``fd`` mapped shared, read-only or writable, its pages faulted in once; the
    descriptor is closed."""
    try:
        prot = mmap.PROT_READ | (mmap.PROT_WRITE if writable else 0)
        flags = mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0)
        return mmap.mmap(fd, size, flags=flags, prot=prot)
    finally:
        os.close(fd)


def _mapped(name: str, size: int, writable: bool):
    """In a contestant process: a block made by the harness, mapped read-only (inputs) or
    writable (its scores), or None where there is no /dev/shm."""
    path = Path("/dev/shm") / name
    if not path.exists():
        return None
    return _map(os.open(path, os.O_RDWR if writable else os.O_RDONLY), size, writable)


class _SharedArrays:
    """Named float64 arrays in one shared block, mapped read-only by contestants: a kept
    record buffer (``reuse``, :data:`REUSE_RECORDS`), a sealed memory file of their own
    (:data:`SEAL_RECORDS`), or a named block compared with this side's copies after each
    request. Use as a context manager; on exit the memory is released (a buffer is free
    for the next record)."""

    fd = -1  # the sealed file's descriptor, sent with each request that reads it
    _shm = None
    _buffer: _RecordBuffer | None = None  # or the kept buffer it is written into

    def _share(self, arrays: dict[str, np.ndarray], reuse: bool = False) -> None:
        arrays = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in arrays.items()}
        layout, offset = [], 0
        for name, a in arrays.items():
            layout.append([name, offset, list(a.shape)])
            offset += a.nbytes
        self._arrays, self._layout = arrays, layout
        if reuse and REUSE_RECORDS and SEAL_RECORDS:
            self._buffer = _take_buffer(offset)
            buf, where = self._buffer.buf, {"buffer": self._buffer.id, "size": self._buffer.size}
        elif SEAL_RECORDS:
            size = max(offset, 8)
            self.fd = _sealed_file(size, self._fill)
            self.descriptor = {"fd": True, "size": size, "layout": layout}
            return
        else:
            self._shm = _block(offset)
            buf, where = self._shm.buf, {"name": self._shm.name, "size": self._shm.size}
        try:
            self._fill(buf)
        except BaseException:
            self.close()
            raise
        self.descriptor = {**where, "layout": layout}

    def _views(self, buf):
        for (_, off, shape), a in zip(self._layout, self._arrays.values(), strict=True):
            yield np.ndarray(shape, np.float64, buffer=buf, offset=off), a

    def _fill(self, buf) -> None:
        for view, a in self._views(buf):
            view[...] = a
            del view

    def handle_for(self, token: int) -> int:
        """The descriptor to send with a request to contestant process ``token`` (-1:
        none, it maps the buffer already)."""
        if self._buffer is not None:
            return -1 if token in self._buffer.handed else self._buffer.fd
        return self.fd

    def request(self, fd_follows: bool) -> dict:
        """The descriptor as a request carries it (with the buffers still live)."""
        if self._buffer is None:
            return self.descriptor
        desc = {**self.descriptor, "live": _live_buffers()}
        if fd_follows:
            desc["fd"] = True
        return desc

    def handed(self, token: int) -> None:
        """Its descriptor went to contestant process ``token`` (which keeps a buffer's
        mapping, and closes a sealed file's once mapped)."""
        if self._buffer is not None:
            self._buffer.handed.add(token)

    def intact(self) -> bool:
        """Whether the shared arrays still equal this side's; if not, they are restored.

        A sealed file or buffer cannot have changed. A named block's mapping is read-only in the
        contestant, but the same user can reopen the block by its name: each request is
        checked, so that the next contestant reads the data. A known limit there: a
        contestant can reopen another run's blocks too (same user), and that run's check
        then fails the contestant it was checking for."""
        if self._shm is None:
            return True
        buf = self._shm.buf
        same = all(_same_bits(view.reshape(-1), a.reshape(-1)) for view, a in self._views(buf))
        if not same:
            self._fill(buf)
        return same

    def close(self) -> None:
        if self._buffer is not None:
            _give_back(self._buffer)
            self._buffer = None
        if self._shm is not None:
            _release(self._shm)
            self._shm = None
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SharedRecord(_SharedArrays):
    """One record's measurement arrays in shared memory, mapped read-only by contestants.

    ``time`` stays here (it names the sample where scores go wrong); contestants get
    their own read-only view.
    """

    def __init__(self, t, angles, inputs, rates, dt: float, model, reuse: bool = True):
        arrays = {"t": t, "angles": angles, "inputs": inputs}
        if rates is not None:
            arrays["rates"] = rates
        self._share(arrays, reuse)
        self.time = self._arrays["t"]
        self.n = int(self.time.shape[0])
        self.descriptor.update(dt=float(dt), model=model.to_dict())

    @classmethod
    def of_trace(cls, trace, reuse: bool = True) -> SharedRecord:
        """The measurements of a simulated trace (never its truth). ``reuse``: written
        into a kept buffer, whose memory the next record overwrites once this one is
        closed; False for the pieces of a long record, which a detector resumes and may
        still hold views of."""
        return cls(
            trace.time,
            trace.measurements,
            trace.inputs,
            trace.gyros,
            trace.dt,
            trace.scenario.model,
            reuse,
        )


class SharedScores(_SharedArrays):
    """Score records (each (n_i, 2)) in shared memory, for an evaluator in a contestant
    process: mapped read-only there, checked intact after each request."""

    def __init__(self, records):
        self._share({f"r{i}": r for i, r in enumerate(records)})
        self.n = int(sum(a.shape[0] for a in self._arrays.values()))


class _ScoresBlock:
    """Where one contestant writes its values for the harness to copy out: on Linux a
    memory file with no name (nothing in /dev/shm to find), sealed against shrinking (a
    truncated block would kill the harness with SIGBUS as it copies), whose descriptor
    goes to that contestant with the first request for it; elsewhere a named block.

    The mappings keep a duplicate descriptor here and in the contestant (Python's
    ``mmap``): no other contestant reaches either, as the harness is not dumpable and each
    contestant sees no other process (:mod:`~fdi_bench.bench.containment`)."""

    _made = 0

    def __init__(self, nbytes: int):
        _ScoresBlock._made += 1
        self.size = max(nbytes, 8)
        self.fd, self._shm, self.buf = -1, None, None
        self.descriptor: dict = {"block": f"{os.getpid()}-{_ScoresBlock._made}"}
        if SEAL_RECORDS:
            self.fd = os.memfd_create("fdi-bench-scores", os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING)
            try:
                os.ftruncate(self.fd, self.size)
                fcntl.fcntl(self.fd, fcntl.F_ADD_SEALS, _SEALS & ~fcntl.F_SEAL_WRITE)
                self.buf = mmap.mmap(self.fd, self.size)
            except BaseException:
                self.close()
                raise
            self.descriptor.update(fd=True, size=self.size)
        else:
            self._shm = _block(nbytes)
            self.buf = self._shm.buf
            self.descriptor.update(name=self._shm.name, size=self._shm.size)

    # What Sandbox._send asks of a block (as of a record): its one contestant gets the
    # descriptor with the first request, and it is closed here once sent.
    def handle_for(self, token: int) -> int:
        return self.fd

    def request(self, fd_follows: bool) -> dict:
        return self.descriptor

    def handed(self, token: int) -> None:
        self.sent()

    def sent(self) -> None:
        """Its descriptor is on its way to the contestant: no other process is to get it."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1
        self.descriptor.pop("fd", None)

    def close(self) -> None:
        self.sent()
        if self._shm is not None:
            self.buf = None
            _release(self._shm)
            self._shm = None
        elif self.buf is not None:
            self.buf.close()
            self.buf = None


# -- the contestant process ------------------------------------------------------------


def _describe(exc: BaseException) -> str:
    try:
        text = f"{type(exc).__name__}: {exc}"
    except Exception:  # a hostile __str__
        text = type(exc).__name__
    return text[:_REASON_CHARS]


_MAPPED: dict[str, mmap.mmap] = {}  # a contestant's read-only mappings of record buffers


def _mapped_buffer(desc: dict):
    """A record buffer, mapped read-only with the first request that reads it (its
    descriptor then closed) and kept; the mappings of buffers the harness no longer has
    are dropped."""
    live = desc.get("live") or ()
    for old in [k for k in _MAPPED if k not in live]:
        del _MAPPED[old]  # unmapped once no array of it is left
    fd = desc.get("fd")
    if type(fd) is int:
        _MAPPED[desc["buffer"]] = _map(fd, desc["size"])
    buf = _MAPPED.get(desc["buffer"])
    if buf is None:
        raise RuntimeError("the record's buffer never came with a request")
    return buf


def _attach_arrays(desc: dict) -> dict[str, np.ndarray]:
    """The arrays of a shared block (:class:`SharedRecord`, :class:`SharedScores`),
    mapped read-only: a kept record buffer, the sealed file whose descriptor came with
    the request (then closed), or a block by name."""
    fd = desc.get("fd")
    if "buffer" in desc:
        buf = _mapped_buffer(desc)
    elif type(fd) is int:
        buf = _map(fd, desc["size"])
    else:
        buf = _mapped(desc["name"], desc["size"], writable=False)
    if buf is not None:
        arrays = {
            name: np.ndarray(shape, np.float64, buffer=buf, offset=off)
            for name, off, shape in desc["layout"]
        }
    else:  # pragma: no cover - no /dev/shm: private read-only copies
        shm = shared_memory.SharedMemory(name=desc["name"])
        arrays = {}
        for name, off, shape in desc["layout"]:
            a = np.ndarray(shape, np.float64, buffer=shm.buf, offset=off).copy()
            a.flags.writeable = False
            arrays[name] = a
        shm.close()
    return arrays


def _attach(desc: dict):
    """The record's arrays, mapped read-only, as Measurements with an opaque source."""
    from fdi_bench.detect.measurements import Measurements
    from fdi_bench.sim.plant import PlantParams

    arrays = _attach_arrays(desc)
    return Measurements(
        t=arrays["t"],
        angles=arrays["angles"],
        inputs=arrays["inputs"],
        dt=desc["dt"],
        model=PlantParams(**desc["model"]),
        rates=arrays.get("rates"),
        source=OPAQUE_SOURCE,
    )


def _attach_scores(desc: dict) -> list[np.ndarray]:
    """The score records of a :class:`SharedScores`, mapped read-only, in order."""
    return list(_attach_arrays(desc).values())


def source_hash(cls) -> str:
    """Hash of the source file that defines ``cls`` ("" if there is none)."""
    try:
        path = inspect.getsourcefile(cls)
        data = Path(path).read_bytes() if path else b""
    except (OSError, TypeError):
        data = b""
    return hashlib.sha256(data).hexdigest()[:24] if data else ""


def _load(state: dict, target: str, params: dict, kind: str = "detector") -> dict:
    from fdi_bench.detect.registry import DetectorSpecError, PluginLoadError, get_detector

    if kind == "evaluator":
        from fdi_bench.evaluate.registry import get_evaluator as get_detector  # noqa: N813
    try:
        det = get_detector(target, **params)
    except PluginLoadError as exc:
        return {"status": "failed-to-load", "reason": str(exc)[:_REASON_CHARS]}
    except DetectorSpecError as exc:
        return {"spec_error": str(exc)[:_REASON_CHARS]}
    except SystemExit as exc:
        return {"status": "failed-to-load", "reason": f"called sys.exit({exc.code!r})"}
    except BaseException as exc:
        return {"status": "failed-to-load", "reason": _describe(exc)}
    state["det"] = det
    cls = type(det)
    reply = {
        "target": f"{cls.__module__}:{cls.__qualname__}",
        "display_name": str(det.display_name),
        "params_repr": repr(sorted(det.get_params().items())),
        "code": source_hash(cls),
        "sandbox": state.get("sandbox", "process"),
        "files": state.get("files", "open"),
    }
    if kind == "evaluator":
        for name in ("clear", "per_hour"):  # plain numbers or None, checked by the harness
            v = getattr(det, name, None)
            reply[name] = (
                float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None
            )
        reply["level_free"] = getattr(det, "level_free", True) is not False
    return reply


def _run(state: dict, desc: dict, resume: bool = False) -> dict:
    from fdi_bench.detect.detector import Detector

    state.pop("scores", None)
    meas = _attach(desc)
    # The next piece of a long record continues the state the last piece left.
    res = (Detector.resume if resume else Detector.run)(state["det"], meas)
    v = np.asarray(res.values)  # a plain array: a subclass cannot report a false shape
    if v.ndim != 2:
        return {"status": "wrong-shape", "reason": f"returned {v.shape!s:.80}"}
    if not (np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.integer)):
        return {"status": "wrong-type", "reason": f"returned dtype {v.dtype!s:.40}"}
    names = [str(x)[:100] for x in list(res.names)[:MAX_COLUMNS]]
    state["scores"] = np.ascontiguousarray(v, dtype=np.float64)
    return {"shape": list(v.shape), "names": names}


_MAX_FITTED_VALUES = 100_000


def _calibrate(state: dict, desc: dict, dt: float, piece: int | None) -> dict:
    """Calibrate the evaluator (the base class's path) on shared score records; reply
    its fitted attributes as JSON numbers, never as objects."""
    from fdi_bench.evaluate.calibration import CalibrationData
    from fdi_bench.evaluate.evaluator import Evaluator

    ev = state["det"].clone()
    Evaluator.calibrate(ev, CalibrationData(_attach_scores(desc), piece), dt)
    fitted, total = {}, 0
    for name, v in vars(ev).items():
        if not name.endswith("_") or name.startswith("_") or name == "calibration_":
            continue
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            return {"status": "wrong-type", "reason": f"fitted {name} is not numeric"}
        total += a.size
        if total > _MAX_FITTED_VALUES:
            why = f"fitted attributes hold over {_MAX_FITTED_VALUES} values"
            return {"status": "wrong-shape", "reason": why}
        fitted[name] = {"shape": list(a.shape), "data": a.ravel().tolist()}
    try:
        calibration = json.loads(json.dumps(ev.calibration_, default=float))
    except (TypeError, ValueError):
        return {"status": "wrong-type", "reason": "calibration_ is not a JSON object"}
    return {"fitted": fitted, "calibration": calibration}


def _restored(proto, fitted: dict):
    """A fresh copy of the loaded evaluator with the fitted attributes the harness sent."""
    ev = proto.clone()
    for name, v in fitted["state"].items():
        a = np.asarray(v["data"], dtype=np.float64).reshape(v["shape"])
        setattr(ev, name, float(a) if name == "dt_" else a)
    ev.calibration_ = dict(fitted["calibration"])
    ev._state = None
    return ev


_MAX_STREAMS = 1000  # records resumed in pieces that one evaluator process keeps


def _evaluate(state: dict, fitted: dict, desc: dict, stream: str | None = None,
              resume: bool = False) -> dict:  # fmt: skip
    """Run the fitted evaluator (the base class's path) on one shared score record, or
    (``resume``) on the next piece of the record ``stream`` (the harness's name for it:
    one process may go over several records' pieces in turn), from the state its last
    piece left; its alarms and statistic wait as (n, 4) float64 for ``put``."""
    from fdi_bench.evaluate.evaluator import Evaluator

    state.pop("scores", None)
    (scores,) = _attach_scores(desc)
    running = state.setdefault("running", {})
    if resume:
        if stream not in running:
            return {"status": "error", "reason": "resume() of a record it has not begun"}
        res = Evaluator.resume(running[stream], scores)
    else:
        ev = _restored(state["det"], fitted)
        res = Evaluator.run(ev, scores)
        if stream is not None:
            running.pop(stream, None)
            running[stream] = ev
            while len(running) > _MAX_STREAMS:
                running.pop(next(iter(running)))
    a, g = np.asarray(res.alarms), np.asarray(res.statistic)  # plain: their real shapes
    n = scores.shape[0]
    if a.shape != (n, 2) or g.shape != (n, 2):
        return {"status": "wrong-shape", "reason": f"alarms {a.shape}, statistic {g.shape}"}
    if a.dtype != np.bool_ or not np.issubdtype(g.dtype, np.number):
        return {"status": "wrong-type", "reason": f"alarms {a.dtype}, statistic {g.dtype}"}
    state["scores"] = np.hstack([a.astype(np.float64), g.astype(np.float64)])
    return {"shape": [n, 4]}


def _warm(state: dict) -> dict:
    """An evaluator's first calibration and run, on synthetic scores: its kernels compile
    (or load from the disk cache) here, so that compile time stays out of the timed ones."""
    from fdi_bench.evaluate.checks import DT, _data
    from fdi_bench.evaluate.evaluator import Evaluator

    cal, rec = _data()
    ev = Evaluator.calibrate(state["det"].clone(), [cal[:5000]], DT)
    Evaluator.run(ev, rec[:1000])
    return {"ok": True}


def _put(state: dict, desc: dict) -> dict:
    """Copy the pending scores into the block the harness made for them (kept mapped:
    the harness reuses it for the next record while it is large enough). A memory file
    comes as a descriptor with the first request for it, a named block by its name."""
    block, fd = desc["block"], desc.get("fd")
    if state.get("out", (None,))[0] != block:
        state.pop("out", None)
        if type(fd) is int:
            try:
                buf = mmap.mmap(fd, desc["size"])
            finally:
                os.close(fd)
        else:
            buf = _mapped(desc["name"], desc["size"], writable=True)
            if buf is None:  # pragma: no cover - no /dev/shm
                buf = shared_memory.SharedMemory(name=desc["name"]).buf
        state["out"] = (block, buf)
    elif type(fd) is int:
        os.close(fd)
    v = state.pop("scores")
    np.ndarray(v.shape, np.float64, buffer=state["out"][1])[...] = v
    return {"ok": True}


def _checks(state: dict) -> dict:
    from fdi_bench.detect.checks import run_checks
    from fdi_bench.evaluate.evaluator import Evaluator

    if isinstance(state["det"], Evaluator):
        from fdi_bench.evaluate.checks import run_checks
    results = run_checks(state["det"])
    return {"failed": [[r.name, str(r.message)[:_REASON_CHARS]] for r in results if r.failed]}


def _entries(state: dict, module: str | None, kind: str = "detector") -> dict:
    from fdi_bench.detect import registry

    which = registry.DETECTORS
    if kind == "evaluator":
        from fdi_bench.evaluate.registry import EVALUATORS as which
    if module:
        dropin = module.startswith(which.dropin_package + ".")
        found = registry.module_entries(module, which, "dropin" if dropin else "builtin")
    else:
        found = registry.entry_point_entries(which)
    return {
        "entries": [
            {"name": e.name, "origin": e.origin, "target": e.target, "error": e.error}
            for e in found
        ]
    }


_HANDLERS = {
    "load": _load,
    "run": _run,
    "put": _put,
    "checks": _checks,
    "entries": _entries,
    "calibrate": _calibrate,
    "evaluate": _evaluate,
    "warm": _warm,
}


_COMPILING = b'{"compiling": true}'  # sent before a request's reply, at most once
COMPILE_ALLOWANCE = 60.0  # seconds a request may take beyond its limit while numba compiles
# What a contestant may take beyond its limits over a run (per worker) by saying it
# compiles (any contestant can say so): its first compiles, not a free pass on each record.
COMPILE_BUDGET = 180.0


def _compile_notices(conn) -> dict:
    """Tell the harness, once per request, that a kernel is being compiled (not loaded
    from the disk cache): it then allows :data:`COMPILE_ALLOWANCE` more, so that a short
    ``--timeout`` does not kill a first compile, which would then never be cached."""
    from numba.core import event

    sent = {"sent": False}

    class Notice(event.Listener):
        def on_start(self, ev):
            if not sent["sent"]:
                sent["sent"] = True
                try:
                    conn.send_bytes(_COMPILING)
                except (OSError, ValueError):
                    pass

        def on_end(self, ev):
            pass

    event.register("numba:compile", Notice())
    return sent


def _hidden_dirs() -> list[str]:
    """The harness's folders a contestant must not reach: multiprocessing's socket
    folders (the fork server's listener: whoever connects gets a fork of a trusted process
    that unpickles what it is sent) in the temporary folder."""
    import glob
    import tempfile

    return sorted(set(glob.glob(os.path.join(tempfile.gettempdir(), "pymp-*"))))


def _serve(conn, target: str | None = None, kind: str = "detector", named: bool = False) -> None:
    """The contestant process: contained (:mod:`~fdi_bench.bench.containment`) before any
    of its code is imported, then answer requests until told to quit or orphaned."""
    os.setsid()  # its own process group: the harness kills it with all it started
    os.dup2(2, 1)  # what a contestant prints never reaches the results on stdout
    sys.stdout = sys.stderr
    import multiprocessing

    parent = multiprocessing.parent_process()
    keep = {conn.fileno()}
    if parent is not None and parent.sentinel is not None:
        keep.add(parent.sentinel)
    limits = containment.Limits.from_env(os.environ.get(containment.LIMITS_ENV))
    wanted = os.environ.get(containment.LEVEL_ENV) or "namespaces"
    level = containment.enter(keep, _hidden_dirs(), limits, wanted)  # the inner process
    try:  # before any thread: Landlock holds only in the threads that exist after it
        files = containment.confine_files(target, kind, level, named)
    except OSError as exc:
        containment.abort(exc)
    watch_parent()
    notice = _compile_notices(conn)
    state: dict = {"sandbox": level, "files": files, "limits": limits}
    while True:
        notice["sent"] = False
        try:
            msg = conn.recv()
            for arg in msg[1:]:  # a sealed record's descriptor follows its request
                if isinstance(arg, dict) and arg.get("fd") is True:
                    arg["fd"] = reduction.recv_handle(conn)
        except (EOFError, OSError, RuntimeError):
            break
        if msg[0] == "quit":
            break
        try:
            reply = _HANDLERS[msg[0]](state, *msg[1:])
        except SystemExit as exc:
            reply = {"status": "exited", "reason": f"called sys.exit({exc.code!r})"}
        except MemoryError:
            gib = (state["limits"].memory or 0) / 2**30
            why = f"ran out of memory (its address space is limited to {gib:g} GiB)"
            reply = {"status": "memory-limit", "reason": why}
        except BlockingIOError as exc:  # EAGAIN: a fork or a thread past its limit
            n = state["limits"].processes
            why = f"a new process was refused ({_describe(exc)}): its limit of {n} processes"
            reply = {"status": "process-limit", "reason": why}
        except OSError as exc:
            if exc.errno == errno.EFBIG:  # Python ignores SIGXFSZ: the write fails instead
                mib = (state["limits"].file_size or 0) / 2**20
                why = f"wrote a file past its size limit of {mib:g} MiB ({_describe(exc)})"
                reply = {"status": "file-size-limit", "reason": why}
            else:
                reply = {"status": "error", "reason": _describe(exc)}
        except BaseException as exc:
            reply = {"status": "error", "reason": _describe(exc)}
        try:
            conn.send_bytes(json.dumps(reply).encode())
        except (OSError, ValueError, TypeError):
            break
    os._exit(0)  # lingering non-daemon threads cannot keep it alive


# -- the harness side ------------------------------------------------------------------


MAX_REPLY_DEPTH = 16  # nesting of the deepest reply the protocol has (a fitted state: 4)
_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"')


def parse_reply(raw: bytes) -> tuple[dict | None, str]:
    """A contestant's reply: a JSON object nested at most :data:`MAX_REPLY_DEPTH` deep,
    or ``None`` and what it was instead. Its depth is measured before it is parsed, so a
    reply nested 100,000 deep costs one pass over its bytes, never the parser's stack."""
    if raw.count(b"[") + raw.count(b"{") > MAX_REPLY_DEPTH:
        codes = np.frombuffer(_JSON_STRING.sub(b'""', raw), dtype=np.uint8)
        step = np.isin(codes, (0x5B, 0x7B)).astype(np.int64) - np.isin(codes, (0x5D, 0x7D))
        if step.size and int(np.cumsum(step).max()) > MAX_REPLY_DEPTH:
            return None, f"a reply nested deeper than {MAX_REPLY_DEPTH} levels"
    try:
        header = json.loads(raw)
    except (ValueError, RecursionError):
        return None, "an unreadable reply (not JSON)"
    if not isinstance(header, dict):
        return None, f"a reply that is a JSON {type(header).__name__}, not an object"
    return header, ""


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
        named = not SEAL_RECORDS  # its records and scores: named blocks in /dev/shm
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
        """Scores (n, 2) as float64, estimates and microseconds per sample on ``record``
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
        n = record.n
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
        if shape[0] != n or not 2 <= shape[1] <= MAX_COLUMNS:
            raise DetectorFailure("wrong-shape", f"returned {tuple(shape)}, expected ({n}, >=2)")
        scores, columns, bad = self._collect(n, shape[1], limit)
        if bad >= 0:
            raise DetectorFailure(
                "non-finite", f"NaN or inf in the scores, first at t = {record.time[bad]:.4f} s"
            )
        names = [x for x in names if isinstance(x, str)] if isinstance(names, list) else []
        est = {nm: columns[i] for i, nm in enumerate(names[2 : shape[1]])}
        return scores, est, wall / max(n, 1) * 1e6

    @_replies_checked
    def calibrate(
        self, block: SharedScores, dt: float, piece: int | None, limit: float | None = None
    ) -> dict[str, np.ndarray]:
        """Calibrate the evaluator on ``block``'s records: its fitted state as arrays (the
        store's format for a fit), checked to be finite numbers with two levels.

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
        return _fitted_state(header)

    @_replies_checked
    def evaluate(self, state: dict[str, np.ndarray], block: SharedScores,
                 limit: float | None = None, stream: str | None = None,
                 resume: bool = False) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """Alarms (n, 2) bool and statistic (n, 2) of the fitted evaluator on ``block``'s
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
        n = block.n
        if header.get("shape") != [n, 4]:
            raise (
                self._failed(header)
                if "shape" not in header
                else DetectorFailure(
                    "wrong-shape", f"returned {header.get('shape')!s:.40}, expected [{n}, 4]"
                )
            )
        alarms, stat, _ = self._collect(n, 4, limit)
        stat = stat.T
        if not np.all((alarms == 0.0) | (alarms == 1.0)):
            raise DetectorFailure("wrong-type", "alarms that are not booleans")
        if not np.all(np.isfinite(stat)):
            raise DetectorFailure("non-finite", "NaN or inf in the statistic")
        return alarms.astype(np.bool_), stat

    def _collect(self, n: int, k: int, limit: float | None):
        """The (n, k) values just computed, copied out of a block made here (never a
        pickle): the first two columns as an (n, 2) array, the others as the rows of a
        (k - 2, n) array, and the first row whose two are not finite (-1: none). The block
        is kept for the next record while it is large enough."""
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
        first, rest = np.empty((n, 2)), np.empty((k - 2, n))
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
def _same_bits(a, b):
    """Whether two float64 arrays of one size hold the same bits (one pass, no temporary;
    unlike ==, a NaN equals itself and -0.0 differs from 0.0)."""
    x, y = a.view(np.int64), b.view(np.int64)
    acc = 0
    for i in range(x.shape[0]):  # no early exit: the loop vectorizes
        acc |= x[i] ^ y[i]
    return acc == 0


@njit(cache=True)
def _unpack(values, first, rest):
    """Copy (n, k) ``values`` into ``first`` (n, 2) and the rows of ``rest`` (k - 2, n) in
    one pass over the block (three strided copies cost three); the first row whose first
    two values are not finite, or -1."""
    bad = -1
    for i in range(values.shape[0]):
        a, b = values[i, 0], values[i, 1]
        first[i, 0] = a
        first[i, 1] = b
        if bad < 0 and not (math.isfinite(a) and math.isfinite(b)):
            bad = i
        for j in range(rest.shape[0]):
            rest[j, i] = values[i, 2 + j]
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
        for p in (proc.pid, *containment.children_of(proc.pid)):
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


def _fitted_state(header: dict) -> dict[str, np.ndarray]:
    """A plug-in evaluator's reply to ``calibrate`` as a fit record, or DetectorFailure."""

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
    if thr is None or thr.shape != (2,):
        raise bad("thresholds_ must hold one level per motor")
    if "dt_" not in state or state["dt_"].shape != ():
        raise bad("no dt_")
    state["calibration_"] = np.array(json.dumps(calibration))
    return state


def limit_for_loading(limit: float | None) -> float | None:
    """Time allowed to import, build and warm up a detector (kernels may compile)."""
    return None if limit is None else max(60.0, 20 * limit)
