"""Who is scored: contestants, the reference bounds (oracle, no-alarm), and unusable entries.

Every entrant has a ``display_name`` (its row key) and an :func:`identity` (what its
records are keyed by). The harness never compares names to tell them apart. A detector
is known to the harness only as a :class:`Contestant`: how to load it and what it said
about itself; its code runs in a contestant process (:mod:`fdi_bench.bench.sandbox`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fdi_bench.scale.store import content_key

__all__ = [
    "Contestant",
    "EvaluatorEntrant",
    "DetectorFailure",
    "Reference",
    "ORACLE",
    "NO_ALARM",
    "REFERENCES",
    "REFERENCE_NAMES",
    "Unusable",
    "identity",
    "usable",
]


class DetectorFailure(Exception):
    """A detector misbehaved on a record: ``status`` says how, ``reason`` what happened."""

    def __init__(self, status: str, reason: str):
        super().__init__(f"{status}: {reason}")
        self.status, self.reason = status, reason

    def __reduce__(self):  # from a worker process, with its two parts
        return type(self), (self.status, self.reason)


@dataclass(frozen=True)
class Contestant:
    """A detector as the harness holds it: plain data, never the detector's code.

    ``target`` (``module:Class``) and ``params`` (literals from the spec) load it in a
    contestant process; ``display_name``, ``params_repr`` (its ``get_params()``) and
    ``code`` (a hash of its defining module's source) are what it reported when loaded.
    """

    spec: str
    target: str
    params: tuple[tuple[str, Any], ...]
    display_name: str = ""
    params_repr: str = ""
    code: str = ""
    kind: str = "detector"  # or "evaluator"

    @property
    def key(self) -> str:
        """Which contestant process runs it: one per kind, target and parameters."""
        return content_key("contestant", self.kind, self.target, repr(self.params))


@dataclass(frozen=True)
class EvaluatorEntrant:
    """An evaluator as the harness holds it: its spec, row label and a hash of its code.

    A built-in runs where the scores are (``contestant`` None); a plug-in is a
    :class:`Contestant` of kind ``evaluator`` and runs in its own process, where it sees
    scores only. ``clear`` and ``per_hour`` are what it reported (its alarms' clear level
    and false-alarm target); ``failure`` is (status, reason) when it failed to load or its
    checks, and its rows then say so.
    """

    spec: str
    label: str
    code: str
    contestant: Contestant | None = None
    clear: float | None = None
    per_hour: float | None = None
    failure: tuple[str, str] | None = None

    @property
    def identity(self) -> list:
        who = [] if self.contestant is None else [self.contestant.target,
                                                 self.contestant.params_repr]  # fmt: skip
        return [self.spec, self.code, *who]


@dataclass(frozen=True)
class Reference:
    """A bound every table carries, not ranked: ``oracle`` scores the truth itself
    (perfect), ``no-alarm`` never alarms (it was called ``null``, which pandas reads as
    a missing value)."""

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
NO_ALARM = Reference("no-alarm", perfect=False)
REFERENCES = (ORACLE, NO_ALARM)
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


Entrant = Contestant | Reference | Unusable


def usable(entrant: Entrant) -> bool:
    return not isinstance(entrant, Unusable)


def identity(entrant: Entrant) -> list:
    """What makes an entrant's output what it is: class, parameters, name and code."""
    if isinstance(entrant, Reference):
        return ["reference", entrant.name]
    if isinstance(entrant, Unusable):
        return ["unusable", entrant.name, entrant.status, entrant.reason]
    return [entrant.target, entrant.params_repr, entrant.display_name, entrant.code]
