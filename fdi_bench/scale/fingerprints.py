"""Fingerprints of the package code each kind of record depends on, for the record keys.

A record computed by older code must not be served as if the code had not changed. Each
record key therefore holds the hash of the source files its content depends on, grouped
by what they compute; a contestant's own code is hashed separately (its defining module,
:attr:`fdi_bench.sandbox.entrants.Contestant.code`). The numba kernels inline helpers from
other modules (``numerics``, the differentiator), so those are part of the groups that
use them. Hashes are computed once per process.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

__all__ = ["GROUPS", "RECORD_GROUPS", "fingerprint", "record_fingerprint"]

_PKG = Path(__file__).resolve().parent.parent

# Source files (relative to the package) per group of code.
GROUPS: dict[str, tuple[str, ...]] = {
    # The trace: plant, controllers, differentiator, faults, scenario, closed loop.
    "simulation": ("sim/*.py", "plants/*.py", "plants/*/*.py", "numerics.py"),
    # What a contestant sees and how it is run.
    "detection": ("detect/*.py", "parameters.py", "sandbox/*.py", "numerics.py"),
    # Statistics and records made from a trace and the scores: the work a worker runs
    # (bench/worker.py hands each task to one of these modules).
    "tasks": ("bench/tasks.py", "bench/healthy.py"),
    # Alarms and metrics from scores and truth.
    "scoring": (
        "score/scoring.py",
        "evaluate/decision.py",
        "score/metrics.py",
        "sandbox/entrants.py",
    ),
    # Residual evaluation (the built-in evaluators are hashed with their spec).
    "evaluation": ("evaluate/*.py", "parameters.py"),
}

# Which groups each kind of record depends on.
RECORD_GROUPS: dict[str, tuple[str, ...]] = {
    "cal": ("simulation", "detection", "tasks"),
    "fit": ("simulation", "detection", "tasks", "evaluation"),
    "eval": ("simulation", "detection", "tasks", "scoring"),
    "cl": ("simulation", "tasks", "scoring"),
    "series": ("simulation", "tasks"),
}


def _read(path: Path) -> bytes:
    return path.read_bytes()


@functools.cache
def fingerprint(group: str) -> str:
    """Hash of the source files of one group (names and contents)."""
    h = hashlib.sha256()
    files = sorted({p for pattern in GROUPS[group] for p in _PKG.glob(pattern)})
    for path in files:
        h.update(path.relative_to(_PKG).as_posix().encode() + b"\0")
        h.update(_read(path) + b"\0")
    return h.hexdigest()[:24]


@functools.cache
def record_fingerprint(kind: str) -> str:
    """The fingerprint a record of ``kind`` (cal, eval, cl, series) is keyed with."""
    return "+".join(fingerprint(g) for g in RECORD_GROUPS[kind])
