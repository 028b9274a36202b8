"""Leaderboard metrics: small functions in one registry, with their intervals.

Each :class:`Metric` declares its name (the leaderboard column), label and unit, its
direction (higher or lower is better), where its values come from (the per-run records or
the per-event records), how they are aggregated over a group (a rate with a Wilson
interval, or a median with a bootstrap interval) and how it is shown. The leaderboard's
columns, intervals, sort keys and CSV/JSON fields all come from :data:`METRICS`.

Adding a metric is one function and one registration::

    @register_metric("peak_score", label="peak |r| [V]", unit="V", higher_is_better=False)
    def peak_score(run):               # run: fdi_bench.score.scoring.RunData
        return float(abs(run.scores).max())

The function runs once per scored run in the worker (its value is stored in the run
record under the metric's name) and the median over runs is the leaderboard cell; one that
reads only the scores and estimates, not the alarms, can say so (``scores_only=True``) and
runs once per detector and run for all its rows. Register metrics in a module that the
workers import too (a plug-in module), or run with one job.

Pooled metrics (``aggregate="pooled"``) compute their cell from all of a group's records at
once, e.g. false alarms per hour over the group's healthy time, or the delay at 1 false
alarm per hour from the runs' trade-off curves (``source="curves"``, see
:func:`fdi_bench.score.scoring.tradeoff_curve`).

The suite-wide headline ranks on any metric that can be pooled over the suite
(:attr:`Metric.poolable`): its paired differences and rank stability take the metric on
resampled runs (:meth:`Metric.resampled`), which a rate or a median gives from its values
and a pooled metric from its ``resample`` function.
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
    "poolable_metrics",
    "number_or_none",
    "median_ci",
    "weighted_medians",
    "wilson_ci",
    "cluster_wilson_ci",
    "run_clusters",
    "rate_ci",
    "TRADEOFF_FACTORS",
    "pooled_curve",
    "delay_at_rate",
    "at_rate_resampled",
    "over_budget",
    "auc_pairs",
    "channels_of",
]

AGGREGATES = ("rate", "median", "pooled")
SOURCES = ("runs", "events", "curves")
# The trade-off sweep: levels from 1/100 to 100 times the calibrated one, 20 per decade.
TRADEOFF_FACTORS = 10.0 ** (np.arange(-40, 41) / 20.0)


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
    source : {"runs", "events", "curves"}
        Which records the values come from (a group's ok runs, their fault events, or the
        runs' trade-off curves).
    values : callable
        ``values(rows)`` -> the values to aggregate, from a DataFrame of those records;
        for ``pooled``, the cell itself as ``(value, lo, hi, n)``.
    aggregate : {"rate", "median", "pooled"}
        ``rate``: fraction of true values, Wilson interval; ``median``: bootstrap interval;
        ``pooled``: ``values`` aggregates.
    interval : bool
        Whether the printed cell shows the interval.
    fmt : str
        Format of the printed value.
    tiebreak : bool
        Whether it breaks ties when ranking by another metric.
    compute : callable, optional
        ``compute(run)`` -> a float or None, evaluated per scored run in the worker and
        stored in the run record under ``name``.
    scores_only : bool
        ``compute`` reads only the run's time, scores, estimates, truth, mask and healthy
        samples (``run.alarms`` is None, ``run.events`` empty, ``run.thresholds`` None):
        evaluated once per detector and run, and its value put in every row the detector
        has there (calibration modes, evaluators).
    fields : tuple of str
        Run-record fields the metric reads (they may be missing in old records); a computed
        metric reads its own ``name``. A field with ``{m}`` is one per fault channel
        (``auc_{m}``): :meth:`fields_for` names them for a plant's channels.
    description : str
        What the column means, in one line: printed under the leaderboard.
    resample : callable, optional
        For a ``pooled`` metric, its value on resampled runs:
        ``resample(rows, clusters, weights)`` -> an array (B,), ``rows`` the records of
        its ``source``, ``clusters`` each record's run (integers 0..k-1) and ``weights``
        (B, k) how many times each run is drawn; NaN where undefined. Without it a pooled
        metric cannot be pooled over the suite: the headline does not rank by it.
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
    scores_only: bool = False
    fields: tuple[str, ...] = ()
    description: str = ""
    resample: Callable[[pd.DataFrame, np.ndarray, np.ndarray], np.ndarray] | None = None

    def __post_init__(self):
        if self.aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {', '.join(AGGREGATES)}")
        if self.source not in SOURCES:
            raise ValueError(f"source must be one of {', '.join(SOURCES)}")
        if self.aggregate == "pooled" and self.values is None:
            raise ValueError(f"pooled metric {self.name!r} needs values")
        if self.values is None and self.compute is None:
            raise ValueError(f"metric {self.name!r} needs values or compute")
        if self.values is None:  # a computed metric aggregates its own run-record column
            object.__setattr__(self, "values", _column(self.name))

    @property
    def poolable(self) -> bool:
        """Whether the metric can be pooled over the suite (and the headline rank by it):
        a rate or a median of values, or a pooled metric with a ``resample`` function."""
        return self.aggregate != "pooled" or self.resample is not None

    def resampled(self, rows: pd.DataFrame | None, clusters: np.ndarray, weights: np.ndarray):
        """The metric over ``rows`` (records of its ``source``) with the runs drawn as
        ``weights`` says: per row of ``weights`` (B, k), the value, NaN where undefined;
        ``clusters``: each record's run (0..k-1). The first row of ones is the value of the
        records as they are. ValueError for a metric that cannot be pooled."""
        if not self.poolable:
            raise ValueError(f"metric {self.name!r} cannot be pooled over the suite")
        weights = np.asarray(weights, dtype=float)
        nothing = np.full(len(weights), np.nan)
        if rows is None or not len(rows):
            return nothing
        clusters = np.asarray(clusters, dtype=int)
        if self.aggregate == "pooled":
            return np.asarray(self.resample(rows, clusters, weights), dtype=float)
        vals = list(self.values(rows))
        if len(vals) != len(rows):
            return nothing  # a plug-in metric's values that are not one per record
        if self.aggregate == "rate":
            hits = np.array([bool(v) for v in vals], dtype=float)
            return _ratio(hits, np.ones(len(hits)), clusters, weights)
        v = np.array([np.nan if number_or_none(x) is None else float(x) for x in vals])
        keep = np.isfinite(v)
        if not keep.any():
            return nothing
        return weighted_medians(v[keep], weights[:, clusters[keep]])

    def fields_for(self, motors: Sequence[str]) -> tuple[str, ...]:
        """:attr:`fields` for a plant's fault channels ``motors`` (``spec.motors``): a
        per-channel field once per channel, in their order."""
        out: list[str] = []
        for f in self.fields:
            out += [f.format(m=m) for m in motors] if "{m}" in f else [f]
        return tuple(out)

    def summarize(
        self, runs: pd.DataFrame, events: pd.DataFrame, curves: pd.DataFrame | None = None
    ):
        """(value, lo, hi, n) over one group's records."""
        rows = {"runs": runs, "events": events, "curves": curves}[self.source]
        if rows is None or not len(rows):
            return (None, None, None, 0) if self.aggregate != "rate" else wilson_ci(0, 0)
        if self.aggregate == "pooled":
            return self.values(rows)
        vals = list(self.values(rows))
        clusters = run_clusters(rows) if self.source == "events" else None
        if clusters is not None and len(clusters) != len(vals):
            clusters = None  # a plug-in metric that does not return one value per event
        if self.aggregate == "rate":
            return cluster_wilson_ci([bool(v) for v in vals], clusters)
        return median_ci(vals, clusters=clusters)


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


def poolable_metrics() -> list[str]:
    """The metrics that can be pooled over the suite (:attr:`Metric.poolable`), in
    registration order: what the headline can rank by."""
    return [m.name for m in METRICS.values() if m.poolable]


def _ratio(num, den, clusters: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per row of ``weights`` (B, k), the sum of ``num`` over the drawn runs divided by
    that of ``den`` (each record's run in ``clusters``)."""
    k = weights.shape[1]
    top = np.bincount(clusters, weights=np.asarray(num, dtype=float), minlength=k)
    bottom = np.bincount(clusters, weights=np.asarray(den, dtype=float), minlength=k)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (weights @ top) / (weights @ bottom)


def number_or_none(v):
    """None for a missing value (None or NaN, as pandas reads it), else the value."""
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else v


def channels_of(rows: pd.DataFrame, marker: str = "threshold") -> list[str]:
    """The fault channels (motors) a table's records name, in their order: from the
    per-channel ``<marker>_<channel>`` columns every record of its kind has (a run's
    ``threshold_<m>``, a trade-off curve's ``events_<m>``)."""
    head = f"{marker}_"
    found = [str(c)[len(head) :] for c in rows.columns if str(c).startswith(head)]
    if found:
        return found
    from fdi_bench.sim.plant import get_plant  # records that name none: the default plant

    return list(get_plant().spec.motors)


def motor_means(prefix: str) -> Callable[[pd.DataFrame], list]:
    """Per run, the mean of ``<prefix>_<m>`` over the channels m where defined."""

    def values(runs: pd.DataFrame) -> list:
        cols = [runs[f"{prefix}_{m}"] for m in channels_of(runs) if f"{prefix}_{m}" in runs]
        out = []
        for row in zip(*cols, strict=True) if cols else ((),) * len(runs):
            vals = [x for x in (number_or_none(v) for v in row) if x is not None]
            out.append(float(np.mean(vals)) if vals else None)
        return out

    return values


def _column(name: str) -> Callable[[pd.DataFrame], list]:
    return lambda rows: [number_or_none(v) for v in rows[name]]


def _detected_delays(events: pd.DataFrame) -> list:
    """Per event, its delay if detected, else None (one value per event, so that the
    interval can resample the events' runs)."""
    detected = events["detected"].astype(bool)
    return [number_or_none(d) if det else None
            for det, d in zip(detected, events["delay"], strict=True)]  # fmt: skip


def run_clusters(rows: pd.DataFrame) -> np.ndarray | None:
    """Per record, the index of its run (case and seed): the unit the intervals resample,
    as the events of one run share its noise and thresholds. None without those columns."""
    if rows is None or not len(rows):
        return None
    if "_run" in rows:  # computed once for the whole table
        return rows["_run"].to_numpy()
    if "case" not in rows or "seed" not in rows:
        return None
    keys = rows["case"].astype(str) + "\0" + rows["seed"].astype(str)
    return pd.factorize(keys)[0]


def _estimate_noise(run) -> float | None:
    """Standard deviation of the fault estimates dV over the run's healthy, settled
    samples (no fault, off transitions), mean over the motors; None without estimates."""
    healthy = run.healthy
    if healthy is None:
        healthy = run.mask & ~np.any(run.truth, axis=1)
    vals = [np.std(run.estimates[name][healthy]) for name in run.channels.estimate_names
            if name in run.estimates]  # fmt: skip
    if not vals or healthy.sum() < 2:
        return None
    return float(np.mean(vals))


def _false_alarms_per_hour(runs: pd.DataFrame):
    counts = [number_or_none(v) for v in runs["false_alarms"]]
    hours = [number_or_none(v) for v in runs["healthy_minutes"]]
    pairs = [(c, h / 60.0) for c, h in zip(counts, hours, strict=True) if c is not None and h]
    return rate_ci([c for c, _ in pairs], [h for _, h in pairs])


def _false_alarms_per_hour_resampled(runs: pd.DataFrame, clusters, weights) -> np.ndarray:
    fa = [number_or_none(v) or 0.0 for v in runs["false_alarms"]]
    hours = [(number_or_none(v) or 0.0) / 60.0 for v in runs["healthy_minutes"]]
    return _ratio(fa, hours, clusters, weights)


def auc_pairs(runs: pd.DataFrame) -> np.ndarray:
    """The runs' AUCs, (runs, motors), NaN where a motor's is not defined (its run has no
    faulty or no healthy sample of it)."""
    cols = [f"auc_{m}" for m in channels_of(runs) if f"auc_{m}" in runs]
    out = np.full((len(runs), len(cols)), np.nan)
    for j, c in enumerate(cols):
        out[:, j] = [np.nan if number_or_none(v) is None else float(v) for v in runs[c]]
    return out


def _auc_pooled(runs: pd.DataFrame, n_boot: int = 1000, seed: int = 0):
    """The mean AUC over every (run, motor) pair where it is defined, with a bootstrap
    interval resampling runs; (mean, lo, hi, pairs). The headline pools it the same way."""
    pairs = auc_pairs(runs)
    ok = np.isfinite(pairs)
    if not ok.any():
        return None, None, None, 0
    sums, counts = np.where(ok, pairs, 0.0).sum(1), ok.sum(1).astype(float)
    mean = float(sums.sum() / counts.sum())
    clusters = run_clusters(runs)
    k = int(clusters.max()) + 1 if clusters is not None and len(clusters) else len(runs)
    if clusters is None:
        clusters = np.arange(len(runs))
    if k < 2:
        return mean, None, None, int(ok.sum())
    s_cl = np.bincount(clusters, weights=sums, minlength=k)
    n_cl = np.bincount(clusters, weights=counts, minlength=k)
    w = np.random.default_rng(seed).multinomial(k, np.full(k, 1.0 / k), size=n_boot)
    with np.errstate(invalid="ignore", divide="ignore"):
        boots = (w @ s_cl) / (w @ n_cl)
    boots = boots[np.isfinite(boots)]
    return mean, float(np.quantile(boots, 0.025)), float(np.quantile(boots, 0.975)), int(ok.sum())


def _auc_resampled(runs: pd.DataFrame, clusters, weights) -> np.ndarray:
    pairs = auc_pairs(runs)
    ok = np.isfinite(pairs)
    return _ratio(np.where(ok, pairs, 0.0).sum(1), ok.sum(1), clusters, weights)


def _false_alarm_time_resampled(runs: pd.DataFrame, clusters, weights) -> np.ndarray:
    if "false_alarm_seconds" not in runs:
        return np.full(len(weights), np.nan)
    pairs = [(number_or_none(s), number_or_none(m)) for s, m in
             zip(runs["false_alarm_seconds"], runs["healthy_minutes"], strict=True)]  # fmt: skip
    seconds = [s if s is not None and m else 0.0 for s, m in pairs]
    healthy = [m * 60.0 if s is not None and m else 0.0 for s, m in pairs]
    return _ratio(seconds, healthy, clusters, weights)


def _false_alarm_time(runs: pd.DataFrame):
    """Pooled false-alarm seconds over pooled healthy seconds; (fraction, None, None, n)."""
    if "false_alarm_seconds" not in runs:
        return None, None, None, 0
    pairs = [(number_or_none(s), number_or_none(m)) for s, m in
             zip(runs["false_alarm_seconds"], runs["healthy_minutes"], strict=True)]  # fmt: skip
    pairs = [(s, m * 60.0) for s, m in pairs if s is not None and m]
    total = sum(h for _, h in pairs)
    if not pairs or total <= 0:
        return None, None, None, len(pairs)
    return sum(s for s, _ in pairs) / total, None, None, len(pairs)


def over_budget(lo, budget: float | None) -> bool:
    """Whether a false-alarm rate's interval lies wholly above ``budget`` (its lower end
    above it): the row is then ranked after every row that is not."""
    lo = number_or_none(lo)
    return budget is not None and lo is not None and lo > budget


for _m in (
    Metric("detection_rate", "detection rate", source="events", aggregate="rate",
           values=_column("detected"), fmt="{:.2f}",
           description="fault events in which the faulty motor's alarm rose after the onset "
           "and before the event ended (an alarm already on is no detection; 95 % Wilson "
           "interval on the effective number of events, runs as the unit)"),
    Metric("median_delay_s", "median delay [s]", "s", False, source="events",
           values=_detected_delays, fmt="{:.3f}",
           description="median time from fault onset to that rise of the faulty motor's "
           "alarm, over detected events (bootstrap over runs)"),
    Metric("isolation_accuracy", "isolation", source="events", aggregate="rate",
           values=_column("isolated"), fmt="{:.2f}",
           description="fault events during which the alarm pattern (which motors alarm) was "
           "exactly the true one at some moment"),
    Metric("carried_rate", "carried", higher_is_better=False, source="events",
           aggregate="rate", values=lambda ev: [bool(number_or_none(v)) for v in
                                               ev.get("carried", [False] * len(ev))],
           fmt="{:.2f}", tiebreak=False,
           description="fault events whose motor's alarm was already on when they began "
           "(carried from an earlier event): no detection, unless that alarm fell and rose "
           "again before the event ended"),
    Metric("false_alarms_per_min", "false alarms/min", "1/min", False,
           values=_column("false_alarms_per_min"), fmt="{:.2f}",
           fields=("false_alarms_per_min",),
           description="per run, onsets of either motor's alarm in fault-free settled time, "
           "per minute of it; the median over runs"),
    Metric("false_alarms_per_hour", "false alarms/h", "1/h", False,
           values=_false_alarms_per_hour, aggregate="pooled", fmt="{:.3g}", tiebreak=False,
           fields=("false_alarms", "healthy_minutes"),
           resample=_false_alarms_per_hour_resampled,
           description="the same onsets pooled over the group's healthy time, per hour "
           "(negative binomial profile interval, runs as the unit; Garwood's for none)"),
    Metric("false_alarm_time", "FA time", values=_false_alarm_time, aggregate="pooled",
           higher_is_better=False, interval=False, fmt="{:.3f}", tiebreak=False,
           fields=("false_alarm_seconds", "healthy_minutes"),
           resample=_false_alarm_time_resampled,
           description="fraction of the group's settled healthy time with the monitor in "
           "false alarm: false-alarm episodes, and alarms carried out of a fault for longer "
           "than the suite's clearing allowance"),
    Metric("auc", "AUC", values=_auc_pooled, aggregate="pooled", fmt="{:.3f}",
           fields=("auc_{m}",), resample=_auc_resampled,
           description="area under the ROC curve of |score| against the motor's fault "
           "indicator, per motor and run, averaged over every run and motor where it is "
           "defined (0.5 is chance, 1 perfect; bootstrap over runs)"),
    Metric("estimate_rmse_V", "dV RMSE [V]", "V", False, values=motor_means("estimate_rmse"),
           interval=False, fmt="{:.2f}", tiebreak=False,
           fields=("estimate_rmse_{m}",),
           description="RMS error of the estimates dV of each fault channel against the true "
           "applied-minus-commanded input"),
    Metric("estimate_noise_V", "dV noise [V]", "V", False, compute=_estimate_noise,
           scores_only=True, interval=False, fmt="{:.3f}", tiebreak=False,
           description="standard deviation of the dV estimates in healthy, settled time"),
    Metric("us_per_sample", "us/sample", "us", False, values=_column("us_per_sample"),
           interval=False, fmt="{:.3f}", fields=("us_per_sample",), tiebreak=False,
           description="the detector's median run time per sample, in microseconds"),
    Metric("evaluator_us_per_sample", "eval us/sample", "us", False,
           values=_column("evaluator_us_per_sample"), interval=False, fmt="{:.3f}",
           fields=("evaluator_us_per_sample",), tiebreak=False,
           description="an evaluator row's median evaluator time per settled sample, in "
           "microseconds, apart from the detector's (-: the suite's rule at its own "
           "thresholds)"),
    Metric("detection_at_1_per_hour", "detected @1 FA/h", source="curves",
           values=lambda c: delay_at_rate(c, 1.0, "detection"), aggregate="pooled",
           fmt="{:.2f}", tiebreak=False,
           resample=lambda c, cl, w: at_rate_resampled(c, cl, w, 1.0, "detection"),
           description="detection rate with the row's level moved to where the group has at "
           "most 1 false alarm per hour"),
    Metric("delay_at_1_per_hour_s", "mean delay @1 FA/h [s]", "s", False, source="curves",
           values=lambda c: delay_at_rate(c, 1.0, "delay"), aggregate="pooled",
           fmt="{:.3f}", tiebreak=False,
           resample=lambda c, cl, w: at_rate_resampled(c, cl, w, 1.0, "delay"),
           description="mean delay of the detected events at that level"),
):  # fmt: skip
    register_metric(_m)


# ---------------------------------------------------------------------------------------
# Intervals


def median_ci(
    values, level: float = 0.95, n_boot: int = 2000, seed: int = 0, clusters=None
):  # fmt: skip
    """Median and a percentile-bootstrap interval; (median, lo, hi, n) ignoring None/NaN.

    With ``clusters`` (one integer per value: its run), the bootstrap resamples whole
    clusters, as values of one run are not independent draws; values that all come from
    one cluster get no interval (lo and hi None).
    """
    keep = [i for i, x in enumerate(values) if x is not None and np.isfinite(x)]
    v = np.asarray([values[i] for i in keep], dtype=float)
    n = v.size
    if n == 0:
        return None, None, None, 0
    med = float(np.median(v))
    if n == 1:
        return med, med, med, 1
    rng = np.random.default_rng(seed)
    a = (1 - level) / 2
    if clusters is None:
        boots = np.median(v[rng.integers(0, n, size=(n_boot, n))], axis=1)
        return med, float(np.quantile(boots, a)), float(np.quantile(boots, 1 - a)), n
    _, cl = np.unique(np.asarray(clusters)[keep], return_inverse=True)
    k = int(cl.max()) + 1
    if k < 2:  # all from one run: resampling runs cannot tell how far the median may be
        return med, None, None, n
    weights = rng.multinomial(k, np.full(k, 1.0 / k), size=n_boot)
    boots = weighted_medians(v, weights[:, cl])
    boots = boots[np.isfinite(boots)]
    return med, float(np.quantile(boots, a)), float(np.quantile(boots, 1 - a)), n


def weighted_medians(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per row of ``weights`` (B, n): the median of ``values`` with each value repeated
    its (integer) weight times; NaN for a row of zero weight."""
    order = np.argsort(values, kind="stable")
    v, w = values[order], weights[:, order].astype(float)
    cum = np.cumsum(w, axis=1)
    half = cum[:, -1:] / 2.0
    lo = np.argmax(cum >= half, axis=1)  # the two middle values of the repeated sample
    hi = np.argmax(cum > half, axis=1)
    out = 0.5 * (v[lo] + v[hi])
    out[cum[:, -1] <= 0] = np.nan
    return out


def cluster_wilson_ci(outcomes, clusters=None, level: float = 0.95):
    """Rate of true ``outcomes`` and a Wilson interval on the effective number of
    outcomes; (rate, lo, hi, n).

    Outcomes of one cluster (the events of one run) are correlated: the interval uses
    n_eff = n / deff, Kish's design effect deff = var_cluster / var_binomial from the
    spread of the clusters' rates (the ratio estimator's cluster-robust variance), kept
    between 1 and n / (number of clusters). When every outcome is the same, or all come
    from one cluster, there is no spread to measure and n_eff is the number of clusters
    (the outcomes of a run taken to move together). Without clusters, or one outcome per
    cluster, it is Wilson's interval.
    """
    x = np.asarray(outcomes, dtype=bool)
    n = x.size
    if n == 0:
        return None, None, None, 0
    p = float(x.mean())
    if clusters is None:
        return wilson_ci(int(x.sum()), n, level)
    _, cl = np.unique(np.asarray(clusters), return_inverse=True)
    k = int(cl.max()) + 1
    if k == n:
        return wilson_ci(int(x.sum()), n, level)
    if 0.0 < p < 1.0 and k >= 2:
        hits = np.bincount(cl, weights=x.astype(float), minlength=k)
        sizes = np.bincount(cl, minlength=k).astype(float)
        var_cluster = k / (k - 1) * float(np.sum((hits - p * sizes) ** 2)) / (n * n)
        deff = var_cluster / (p * (1.0 - p) / n)
    else:
        deff = n / k
    deff = min(max(deff, 1.0), n / k)
    n_eff = n / deff
    _, lo, hi, _ = wilson_ci(p * n_eff, n_eff, level)
    return p, lo, hi, n


def wilson_ci(successes: float, n: float, level: float = 0.95):
    """Rate and Wilson score interval; (rate, lo, hi, n). ``successes`` and ``n`` may be
    effective (non-integer) counts."""
    from scipy import stats  # here: scipy.stats takes ~0.5 s to import

    if n == 0:
        return None, None, None, 0
    z = stats.norm.ppf(1 - (1 - level) / 2)
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return p, max(0.0, centre - half), min(1.0, centre + half), n


# The negative-binomial interval's grids: the dispersion (log, 4 points per unit) and the
# rate (log, around the estimate, 10 points per unit).
_LOG_DISPERSION = np.linspace(-8.0, 5.0, 53)
_LOG_RATE = np.linspace(-6.0, 6.0, 121)


def _nb_profiles(c: np.ndarray, x: np.ndarray, rates: np.ndarray):
    """The log-likelihood of the rates, maximized over the dispersion on its grid, for the
    two negative binomials of run counts ``c`` with exposures ``x``: NB2 (variance m +
    alpha m^2: runs whose rates differ) and NB1 (variance m (1 + delta): alarms in bursts
    within a run); each at least Poisson's (dispersion 0)."""
    from scipy.special import gammaln

    disp = np.exp(_LOG_DISPERSION)
    inv = 1.0 / disp
    m = rates[:, None] * x[None, :]  # (rates, runs)
    log_c_factorial = gammaln(c + 1).sum()
    counts_log_m = (c[None, :] * np.log(m)).sum(1)
    poisson = counts_log_m - m.sum(1) - log_c_factorial
    fixed = (gammaln(c[None, :] + inv[:, None]) - gammaln(inv)[:, None]).sum(1)
    fixed += c.size * inv * np.log(inv) - log_c_factorial
    nb2 = (
        fixed[None, :]
        + counts_log_m[:, None]
        - (
            (inv[None, :, None] + c[None, None, :]) * np.log(inv[None, :, None] + m[:, None, :])
        ).sum(2)
    )
    # lgamma(c + size) - lgamma(size) is 0 for a run without alarms: only the others'.
    hit = c > 0
    size = m[:, None, hit] / disp[None, :, None]
    nb1 = (gammaln(c[None, None, hit] + size) - gammaln(size)).sum(2) - log_c_factorial
    nb1 += -(m.sum(1)[:, None] / disp[None, :]) * np.log1p(disp)[None, :]
    nb1 += c.sum() * np.log(disp / (1 + disp))[None, :]
    return np.maximum(nb2.max(1), poisson), np.maximum(nb1.max(1), poisson)


def rate_ci(counts, exposures, level: float = 0.95):
    """Pooled rate sum(counts) / sum(exposures) and its interval, the run as the unit;
    (rate, lo, hi, n).

    Each record's count (a run's alarm onsets) is negative binomial with mean rate x its
    exposure and one dispersion for all records: NB1 (variance m (1 + delta): alarms that
    come in bursts within a run) or NB2 (variance m + alpha m^2: runs that alarm more than
    others), whichever fits the counts better (Poisson is their common limit). The
    interval is the rate's profile likelihood interval in that model (deviance below the
    chi^2_1 quantile; the dispersion maximized at each rate, on a grid). A zero count keeps
    Garwood's exact Poisson interval [0, chi^2_(2, 1 - a/2) / (2 T)] (3.69 / T at 95 %).
    Checked by simulation: 92-98 % coverage of 95 % intervals on runs with bursts of alarms
    and on runs of unequal rates (``tests/score/test_metrics.py``).
    """
    from scipy import stats

    c = np.asarray(counts, dtype=float)
    x = np.asarray(exposures, dtype=float)
    total, exposure = float(c.sum()), float(x.sum())
    n = int(c.size)
    if c.size == 0 or exposure <= 0:
        return None, None, None, n
    rate = total / exposure
    if total == 0:
        return 0.0, 0.0, float(stats.chi2.ppf(1 - (1 - level) / 2, 2) / 2 / exposure), n
    keep = x > 0
    nb2, nb1 = _nb_profiles(c[keep], x[keep], rate * np.exp(_LOG_RATE))
    profile = nb2 if nb2.max() >= nb1.max() else nb1
    deviance = 2.0 * (profile.max() - profile)
    crit = float(stats.chi2.ppf(level, 1))
    mid = int(np.argmax(profile))

    def crossing(step: int) -> float:
        j = mid
        while 0 <= j + step < len(_LOG_RATE):
            if deviance[j + step] > crit:  # interpolated in log rate
                x0, x1 = _LOG_RATE[j], _LOG_RATE[j + step]
                y0, y1 = deviance[j], deviance[j + step]
                return float(rate * math.exp(x0 + (crit - y0) * (x1 - x0) / (y1 - y0)))
            j += step
        return 0.0 if step < 0 else math.inf  # past the grid: unbounded there

    return rate, crossing(-1), crossing(+1), n


def _curve_arrays(curves: pd.DataFrame) -> dict[str, np.ndarray]:
    """A group's trade-off curves as arrays (records x factors), motors summed."""

    def mat(col):
        return np.array([list(v) for v in curves[col]], dtype=float)

    return {
        "false_alarms": mat("false_alarms"),
        "hours": curves["healthy_hours"].to_numpy(dtype=float),
        "events": (curves["events_front"] + curves["events_back"]).to_numpy(dtype=float),
        "detected": mat("detected_front") + mat("detected_back"),
        "delay_sum": mat("delay_sum_front") + mat("delay_sum_back"),
    }


def pooled_curve(curves: pd.DataFrame) -> pd.DataFrame:
    """The group's trade-off curve: per factor, false alarms per hour over the pooled
    healthy time, the detection rate and the mean delay of detected events; for the
    monitor (an alarm of either motor, events of both) and per motor (``_front``,
    ``_back``: that motor's alarms and events)."""
    a = _curve_arrays(curves)
    hours = a["hours"].sum()

    def part(fa, det, dsum, n_ev, suffix=""):
        with np.errstate(invalid="ignore", divide="ignore"):
            return {
                f"false_alarms{suffix}": fa,
                f"false_alarms_per_hour{suffix}": fa / hours if hours > 0 else np.nan,
                f"events{suffix}": n_ev,
                f"detection_rate{suffix}": det / n_ev if n_ev else np.nan,
                f"mean_delay_s{suffix}": np.where(det > 0, dsum / np.maximum(det, 1), np.nan),
            }

    cols = {"factor": TRADEOFF_FACTORS, "healthy_hours": hours}
    cols |= part(a["false_alarms"].sum(0), a["detected"].sum(0), a["delay_sum"].sum(0),
                 a["events"].sum())  # fmt: skip

    def total(col):
        return np.array([list(v) for v in curves[col]], dtype=float).sum(0)

    for m in channels_of(curves, "events"):
        fa, det, dsum = (total(f"{c}_{m}") for c in ("false_alarms", "detected", "delay_sum"))
        cols |= part(fa, det, dsum, float(curves[f"events_{m}"].sum()), f"_{m}")
    return pd.DataFrame(cols)


def _at_rate(fa, hours, det, dsum, n_ev, per_hour):
    """Per bootstrap row: the lowest factor from which on the pooled false-alarm rate stays
    within ``per_hour``, and the detection rate and mean delay there (NaN if none)."""
    ok = fa <= per_hour * hours[:, None]
    from_here = np.flip(np.logical_and.accumulate(np.flip(ok, 1), 1), 1)
    valid = from_here.any(1) & (hours > 0)
    j = np.argmax(from_here, 1)
    rows = np.arange(len(j))
    d, s = det[rows, j], dsum[rows, j]
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(valid & (n_ev > 0), d / n_ev, np.nan)
        delay = np.where(valid & (d > 0), s / d, np.nan)
    return rate, delay


def at_rate_resampled(
    curves: pd.DataFrame, clusters, weights, per_hour: float = 1.0, what: str = "delay"
) -> np.ndarray:
    """:func:`delay_at_rate`'s value with the runs drawn as ``weights`` (B, k) says
    (``clusters``: each curve's run): per row, the detection rate or mean delay at
    ``per_hour`` false alarms per hour of the drawn runs, NaN where there is none."""
    a = _curve_arrays(curves)
    w = np.asarray(weights, dtype=float)[:, np.asarray(clusters, dtype=int)]
    fa, hours, det, dsum, ev = (
        w @ a[k] for k in ("false_alarms", "hours", "detected", "delay_sum", "events")
    )
    return _at_rate(fa, hours, det, dsum, ev, per_hour)[0 if what == "detection" else 1]


def delay_at_rate(
    curves: pd.DataFrame, per_hour: float = 1.0, what: str = "delay",
    level: float = 0.95, n_boot: int = 1000, seed: int = 0,
):  # fmt: skip
    """Detection rate or mean delay at ``per_hour`` false alarms per hour, from a group's
    trade-off curves, with a bootstrap interval over the runs; (value, lo, hi, n events).

    The level is the lowest factor of the sweep from which on the group's false alarms per
    hour of healthy time stay within ``per_hour`` (with less than an hour of healthy time,
    that is where no false alarm is left). None when the group has no healthy time (or no
    detected event, for the delay).
    """
    a = _curve_arrays(curves)
    n_ev = int(a["events"].sum())
    args = (a["false_alarms"], a["hours"], a["detected"], a["delay_sum"], a["events"])
    pick = 0 if what == "detection" else 1

    def stat(w):  # w: (B, runs) bootstrap counts
        fa, hours, det, dsum, ev = (w @ x for x in args)
        return _at_rate(fa, hours, det, dsum, ev, per_hour)[pick]

    value = float(stat(np.ones((1, len(curves))))[0])
    if not math.isfinite(value):
        return None, None, None, n_ev
    rng = np.random.default_rng(seed)
    w = rng.multinomial(len(curves), np.full(len(curves), 1.0 / len(curves)), size=n_boot)
    boots = stat(w.astype(float))
    boots = boots[np.isfinite(boots)]
    if boots.size == 0:
        return value, None, None, n_ev
    q = (1 - level) / 2
    return value, float(np.quantile(boots, q)), float(np.quantile(boots, 1 - q)), n_ev
