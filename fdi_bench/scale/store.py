"""Content-addressed record store: what a suite run has computed, one file per record.

Every record is keyed by a hash of what determines it (the scenario's content after
loading, the seed, the detector's identity and code, the calibration settings, and a
fingerprint of the package code the record depends on), never by its position in a list.
Each record is written atomically as it completes, so an interrupted run (even ``kill -9``)
loses nothing that completed and leaves no half-written file; running again on the same
folder computes only what is missing.

Every record carries a SHA-256 of its content and is checked against a schema when read.
An entry that is unreadable, of the wrong shape, fails its checksum, is not a regular file
(a FIFO, a device) or is a symbolic link is reported in one line and treated as missing,
so it is computed again; nothing is loaded with pickle. The checksum guards against
corruption, not against forgery by code running as the same user.

The store is one folder: by default for ``fdi-bench run`` the user cache's ``records/``
(:func:`fdi_bench.resources.records_dir`, shared by every run and results folder, so a
plain rerun computes nothing), else ``--cache-dir`` or, from Python, ``DIR/cache/`` of the
results folder. Its layout: ``cal/<key>.npz`` (calibration statistics),
``eval/<key>.json`` (a run record and its events), ``cl/<key>.json`` (closed-loop quality),
``series/<key>.npz`` (decimated signals for the figures).
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import os
import shutil
import stat
import sys
import time
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fdi_bench.storage import atomic_path, write_text

__all__ = ["RecordStore", "folder_usage", "clear_folder"]

KINDS = ("cal", "fit", "eval", "cl", "series")
_ARRAY_KINDS = ("cal", "fit", "series")


MAX_RECORD_BYTES = 512 * 2**20
_SCHEMA = "fdi-bench-record/1"
_SUM = "__sha256__"
# A temporary file is garbage once its writer is gone, or in any case after a day.
_TMP_MAX_AGE = 86400.0


class CorruptRecord(Exception):
    """A stored entry that cannot be used: the message says why."""


def _json_body(obj) -> bytes:
    return json.dumps(obj, default=_json_default).encode()


def _arrays_sum(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _is_dict_of(obj, fields: dict[str, type]) -> str | None:
    if not isinstance(obj, dict):
        return f"expected an object, got {type(obj).__name__}"
    for name, kind in fields.items():
        v = obj.get(name)
        if not isinstance(v, kind) or (kind is int and isinstance(v, bool)):
            return f"field {name!r} missing or not {kind.__name__}"
    return None


def _check_eval(body) -> str | None:
    why = _is_dict_of(body, {"run": dict, "events": list})
    if why:
        return why
    run, events = body["run"], body["events"]
    why = _is_dict_of(run, {"detector": str, "status": str, "calibration": str, "seed": int})
    if why:
        return f"run: {why}"
    if not all(isinstance(e, dict) for e in events):
        return "events: not a list of objects"
    if run["status"] == "ok" and run.get("events") != len(events):
        return f"run says {run.get('events')!r} events, {len(events)} stored"
    motors = [k[len("threshold_") :] for k in run if k.startswith("threshold_")]
    return _check_curve(body.get("curve"), motors)


_CURVE_LISTS = ("false_alarms", "false_alarms_{m}", "detected_{m}", "delay_sum_{m}")


def _check_curve(curve, motors: list[str]) -> str | None:
    """A trade-off curve (or None): per factor of the sweep, lists of numbers, per fault
    channel in ``motors`` (those the run record has thresholds for)."""
    if curve is None:
        return None
    from fdi_bench.score.metrics import TRADEOFF_FACTORS

    if not isinstance(curve, dict) or not isinstance(curve.get("healthy_hours"), float):
        return "curve: not an object with healthy_hours"
    if not motors:
        return "curve: its run names no fault channel (no threshold_<channel> field)"
    names = {f.format(m=m) for f in _CURVE_LISTS for m in motors}
    for name in names:
        v = curve.get(name)
        if not isinstance(v, list) or len(v) != TRADEOFF_FACTORS.size:
            return f"curve: {name} missing or not {TRADEOFF_FACTORS.size} values"
        if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
            return f"curve: {name} holds something other than numbers"
    for m in motors:
        if not isinstance(curve.get(f"events_{m}"), int):
            return f"curve: events_{m} missing or not an integer"
    return None


def _check_cl(body) -> str | None:
    why = _is_dict_of(body, {"scenario": str, "seed": int, "diverged": bool})
    return f"closed loop: {why}" if why else None


def _check_cal(arrays: dict[str, np.ndarray]) -> str | None:
    """A calibration run's |score| statistics: a 1-D float array per fault channel (named
    by the channel, every channel of a plant), whether the run diverged, and a failure
    text if the entrant failed."""
    from fdi_bench.sim.plant import get_plant, plant_kinds

    motors = [m for m in arrays if m not in ("diverged", "failure")]
    if not any(set(motors) == set(get_plant(k).spec.motors) for k in plant_kinds()):
        return f"its statistics ({', '.join(motors) or 'none'}) are no plant's fault channels"
    for m in motors:
        a = arrays[m]
        if a.ndim != 1 or not np.issubdtype(a.dtype, np.floating):
            return f"{m}: not a 1-D float array"
    d = arrays.get("diverged")
    if d is None or d.shape != () or d.dtype != np.bool_:
        return "diverged: missing or not a boolean"
    f = arrays.get("failure")
    if f is not None and (f.shape != () or f.dtype.kind != "U"):
        return "failure: not a text"
    return None


def _check_fit(arrays: dict[str, np.ndarray]) -> str | None:
    """A fitted evaluator: float arrays (thresholds_, a level per fault channel) and a
    calibration_ text, or a failure text."""
    f = arrays.get("failure")
    if f is not None:
        return None if f.shape == () and f.dtype.kind == "U" else "failure: not a text"
    thr = arrays.get("thresholds_")
    if thr is None or thr.ndim != 1 or not thr.size or not np.issubdtype(thr.dtype, np.floating):
        return "thresholds_: missing or not a float per fault channel"
    c = arrays.get("calibration_")
    if c is None or c.shape != () or c.dtype.kind != "U":
        return "calibration_: missing or not a text"
    for name, a in arrays.items():
        if name not in ("calibration_",) and not np.issubdtype(a.dtype, np.floating):
            return f"{name}: not a float array"
    return None


def _check_series(arrays: dict[str, np.ndarray]) -> str | None:
    for name, a in arrays.items():
        if a.dtype.kind not in "fiub":
            return f"{name}: not a numeric array"
    return None


_CHECKS: dict[str, Callable] = {
    "eval": _check_eval,
    "cl": _check_cl,
    "cal": _check_cal,
    "fit": _check_fit,
    "series": _check_series,
}


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, owned by someone else
        return True
    return True


class RecordStore:
    """The records in ``folder``. ``enabled=False`` (``--no-cache``) reads nothing.

    Reads are verified (see the module docstring) and remembered; a corrupt entry is
    reported once through ``report`` (default: a line on stderr) and counted in
    ``corrupt``.
    """

    def __init__(
        self,
        folder: str | Path,
        enabled: bool = True,
        report: Callable[[str], None] | None = None,
    ):
        self.root = Path(folder)
        self.enabled = enabled
        self.report = report or (lambda msg: print(msg, file=sys.stderr))
        self.corrupt: list[str] = []
        self._memo: dict[tuple[str, str], object] = {}
        for folder in [self.root, *(self.root / kind for kind in KINDS)]:
            if folder.is_symlink():  # never write through a link out of the folder
                self._bad(folder, "is a symbolic link")
                folder.unlink()
            folder.mkdir(parents=True, exist_ok=True)
        self._clean_temporaries()

    def _bad(self, path: Path, why: str) -> None:
        rel = os.path.relpath(path, self.root.parent)
        self.corrupt.append(rel)
        self.report(f"record {rel} is corrupt ({why}): recomputing")

    def _clean_temporaries(self) -> None:
        # A killed writer may leave its temporary file (the record itself was never renamed
        # into place). Another live run's temporaries are left alone: only those whose
        # writer is gone (its pid is in the name) are removed. (Runs on several machines
        # sharing one folder are not told apart.)
        now = time.time()
        for kind in KINDS:
            for p in (self.root / kind).glob(".*.tmp"):
                try:
                    age = now - p.lstat().st_mtime
                except OSError:
                    continue
                parts = p.name.split(".")
                pid = int(parts[-3]) if len(parts) >= 4 and parts[-3].isdigit() else None
                gone = pid is None or not _pid_alive(pid)
                if gone or age > _TMP_MAX_AGE:
                    p.unlink(missing_ok=True)

    def path(self, kind: str, key: str) -> Path:
        ext = "npz" if kind in _ARRAY_KINDS else "json"
        return self.root / kind / f"{key}.{ext}"

    # reading ------------------------------------------------------------------------

    def _read_bytes(self, path: Path) -> bytes | None:
        flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
        try:
            fd = os.open(path, flags)
        except FileNotFoundError:
            return None
        except OSError as exc:
            if exc.errno == errno.ELOOP or path.is_symlink():
                raise CorruptRecord("is a symbolic link") from None
            raise CorruptRecord(exc.strerror or str(exc)) from None
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            os.close(fd)
            raise CorruptRecord("is not a regular file")
        with os.fdopen(fd, "rb") as fh:
            if st.st_size > MAX_RECORD_BYTES:
                raise CorruptRecord(f"is {st.st_size} bytes, over {MAX_RECORD_BYTES}")
            return fh.read(MAX_RECORD_BYTES + 1)

    def _decode(self, kind: str, data: bytes):
        if kind in _ARRAY_KINDS:
            try:
                zf = zipfile.ZipFile(io.BytesIO(data))
                if sum(i.file_size for i in zf.infolist()) > MAX_RECORD_BYTES:
                    raise CorruptRecord("expands past the size limit")
                with np.load(io.BytesIO(data), allow_pickle=False) as z:
                    arrays = {k: z[k] for k in z.files}
            except CorruptRecord:
                raise
            except Exception as exc:  # BadZipFile, EOFError, ValueError, zlib.error, ...
                raise CorruptRecord(f"unreadable: {type(exc).__name__}") from None
            stored = arrays.pop(_SUM, None)
            if stored is None or stored.shape != () or str(stored) != _arrays_sum(arrays):
                raise CorruptRecord("checksum mismatch")
            obj = arrays
        else:
            head, _, body = data.partition(b"\n")
            try:
                meta = json.loads(head)
            except ValueError:
                raise CorruptRecord("unreadable header") from None
            if not isinstance(meta, dict) or meta.get("schema") != _SCHEMA:
                raise CorruptRecord("not a record of this format")
            body = body.rstrip(b"\n")
            if meta.get("sha256") != hashlib.sha256(body).hexdigest():
                raise CorruptRecord("checksum mismatch")
            try:
                obj = json.loads(body)
            except ValueError:
                raise CorruptRecord("unreadable content") from None
        why = _CHECKS[kind](obj)
        if why:
            raise CorruptRecord(f"wrong shape: {why}")
        return obj

    def load(self, kind: str, key: str):
        """The verified record, or None if it is absent or corrupt (reported). With the
        store disabled, only what this run wrote."""
        if (kind, key) in self._memo:
            return self._memo[(kind, key)]
        if not self.enabled:
            return None
        path = self.path(kind, key)
        try:
            data = self._read_bytes(path)
            obj = None if data is None else self._decode(kind, data)
        except CorruptRecord as exc:
            self._bad(path, str(exc))
            _remove(path)  # so that the recomputed record can take its place
            obj = None
        if obj is not None:
            self._memo[(kind, key)] = obj
        return obj

    def has(self, kind: str, key: str) -> bool:
        return self.load(kind, key) is not None

    def get_json(self, kind: str, key: str):
        obj = self.load(kind, key)
        if obj is None:
            raise KeyError(f"no usable {kind} record {key}")
        return obj

    def get_arrays(self, kind: str, key: str) -> dict[str, np.ndarray]:
        return self.get_json(kind, key)

    # writing ------------------------------------------------------------------------

    def put_json(self, kind: str, key: str, obj) -> None:
        body = _json_body(obj)
        head = json.dumps({"schema": _SCHEMA, "sha256": hashlib.sha256(body).hexdigest()})
        write_text(self.path(kind, key), f"{head}\n{body.decode()}\n")
        self._memo[(kind, key)] = json.loads(body)

    def put_arrays(self, kind: str, key: str, arrays: dict[str, np.ndarray]) -> None:
        arrays = {k: np.asarray(v) for k, v in arrays.items()}
        buf = io.BytesIO()
        np.savez(buf, **arrays, **{_SUM: np.array(_arrays_sum(arrays))})
        with atomic_path(self.path(kind, key)) as tmp:
            tmp.write_bytes(buf.getvalue())
        self._memo[(kind, key)] = arrays

    def count(self, kind: str) -> int:
        return sum(1 for _ in (self.root / kind).glob("*.*"))

    def holds_any(self, kind: str) -> bool:
        """Whether a run could read any record of ``kind`` here (never, when disabled)."""
        return self.enabled and next((self.root / kind).glob("*.*"), None) is not None


def folder_usage(folder: str | Path) -> tuple[int, int]:
    """(files, bytes) under ``folder``, symbolic links not followed; (0, 0) if absent."""
    files = size = 0
    for dirpath, _, names in os.walk(folder):
        for name in names:
            try:
                st = os.lstat(os.path.join(dirpath, name))
            except OSError:
                continue
            files += 1
            size += st.st_size if stat.S_ISREG(st.st_mode) else 0
    return files, size


def clear_folder(folder: str | Path) -> tuple[int, int]:
    """Remove ``folder`` (a store, or numba's cache) and what it holds; what was removed,
    as :func:`folder_usage`. A symbolic link is removed, never what it points to."""
    folder = Path(folder)
    if folder.is_symlink():
        folder.unlink()
        return 0, 0
    usage = folder_usage(folder)
    if folder.is_dir():
        shutil.rmtree(folder)
    return usage


def _remove(path: Path) -> None:
    """Remove an entry of the store (a link itself, never what it points to)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _json_default(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON-serializable: {type(v).__name__}")
