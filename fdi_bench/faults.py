"""Motor fault profiles over time and the ground truth they imply.

A fault acts on the voltage that reaches one motor: V* = gamma(t) V + b(t). The paper's
abrupt voltage drop (2)-(3) is ``persistent``; Remark 1's intermittent, oscillatory and
incipient faults and the abstract's additive faults are the other kinds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["MOTORS", "KINDS", "Fault", "FaultEvent", "fault_profiles"]

MOTORS = ("front", "back")
KINDS = ("persistent", "intermittent", "incipient", "oscillatory", "bias")


@dataclass(frozen=True)
class FaultEvent:
    """One interval during which a motor is faulty (the truth the harness scores against)."""

    motor: str
    kind: str
    start: float
    end: float  # math.inf for a fault that lasts to the end of the run


@dataclass(frozen=True)
class Fault:
    """A fault on one motor.

    Parameters
    ----------
    motor : {"front", "back"}
    kind : {"persistent", "intermittent", "incipient", "oscillatory", "bias"}
        ``persistent``: gamma from ``start`` to ``end`` (2)-(3). ``intermittent``: gamma on
        each of ``intervals`` [(on, off), ...]. ``incipient``: gamma ramps linearly from 1
        at ``start`` to its value at ``start + ramp``. ``oscillatory``: gamma(t) swings
        between 1 and its value at ``frequency`` Hz, starting at 1. ``bias``: V* = V + bias.
    gamma : float
        Remaining efficiency in (0, 1], the paper's gamma (0.7 is a 30 % drop).
    start, end : float
        Active interval in seconds; ``end`` defaults to the end of the run.
    """

    motor: str
    kind: str = "persistent"
    gamma: float = 1.0
    start: float = 0.0
    end: float = math.inf
    intervals: tuple[tuple[float, float], ...] = field(default=())
    ramp: float = 0.0
    frequency: float = 0.0
    bias: float = 0.0

    def __post_init__(self):
        if self.motor not in MOTORS:
            raise ValueError(f"motor must be one of {', '.join(MOTORS)}, got {self.motor!r}")
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {self.kind!r}")

    def segments(self) -> tuple[tuple[float, float], ...]:
        """The (start, end) intervals during which the fault acts."""
        if self.kind == "intermittent":
            return tuple((float(a), float(b)) for a, b in self.intervals)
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
            if self.kind == "bias":
                bias[seg] += self.bias
                continue
            if self.kind == "incipient" and self.ramp > 0:
                frac = np.clip((t[seg] - a) / self.ramp, 0.0, 1.0)
                gamma[seg] *= 1.0 - (1.0 - self.gamma) * frac
            elif self.kind == "oscillatory":
                phase = 2.0 * math.pi * self.frequency * (t[seg] - a)
                gamma[seg] *= 1.0 - (1.0 - self.gamma) * 0.5 * (1.0 - np.cos(phase))
            else:
                gamma[seg] *= self.gamma


def fault_profiles(faults, t: np.ndarray):
    """Per-sample truth for both motors at the sorted times ``t``.

    Returns
    -------
    gamma, bias : ndarray, shape (2, len(t))
        Efficiency and additive bias (V); row 0 is the front motor, row 1 the back.
    active : ndarray of bool, shape (2, len(t))
        Whether each motor is inside a fault interval.
    """
    n = t.shape[0]
    gamma = np.ones((2, n))
    bias = np.zeros((2, n))
    active = np.zeros((2, n), dtype=bool)
    for f in faults:
        row = MOTORS.index(f.motor)
        f.apply(t, gamma[row], bias[row], active[row])
    return gamma, bias, active
