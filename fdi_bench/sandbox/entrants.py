"""Who is scored: contestants, the reference bounds (oracle, no-alarm), and unusable entries.

Every entrant has a ``display_name`` (its row key) and an :func:`identity` (what its
records are keyed by). The harness never compares names to tell them apart. A detector
is known to the harness only as a :class:`Contestant`: how to load it and what it said
about itself; its code runs in a contestant process (:mod:`fdi_bench.sandbox`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fdi_bench.hashing import content_key

__all__ = [
    "Contestant",
    "EvaluatorEntrant",
    "DetectorFailure",
    "TRANSIENT",
    "transient",
    "Reference",
    "ORACLE",
    "NO_ALARM",
    "REFERENCES",
    "REFERENCE_NAMES",
    "Unusable",
    "identity",
    "usable",
    "row_name",
    "LEVELS",
    "NOT_APPLICABLE",
    "supports",
    "not_applicable",
]

# A row's status when it has nothing to be scored at (an evaluator with no false-alarm
# target at the budget, a detector on a plant it does not support): not ranked, with its
# reason, and no failure of the contestant.
NOT_APPLICABLE = "not-applicable"

# The level a row's alarms are set at: the suite's false-alarm budget (every row alike;
# the ranking view) or the row's own calibration (max x margin, its evaluator's target).
LEVELS = ("budget", "own")


class DetectorFailure(Exception):
    """A detector misbehaved on a record: ``status`` says how, ``reason`` what happened."""

    def __init__(self, status: str, reason: str):
        super().__init__(f"{status}: {reason}")
        self.status, self.reason = status, reason

    def __reduce__(self):  # from a worker process, with its two parts
        return type(self), (self.status, self.reason)


# Failures whose cause may lie outside the contestant's own code (a slow or loaded
# machine, another contestant, the sandbox, a cache): a record that ended in one is never
# served to a later run, which tries it again. The others (an exception, a non-finite
# score, a wrong shape, a failed check) are its code's own, and kept keyed on that code.
TRANSIENT = frozenset({"timeout", "crashed", "failed-to-load", "protocol", "memory-limit",
                       "process-limit", "file-size-limit", "cpu-limit"})  # fmt: skip


def transient(failure: str) -> bool:
    """Whether a stored failure (``"status: reason"``) may have come from outside the
    contestant's own code."""
    return str(failure).partition(": ")[0] in TRANSIENT


@dataclass(frozen=True)
class Contestant:
    """A detector as the harness holds it: plain data, never the detector's code.

    ``target`` (``module:Class``) and ``params`` (literals from the spec) load it in a
    contestant process; ``display_name``, ``params_repr`` (its ``get_params()``),
    ``code`` (a hash of its defining module's source) and ``plants`` (the plant kinds it
    supports, its ``Detector.plants``; None: any) are what it reported when loaded.
    """

    spec: str
    target: str
    params: tuple[tuple[str, Any], ...]
    display_name: str = ""
    params_repr: str = ""
    code: str = ""
    kind: str = "detector"  # or "evaluator"
    plants: tuple[str, ...] | None = None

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

    ``level`` is ``"own"`` for the evaluator as the suite lists it, ``"budget"`` for its
    copy with ``per_hour`` set to the suite's false-alarm budget (half of it per motor).
    ``rule`` marks the suite's ``[decision]`` rule set to the budget (as ``far``): its
    rows are named by the detector alone, as the rule's own rows are. ``level_free``:
    its statistic is the same whatever its level (so that the trade-off sweep may scale
    the level on it; a restarted CUSUM's is not).
    """

    spec: str
    label: str
    code: str
    contestant: Contestant | None = None
    clear: float | None = None
    per_hour: float | None = None
    failure: tuple[str, str] | None = None
    level: str = "own"
    rule: bool = False
    level_free: bool = True

    @property
    def identity(self) -> list:
        who = [] if self.contestant is None else [self.contestant.target,
                                                 self.contestant.params_repr]  # fmt: skip
        # The level and the rule's role are part of what a row is: a row at the budget
        # never shares its records with its evaluator's own row, nor the rule's with an
        # evaluator listed with the same spec.
        level = [] if self.level == "own" else ["level", self.level]
        return [self.spec, self.code, *who, *level, *(["rule"] if self.rule else [])]

    @property
    def key_label(self) -> str:
        """Its name among the rows of a fit: the label, and the level when not its own."""
        name = "[decision]" if self.rule else self.label
        return name if self.level == "own" else f"{name} @ budget"

    def applies_to(self, entrant) -> bool:
        """Whether the entrant gets a row with it: a reference bounds the rule's rows only."""
        return self.rule or not isinstance(entrant, Reference)


def row_name(detector: str, evaluator: EvaluatorEntrant | None = None) -> str:
    """A row's name: the detector's alone with the suite's rule, else ``det + label``."""
    if evaluator is None or evaluator.rule:
        return detector
    return f"{detector} + {evaluator.label}"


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
        """Scores (n, channels) on a trace: the fault indicator, or zeros."""
        if self.perfect:
            return trace.fault_active.astype(np.float64)
        return np.zeros(trace.fault_active.shape)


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


def supports(entrant: Entrant, plant: str) -> bool:
    """Whether ``entrant`` may be scored on plant ``plant``: a contestant that declared
    its plants only on those, a reference or an unusable entry on any."""
    plants = getattr(entrant, "plants", None) if isinstance(entrant, Contestant) else None
    return plants is None or plant in plants


def not_applicable(entrant: Entrant, plant: str) -> Entrant:
    """``entrant``, or, when it does not support ``plant``, an :class:`Unusable` of status
    :data:`NOT_APPLICABLE` whose reason names the plant and those it supports."""
    if supports(entrant, plant):
        return entrant
    given = ", ".join(entrant.plants) or "none"
    why = f"it supports the plants {given}, not {plant}, the plant of this suite"
    return Unusable(entrant.display_name, NOT_APPLICABLE, why)


def usable(entrant: Entrant) -> bool:
    return not isinstance(entrant, Unusable)


def identity(entrant: Entrant) -> list:
    """What makes an entrant's output what it is: class, parameters, name and code."""
    if isinstance(entrant, Reference):
        return ["reference", entrant.name]
    if isinstance(entrant, Unusable):
        return ["unusable", entrant.name, entrant.status, entrant.reason]
    return [entrant.target, entrant.params_repr, entrant.display_name, entrant.code]
