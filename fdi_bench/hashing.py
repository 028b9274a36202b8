"""Keys of content: a stable hash of what determines a record, a contestant, a case.

The record store files records under these keys, and a contestant's identity is one, so
the same parts give the same key in every process and on every machine: floats by
``repr``, dict keys sorted, numpy scalars as Python numbers.
"""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np

__all__ = ["content_key"]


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
