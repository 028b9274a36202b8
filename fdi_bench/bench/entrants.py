"""Who is scored: detectors, the reference bounds (oracle, null), and unusable entries.

Every entrant has a ``display_name`` (its row key) and an :func:`identity` (what its
records are keyed by). The harness never compares names to tell them apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fdi_bench.detect.detector import Detector

__all__ = [
    "Reference",
    "ORACLE",
    "NULL",
    "REFERENCES",
    "REFERENCE_NAMES",
    "Unusable",
    "identity",
    "usable",
]


@dataclass(frozen=True)
class Reference:
    """A bound every table carries, not ranked: ``oracle`` scores the truth itself
    (perfect), ``null`` never alarms."""

    name: str
    perfect: bool

    @property
    def display_name(self) -> str:
        return self.name

    def scores(self, trace) -> np.ndarray:
        """Scores (n, 2) on a trace: the fault indicator, or zeros."""
        if self.perfect:
            return trace.fault_active.astype(np.float64)
        return np.zeros((len(trace), 2))


ORACLE = Reference("oracle", perfect=True)
NULL = Reference("null", perfect=False)
REFERENCES = (ORACLE, NULL)
REFERENCE_NAMES = tuple(r.name for r in REFERENCES)


@dataclass(frozen=True)
class Unusable:
    """Stands in for a detector that cannot be scored (failed to load or its checks)."""

    name: str
    status: str
    reason: str

    @property
    def display_name(self) -> str:
        return self.name


Entrant = Detector | Reference | Unusable


def usable(entrant: Entrant) -> bool:
    return not isinstance(entrant, Unusable)


def identity(entrant: Entrant) -> list:
    """What makes an entrant's output what it is: class, parameters and name."""
    if isinstance(entrant, Reference):
        return ["reference", entrant.name]
    if isinstance(entrant, Unusable):
        return ["unusable", entrant.name, entrant.status, entrant.reason]
    cls = type(entrant)
    return [
        f"{cls.__module__}:{cls.__qualname__}",
        repr(sorted(entrant.get_params().items())),
        entrant.display_name,
    ]
