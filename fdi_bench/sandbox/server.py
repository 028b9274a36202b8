"""What runs inside a contestant process: contained by the operating system first
(:mod:`~fdi_bench.sandbox.containment`), before any of its code is imported, it then loads
the contestant and answers the harness's requests (:func:`_serve`) until told to quit or
orphaned.

It runs the detector through the base class's batch path (``Detector.run``, never an
override), an evaluator through ``Evaluator.calibrate`` and ``Evaluator.run``, on the
record or scores it maps read-only (:mod:`~fdi_bench.sandbox.transport`). It has no trace,
scenario, truth array or record store; a record's ``source`` is opaque. It replies with
JSON and writes its values into the block the harness made for them; what goes wrong
(an exception, ``sys.exit``, a resource limit reached) is a reply with a status. Output a
contestant prints goes to stderr.
"""

from __future__ import annotations

import errno
import hashlib
import inspect
import json
import mmap
import os
import sys
from multiprocessing import reduction, shared_memory
from pathlib import Path

import numpy as np

from fdi_bench.processes import watch_parent
from fdi_bench.sandbox import containment
from fdi_bench.sandbox.transport import (
    _COMPILING,
    _REASON_CHARS,
    MAX_COLUMNS,
    _attach,
    _attach_scores,
    _mapped,
)

__all__ = ["source_hash"]


def _describe(exc: BaseException) -> str:
    try:
        text = f"{type(exc).__name__}: {exc}"
    except Exception:  # a hostile __str__
        text = type(exc).__name__
    return text[:_REASON_CHARS]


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
    plants = None
    if kind == "detector":
        plants = _plants(det)
        if isinstance(plants, str):
            return {"status": "failed-to-load", "reason": plants}
    reply = {
        "target": f"{cls.__module__}:{cls.__qualname__}",
        "display_name": str(det.display_name),
        "params_repr": repr(sorted(det.get_params().items())),
        "code": source_hash(cls),
        "sandbox": state.get("sandbox", "process"),
        "files": state.get("files", "open"),
    }
    if kind == "detector":
        reply["plants"] = plants
    if kind == "evaluator":
        for name in ("clear", "per_hour"):  # plain numbers or None, checked by the harness
            v = getattr(det, name, None)
            reply[name] = (
                float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None
            )
        reply["level_free"] = getattr(det, "level_free", True) is not False
    return reply


MAX_PLANTS = 64  # plant kinds a detector may declare


def _plants(det) -> list[str] | str | None:
    """The plant kinds a detector supports (``Detector.plants``): None for any, a list
    of names, or a text saying why what it declares is none of these."""
    try:
        plants = getattr(det, "plants", None)
        if plants is None:
            return None
        if isinstance(plants, str) or not isinstance(plants, tuple | list):
            return "its plants must be None or a tuple of plant kinds"
        names = list(plants)
        if len(names) > MAX_PLANTS or not all(type(p) is str and 0 < len(p) <= 100 for p in names):
            return f"its plants must be a tuple of at most {MAX_PLANTS} plant kinds (names)"
        return names
    except Exception as exc:  # a property that raises
        return f"its plants could not be read: {_describe(exc)}"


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
    piece left; its alarms and statistic wait as (n, 2k) float64 for ``put`` (k: the
    record's channels)."""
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
    n, k = scores.shape
    if a.shape != (n, k) or g.shape != (n, k):
        return {"status": "wrong-shape", "reason": f"alarms {a.shape}, statistic {g.shape}"}
    if a.dtype != np.bool_ or not np.issubdtype(g.dtype, np.number):
        return {"status": "wrong-type", "reason": f"alarms {a.dtype}, statistic {g.dtype}"}
    state["scores"] = np.hstack([a.astype(np.float64), g.astype(np.float64)])
    return {"shape": [n, 2 * k]}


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


def _compile_notices(conn) -> dict:
    """Tell the harness, once per request, that a kernel is being compiled (not loaded
    from the disk cache): it then allows
    :data:`~fdi_bench.sandbox.client.COMPILE_ALLOWANCE` more, so that a short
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
    """The contestant process: contained (:mod:`~fdi_bench.sandbox.containment`) before any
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
