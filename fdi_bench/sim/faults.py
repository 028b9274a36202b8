"""Motor faults: one small class per kind, and the ground truth they imply.

A fault acts on the voltage that reaches one motor: V* = gamma(t) V + b(t). The paper's
abrupt voltage drop (2)-(3) is ``persistent``; Remark 1's intermittent, oscillatory and
incipient faults and the abstract's additive faults are the other kinds.

Adding a kind is one class and one registration: subclass :class:`Fault`, set ``kind``
and ``keys`` (its TOML keys besides ``motor`` and ``kind``), implement ``from_table``
(read and validate its fields), ``act`` (its effect on one active interval) and
``to_dict``, and decorate it with :func:`register_fault_kind`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from fdi_bench.sim.plant import DEFAULT_PLANT, get_plant
from fdi_bench.validation import show

__all__ = [
    "FAULT_KINDS",
    "Fault",
    "FaultEvent",
    "Persistent",
    "Intermittent",
    "Incipient",
    "Oscillatory",
    "Bias",
    "register_fault_kind",
    "make_fault",
    "fault_profiles",
]

FAULT_KINDS: dict[str, type[Fault]] = {}


def register_fault_kind(cls: type[Fault]) -> type[Fault]:
    """Class decorator: make ``cls.kind`` available to scenario files and ``make_fault``."""
    if not cls.kind:
        raise ValueError(f"{cls.__name__} has no kind")
    FAULT_KINDS[cls.kind] = cls
    return cls


@dataclass(frozen=True)
class FaultEvent:
    """One interval during which a motor is faulty (the truth the harness scores against)."""

    motor: str
    kind: str
    start: float
    end: float  # math.inf for a fault that lasts to the end of the run


@dataclass(frozen=True)
class Fault:
    """A fault on one motor; the subclasses are the kinds.

    ``motor`` names one of the plant's channels (checked where the plant is known: a
    scenario's ``[[faults]]``, :func:`make_fault`); every kind also has ``gamma``, the
    remaining efficiency in (0, 1] (0.7 is a 30 % drop), 1 where the kind leaves it
    alone.
    """

    motor: str
    kind: ClassVar[str] = ""
    keys: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self):
        if not isinstance(self.motor, str) or not self.motor:
            raise ValueError(f"motor must be a channel's name, got {self.motor!r}")

    def segments(self) -> tuple[tuple[float, float], ...]:
        """The (start, end) intervals during which the fault acts."""
        return ((float(self.start), float(self.end)),)

    def events(self) -> list[FaultEvent]:
        return [FaultEvent(self.motor, self.kind, a, b) for a, b in self.segments()]

    def apply(self, t: np.ndarray, gamma: np.ndarray, bias: np.ndarray, active: np.ndarray):
        """Compose this fault into one motor's ``gamma``, ``bias``, ``active`` (in place).

        ``t`` must be sorted; each interval is located by bisection, so the cost is that of
        the samples inside it.
        """
        for a, b in self.segments():
            i0, i1 = np.searchsorted(t, [a, b], side="left")
            if i1 <= i0:
                continue
            seg = slice(int(i0), int(i1))
            active[seg] = True
            self.act(t[seg] - a, gamma[seg], bias[seg])

    def act(self, elapsed: np.ndarray, gamma: np.ndarray, bias: np.ndarray) -> None:
        """Modify ``gamma`` and ``bias`` (views of one active interval) in place;
        ``elapsed`` is the time since the interval began."""
        raise NotImplementedError

    @classmethod
    def from_table(cls, r, motor: str) -> Fault:
        """Read and validate this kind's fields from a ``TableReader``."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """The fault in the scenario file's vocabulary."""
        return {"motor": self.motor, "kind": self.kind}


def _gamma(r) -> float:
    if "gamma" not in r.data:
        r.fail("gamma", "is required: the remaining efficiency, in (0, 1]")
    return r.number("gamma", 1.0, low=0.0, low_open=True, high=1.0)


def _interval(r) -> dict[str, float]:
    start = r.number("start", 0.0, low=0.0)
    if r.has("duration"):  # instead of end: a fault of a given length from start
        if r.has("end"):
            r.fail("duration", "give end or duration, not both")
        end = start + r.number("duration", None, low=0.0, low_open=True)
    else:
        end = r.number("end", math.inf, low=0.0)
    if end <= start:
        r.fail("end", f"must be after start ({start}), got {end}")
    return {"start": start, "end": end}


def _interval_dict(f) -> dict[str, float]:
    return {"start": f.start, **({"end": f.end} if math.isfinite(f.end) else {})}


@dataclass(frozen=True, kw_only=True)
class _Efficiency(Fault):
    """A loss of efficiency on [start, end): V* = gamma V (the kinds below refine gamma(t))."""

    gamma: float
    start: float = 0.0
    end: float = math.inf

    def act(self, elapsed, gamma, bias):
        gamma *= self.gamma

    @classmethod
    def _fields(cls, r) -> dict[str, float]:
        return {"gamma": _gamma(r), **_interval(r)}

    @classmethod
    def from_table(cls, r, motor):
        return cls(motor, **cls._fields(r))

    def to_dict(self):
        return {**super().to_dict(), **_interval_dict(self), "gamma": self.gamma}


@register_fault_kind
@dataclass(frozen=True, kw_only=True)
class Persistent(_Efficiency):
    """V* = gamma V from ``start`` to ``end`` (default: the end of the run) (2)-(3)."""

    kind: ClassVar[str] = "persistent"
    keys: ClassVar[tuple[str, ...]] = ("gamma", "start", "end", "duration")


@register_fault_kind
@dataclass(frozen=True, kw_only=True)
class Intermittent(Fault):
    """V* = gamma V inside each of ``intervals`` [(on, off), ...], sorted, disjoint."""

    gamma: float
    intervals: tuple[tuple[float, float], ...]
    kind: ClassVar[str] = "intermittent"
    keys: ClassVar[tuple[str, ...]] = ("gamma", "intervals")

    def segments(self):
        return tuple((float(a), float(b)) for a, b in self.intervals)

    def act(self, elapsed, gamma, bias):
        gamma *= self.gamma

    @classmethod
    def from_table(cls, r, motor):
        g = _gamma(r)
        iv = r.raw("intervals")
        if not isinstance(iv, list) or not iv:
            r.fail("intervals", "must be a non-empty list of [on, off] pairs in seconds")
        pairs: list[tuple[float, float]] = []
        for j, pair in enumerate(iv):
            if not isinstance(pair, list) or len(pair) != 2:
                r.fail(f"intervals[{j}]", f"must be an [on, off] pair, got {show(pair)}")
            a = r.check(pair[0], f"intervals[{j}][0]", low=0.0)
            b = r.check(pair[1], f"intervals[{j}][1]", low=0.0)
            if b <= a:
                r.fail(f"intervals[{j}]", f"must end after it starts, got [{a}, {b}]")
            if pairs and a < pairs[-1][1]:
                r.fail(f"intervals[{j}]", "must start after the previous interval ends")
            pairs.append((a, b))
        return cls(motor, gamma=g, intervals=tuple(pairs))

    def to_dict(self):
        iv = [list(p) for p in self.intervals]
        return {**super().to_dict(), "intervals": iv, "gamma": self.gamma}


@register_fault_kind
@dataclass(frozen=True, kw_only=True)
class Incipient(_Efficiency):
    """gamma falls linearly from 1 at ``start`` to its value at ``start + ramp``."""

    ramp: float = 0.0
    kind: ClassVar[str] = "incipient"
    keys: ClassVar[tuple[str, ...]] = ("gamma", "start", "end", "ramp", "duration")

    def act(self, elapsed, gamma, bias):
        if self.ramp > 0:
            frac = np.clip(elapsed / self.ramp, 0.0, 1.0)
            gamma *= 1.0 - (1.0 - self.gamma) * frac
        else:
            gamma *= self.gamma

    @classmethod
    def _fields(cls, r):
        return {**super()._fields(r), "ramp": r.number("ramp", 0.0, low=0.0)}

    def to_dict(self):
        return {**super().to_dict(), "ramp": self.ramp}


@register_fault_kind
@dataclass(frozen=True, kw_only=True)
class Oscillatory(_Efficiency):
    """gamma(t) swings between 1 and its value at ``frequency`` Hz, starting at 1."""

    frequency: float
    kind: ClassVar[str] = "oscillatory"
    keys: ClassVar[tuple[str, ...]] = ("gamma", "start", "end", "frequency", "duration")

    def act(self, elapsed, gamma, bias):
        phase = 2.0 * math.pi * self.frequency * elapsed
        gamma *= 1.0 - (1.0 - self.gamma) * 0.5 * (1.0 - np.cos(phase))

    @classmethod
    def _fields(cls, r):
        fields = super()._fields(r)
        if "frequency" not in r.data:
            r.fail("frequency", "is required: the oscillation frequency in Hz, > 0")
        return {**fields, "frequency": r.number("frequency", 0.0, low=0.0, low_open=True)}

    def to_dict(self):
        return {**super().to_dict(), "frequency": self.frequency}


@register_fault_kind
@dataclass(frozen=True, kw_only=True)
class Bias(Fault):
    """Additive fault: V* = V + ``bias`` volts from ``start`` to ``end``."""

    bias: float
    start: float = 0.0
    end: float = math.inf
    kind: ClassVar[str] = "bias"
    keys: ClassVar[tuple[str, ...]] = ("bias", "start", "end", "duration")

    @property
    def gamma(self) -> float:
        return 1.0  # the efficiency is untouched

    def act(self, elapsed, gamma, bias):
        bias += self.bias

    @classmethod
    def from_table(cls, r, motor):
        if "bias" not in r.data:
            r.fail("bias", "is required: the additive voltage in volts")
        return cls(motor, bias=r.number("bias", 0.0), **_interval(r))

    def to_dict(self):
        return {**super().to_dict(), **_interval_dict(self), "bias": self.bias}


def make_fault(motor: str, kind: str = "persistent", *, plant: str = DEFAULT_PLANT,
               **fields) -> Fault:  # fmt: skip
    """A fault of a registered kind by name on a channel of ``plant``, e.g.
    ``make_fault(motor, "incipient", gamma=0.7, start=30.0, ramp=20.0)``."""
    get_plant(plant).spec.index(motor)  # ValueError naming the channels
    if kind not in FAULT_KINDS:
        raise ValueError(f"kind must be one of {', '.join(FAULT_KINDS)}, got {kind!r}")
    return FAULT_KINDS[kind](motor, **fields)


def fault_profiles(faults, t: np.ndarray, motors: tuple[str, ...]):
    """Per-sample truth for every channel at the sorted times ``t``.

    Returns
    -------
    gamma, bias : ndarray, shape (len(motors), len(t))
        Efficiency and additive bias (input unit), one row per channel of ``motors``.
    active : ndarray of bool, shape (len(motors), len(t))
        Whether each channel is inside a fault interval.
    """
    n, m = t.shape[0], len(motors)
    gamma = np.ones((m, n))
    bias = np.zeros((m, n))
    active = np.zeros((m, n), dtype=bool)
    for f in faults:
        if f.motor not in motors:
            raise ValueError(f"motor must be one of {', '.join(motors)}, got {f.motor!r}")
        row = motors.index(f.motor)
        f.apply(t, gamma[row], bias[row], active[row])
    return gamma, bias, active
