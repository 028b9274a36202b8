"""Content-addressed record store: what a suite run has computed, one file per record.

Every record is keyed by a hash of what determines it (the scenario's content after
loading, the seed, the detector's name and parameters, the calibration settings, the
package version), never by its position in a list. Each record is written atomically as
it completes, so an interrupted run (even ``kill -9``) loses nothing that completed and
leaves no half-written file; running again on the same folder computes only what is
missing.

Layout under ``DIR/cache/``: ``cal/<key>.npz`` (calibration statistics),
``eval/<key>.json`` (a run record and its events), ``cl/<key>.json`` (closed-loop quality),
``series/<key>.npz`` (decimated signals for the figures).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
from pathlib import Path

import numpy as np

from fdi_bench.storage import atomic_path, write_text

__all__ = ["RecordStore", "content_key"]

KINDS = ("cal", "eval", "cl", "series")


def _canon(v):
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    if isinstance(v, dict):
        return {str(k): _canon(x) for k, x in sorted(v.items())}
    if isinstance(v, list | tuple):
        return [_canon(x) for x in v]
    if isinstance(v, np.generic):
        return _canon(v.item())
    return v


def content_key(*parts) -> str:
    """A stable hash of JSON-able parts (floats by repr, dict keys sorted)."""
    blob = json.dumps(_canon(list(parts)), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


class RecordStore:
    """Records of one results folder. ``enabled=False`` (``--no-cache``) reads nothing."""

    def __init__(self, root: str | Path, enabled: bool = True):
        self.root = Path(root) / "cache"
        self.enabled = enabled
        for kind in KINDS:
            (self.root / kind).mkdir(parents=True, exist_ok=True)
        self._clean_temporaries()

    def _clean_temporaries(self) -> None:
        # A killed writer may leave its temporary file; the record itself was never renamed
        # into place, so the temporary is garbage.
        for kind in KINDS:
            for p in (self.root / kind).glob(".*.tmp"):
                p.unlink(missing_ok=True)

    def path(self, kind: str, key: str) -> Path:
        ext = "npz" if kind in ("cal", "series") else "json"
        return self.root / kind / f"{key}.{ext}"

    def has(self, kind: str, key: str) -> bool:
        return self.enabled and self.path(kind, key).exists()

    def put_json(self, kind: str, key: str, obj) -> None:
        write_text(self.path(kind, key), json.dumps(obj, default=_json_default) + "\n")

    def get_json(self, kind: str, key: str):
        return json.loads(self.path(kind, key).read_text())

    def put_arrays(self, kind: str, key: str, arrays: dict[str, np.ndarray]) -> None:
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        with atomic_path(self.path(kind, key)) as tmp:
            tmp.write_bytes(buf.getvalue())

    def get_arrays(self, kind: str, key: str) -> dict[str, np.ndarray]:
        with np.load(self.path(kind, key)) as z:
            return {k: z[k] for k in z.files}

    def count(self, kind: str) -> int:
        return sum(1 for _ in (self.root / kind).glob("*.*"))


def _json_default(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON-serializable: {type(v).__name__}")
