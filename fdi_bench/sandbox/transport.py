"""The transport between the harness and a contestant process: the shared memory its
records and scores travel in, the framing of requests and replies, and the reading of a
reply.

A request is a tuple sent over the pipe to the contestant process (with the descriptor of
a memory file it names sent after it); a reply is a JSON object of at most
``_HEADER_BYTES`` (:func:`parse_reply`), preceded at most once per request by a notice
that the contestant compiles a kernel (``_COMPILING``).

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
"""

from __future__ import annotations

import dataclasses
import json
import mmap
import os
import re
import threading
from multiprocessing import shared_memory
from pathlib import Path

import numpy as np
from numba import njit

from fdi_bench.detect.measurements import OPAQUE_SOURCE
from fdi_bench.sim.plant import DEFAULT_PLANT, get_plant

__all__ = [
    "SharedRecord",
    "SharedScores",
    "parse_reply",
    "MAX_COLUMNS",
    "MAX_REPLY_DEPTH",
    "SEAL_RECORDS",
    "REUSE_RECORDS",
]

MAX_COLUMNS = 64
_HEADER_BYTES = 1 << 20
_REASON_CHARS = 600
_STATUSES = {"error", "exited", "wrong-shape", "wrong-type", "failed-to-load", "memory-limit",
             "process-limit", "file-size-limit"}  # fmt: skip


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
    their own read-only view. ``channels``: the plant's fault channels, the score
    columns a detector's values begin with.
    """

    def __init__(
        self,
        t,
        angles,
        inputs,
        rates,
        dt: float,
        model,
        reuse: bool = True,
        plant: str = DEFAULT_PLANT,
    ):
        arrays = {"t": t, "angles": angles, "inputs": inputs}
        if rates is not None:
            arrays["rates"] = rates
        self._share(arrays, reuse)
        self.time = self._arrays["t"]
        self.n = int(self.time.shape[0])
        self.channels = len(get_plant(plant).spec.channels)
        # The model as its plant's parameters by name; the plant's kind rebuilds it.
        model = {f.name: getattr(model, f.name) for f in dataclasses.fields(model)}
        self.descriptor.update(dt=float(dt), model=model, plant=str(plant))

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
            trace.plant,
        )


class SharedScores(_SharedArrays):
    """Score records (each (n_i, channels), one width) in shared memory, for an evaluator
    in a contestant process: mapped read-only there, checked intact after each request.
    ``n``: the samples of all records; ``width``: their channels (columns)."""

    def __init__(self, records):
        self._share({f"r{i}": r for i, r in enumerate(records)})
        arrays = list(self._arrays.values())
        self.n = int(sum(a.shape[0] for a in arrays))
        self.width = int(arrays[0].shape[1]) if arrays and arrays[0].ndim == 2 else 0


class _ScoresBlock:
    """Where one contestant writes its values for the harness to copy out: on Linux a
    memory file with no name (nothing in /dev/shm to find), sealed against shrinking (a
    truncated block would kill the harness with SIGBUS as it copies), whose descriptor
    goes to that contestant with the first request for it; elsewhere a named block.

    The mappings keep a duplicate descriptor here and in the contestant (Python's
    ``mmap``): no other contestant reaches either, as the harness is not dumpable and each
    contestant sees no other process (:mod:`~fdi_bench.sandbox.containment`)."""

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


# -- the contestant's side of the shared blocks ----------------------------------------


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
    from fdi_bench.sim.plant import get_plant

    arrays = _attach_arrays(desc)
    kind = desc.get("plant", DEFAULT_PLANT)
    return Measurements(
        t=arrays["t"],
        angles=arrays["angles"],
        inputs=arrays["inputs"],
        dt=desc["dt"],
        model=get_plant(kind).params(**desc["model"]),
        rates=arrays.get("rates"),
        source=OPAQUE_SOURCE,
        plant=kind,
    )


def _attach_scores(desc: dict) -> list[np.ndarray]:
    """The score records of a :class:`SharedScores`, mapped read-only, in order."""
    return list(_attach_arrays(desc).values())


# -- framing and replies ---------------------------------------------------------------


_COMPILING = b'{"compiling": true}'  # sent before a request's reply, at most once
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


@njit(cache=True)
def _same_bits(a, b):
    """Whether two float64 arrays of one size hold the same bits (one pass, no temporary;
    unlike ==, a NaN equals itself and -0.0 differs from 0.0)."""
    x, y = a.view(np.int64), b.view(np.int64)
    acc = 0
    for i in range(x.shape[0]):  # no early exit: the loop vectorizes
        acc |= x[i] ^ y[i]
    return acc == 0
