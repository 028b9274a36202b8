"""What a suite run hands to the report: :class:`Results`, and typed keys of its series.

No numba, no harness: ``fdi_bench.report`` reads these without loading the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fdi_bench.sim.plant import DEFAULT_PLANT

__all__ = ["Results", "SeriesKey"]


def _escape(part: str) -> str:
    return part.replace("%", "%25").replace("|", "%7C")


def _unescape(part: str) -> str:
    return part.replace("%7C", "|").replace("%25", "%")


@dataclass(frozen=True)
class SeriesKey:
    """Which decimated signal of a run a series is (seed 0 of each case).

    ``kind`` is ``time``, ``states``, ``inputs``, ``events`` (per case), ``scores``,
    ``thr`` (per case and detector) or ``roc`` (per case, detector and motor).
    """

    kind: str
    case: str
    detector: str = ""
    motor: str = ""

    def encode(self) -> str:
        """The key as one string (``|``-separated; ``|`` and ``%`` in names escaped), the
        member name in ``series.npz``."""
        parts = [self.kind, self.case, self.detector, self.motor]
        while parts and parts[-1] == "":
            parts.pop()
        return "|".join(_escape(p) for p in parts)

    @classmethod
    def decode(cls, text: str) -> SeriesKey:
        return cls(*[_unescape(p) for p in text.split("|")])


@dataclass
class Results:
    """Everything a suite run produced; ``report`` renders it and saves it.

    ``meta["plant"]`` is the kind of the plant the suite scores (its channel names and
    tables are ``fdi_bench.sim.plant.get_plant(kind).spec``'s); results that name none
    (folders written before plants had names) are the default plant's.
    """

    suite: str
    meta: dict
    runs: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    closed_loop: list[dict] = field(default_factory=list)
    thresholds: list[dict] = field(default_factory=list)
    curves: list[dict] = field(default_factory=list)  # per run: the trade-off sweep
    series: dict[SeriesKey, np.ndarray] = field(default_factory=dict)
    # Tables the report computed from these records (the leaderboard is drawn into
    # several files), keyed by what they depend on; not part of the results themselves.
    memo: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        self.meta.setdefault("plant", DEFAULT_PLANT)

    @property
    def plant(self) -> str:
        """The kind of the plant these results score (``meta["plant"]``)."""
        return str(self.meta["plant"])

    def memoized(self, key: tuple, compute):
        """``compute()``, once per ``key`` and state of the record lists."""
        full = (*key, len(self.runs), len(self.events), len(self.curves))
        if full not in self.memo:
            self.memo[full] = compute()
        return self.memo[full]

    def cases_with_series(self) -> list[str]:
        """Cases whose signals were kept, in run order."""
        return [k.case for k in self.series if k.kind == "time"]
