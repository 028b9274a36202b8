"""Leaderboard metrics: small functions in one registry, with their intervals.

Each :class:`Metric` declares its name (the leaderboard column), label and unit, its
direction (higher or lower is better), where its values come from (the per-run records or
the per-event records), how they are aggregated over a group (a rate with a Wilson
interval, or a median with a bootstrap interval) and how it is shown. The leaderboard's
columns, intervals, sort keys and CSV/JSON fields all come from :data:`METRICS`.

Adding a metric is one function and one registration::

    @register_metric("peak_score", label="peak |r| [V]", unit="V", higher_is_better=False)
    def peak_score(run):               # run: fdi_bench.bench.scoring.RunData
        return float(abs(run.scores).max())

The function runs once per scored run in the worker (its value is stored in the run
record under the metric's name) and the median over runs is the leaderboard cell. Register
metrics in a module that the workers import too (a plug-in module), or run with one job.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = [
    "Metric",
    "METRICS",
    "register_metric",
    "unregister_metric",
    "sort_keys",
    "number_or_none",
    "median_ci",
    "wilson_ci",
]

AGGREGATES = ("rate", "median")


@dataclass(frozen=True)
class Metric:
    """One leaderboard column.

    Parameters
    ----------
    name : str
        Column name in the leaderboard (and in run records, for computed metrics).
    label : str
        Header of the printed table, unit included, e.g. ``"median delay [s]"``.
    unit : str
        SI unit of the value (``""`` for rates and ratios).
    higher_is_better : bool
        Direction, for ranking.
    source : {"runs", "events"}
        Which records the values come from (a group's ok runs, or their fault events).
    values : callable
        ``values(rows)`` -> the values to aggregate, from a DataFrame of those records.
    aggregate : {"rate", "median"}
        ``rate``: fraction of true values, Wilson interval; ``median``: bootstrap interval.
    interval : bool
        Whether the printed cell shows the interval.
    fmt : str
        Format of the printed value.
    tiebreak : bool
        Whether it breaks ties when ranking by another metric.
    compute : callable, optional
        ``compute(run)`` -> a float or None, evaluated per scored run in the worker and
        stored in the run record under ``name``.
    fields : tuple of str
        Run-record fields the metric reads (they may be missing in old records); a computed
        metric reads its own ``name``.
    """

    name: str
    label: str
    unit: str = ""
    higher_is_better: bool = True
    source: str = "runs"
    values: Callable[[pd.DataFrame], Sequence] | None = None
    aggregate: str = "median"
    interval: bool = True
    fmt: str = "{:.3g}"
    tiebreak: bool = True
    compute: Callable | None = None
    fields: tuple[str, ...] = ()

    def __post_init__(self):
        if self.aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {', '.join(AGGREGATES)}")
        if self.source not in ("runs", "events"):
            raise ValueError("source must be 'runs' or 'events'")
        if self.values is None and self.compute is None:
            raise ValueError(f"metric {self.name!r} needs values or compute")
        if self.values is None:  # a computed metric aggregates its own run-record column
            object.__setattr__(self, "values", _column(self.name))

    def summarize(self, runs: pd.DataFrame, events: pd.DataFrame):
        """(value, lo, hi, n) over one group's records."""
        rows = runs if self.source == "runs" else events
        vals = list(self.values(rows)) if len(rows) else []
        if self.aggregate == "rate":
            return wilson_ci(int(sum(bool(v) for v in vals)), len(vals))
        return median_ci(vals)


METRICS: dict[str, Metric] = {}


def register_metric(name: str | Metric, **kw):
    """Register a :class:`Metric`; as a decorator, the function is its ``compute``."""
    if isinstance(name, Metric):
        METRICS[name.name] = name
        return name

    def deco(fn):
        METRICS[name] = Metric(name, compute=fn, **kw)
        return fn

    return deco


def unregister_metric(name: str) -> None:
    METRICS.pop(name, None)


def sort_keys() -> dict[str, bool]:
    """Metric name -> True if larger is better, in registration order."""
    return {m.name: m.higher_is_better for m in METRICS.values()}


def number_or_none(v):
    """None for a missing value (None or NaN, as pandas reads it), else the value."""
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else v


def motor_means(prefix: str) -> Callable[[pd.DataFrame], list]:
    """Per run, the mean of ``<prefix>_front`` and ``<prefix>_back`` where defined."""

    def values(runs: pd.DataFrame) -> list:
        out = []
        for a, b in zip(runs[f"{prefix}_front"], runs[f"{prefix}_back"], strict=True):
            vals = [x for x in (number_or_none(a), number_or_none(b)) if x is not None]
            out.append(float(np.mean(vals)) if vals else None)
        return out

    return values


def _column(name: str) -> Callable[[pd.DataFrame], list]:
    return lambda rows: [number_or_none(v) for v in rows[name]]


def _detected_delays(events: pd.DataFrame) -> list:
    return events.loc[events["detected"].astype(bool), "delay"].tolist()


for _m in (
    Metric("detection_rate", "detection rate", source="events", aggregate="rate",
           values=_column("detected"), fmt="{:.2f}"),
    Metric("median_delay_s", "median delay [s]", "s", False, source="events",
           values=_detected_delays, fmt="{:.3f}"),
    Metric("isolation_accuracy", "isolation", source="events", aggregate="rate",
           values=_column("isolated"), fmt="{:.2f}"),
    Metric("false_alarms_per_min", "false alarms/min", "1/min", False,
           values=_column("false_alarms_per_min"), fmt="{:.2f}",
           fields=("false_alarms_per_min",)),
    Metric("auc", "AUC", values=motor_means("auc"), fmt="{:.3f}",
           fields=("auc_front", "auc_back")),
    Metric("estimate_rmse_V", "dV RMSE [V]", "V", False, values=motor_means("estimate_rmse"),
           interval=False, fmt="{:.2f}", tiebreak=False,
           fields=("estimate_rmse_front", "estimate_rmse_back")),
    Metric("us_per_sample", "us/sample", "us", False, values=_column("us_per_sample"),
           interval=False, fmt="{:.3f}", fields=("us_per_sample",)),
):  # fmt: skip
    register_metric(_m)


# ---------------------------------------------------------------------------------------
# Intervals


def median_ci(values, level: float = 0.95, n_boot: int = 2000, seed: int = 0):
    """Median and a percentile-bootstrap interval; (median, lo, hi, n) ignoring None/NaN."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    n = v.size
    if n == 0:
        return None, None, None, 0
    med = float(np.median(v))
    if n == 1:
        return med, med, med, 1
    rng = np.random.default_rng(seed)
    boots = np.median(v[rng.integers(0, n, size=(n_boot, n))], axis=1)
    a = (1 - level) / 2
    return med, float(np.quantile(boots, a)), float(np.quantile(boots, 1 - a)), n


def wilson_ci(successes: int, n: int, level: float = 0.95):
    """Rate and Wilson score interval; (rate, lo, hi, n)."""
    from scipy import stats  # here: scipy.stats takes ~0.5 s to import

    if n == 0:
        return None, None, None, 0
    z = stats.norm.ppf(1 - (1 - level) / 2)
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return p, max(0.0, centre - half), min(1.0, centre + half), n
