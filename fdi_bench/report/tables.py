"""Tables computed from the records of a suite run (never from traces).

Rows are detector x scenario group; the columns are the registered metrics
(:mod:`fdi_bench.score.metrics`): rates carry a Wilson 95 % interval, medians a bootstrap
95 % interval over runs (or events), with the number of runs. ``oracle`` and ``no-alarm``
bound every group and are marked as references, not ranked.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from fdi_bench.report.sections import spec_of
from fdi_bench.score.metrics import (
    METRICS,
    TRADEOFF_FACTORS,
    channels_of,
    median_ci,
    over_budget,
    pooled_curve,
    rate_ci,
    run_clusters,
    sort_keys,
)
from fdi_bench.score.metrics import number_or_none as _num
from fdi_bench.score.results import Results

__all__ = [
    "leaderboard",
    "of_level",
    "suite_budget",
    "resolve_level",
    "tiebreaks",
    "with_status",
    "closed_loop_table",
    "intermittent_table",
    "targets_table",
    "tradeoff_table",
]


def with_status(runs: pd.DataFrame, fields: tuple[str, ...] = ()) -> pd.DataFrame:
    """The run records with a ``status`` (records written before statuses existed count
    as ok) and every column the metrics read, and ``fields`` (a plant's own tables'),
    present (None where a record lacks it: failed runs have no metrics).

    Parameters
    ----------
    runs : DataFrame
        Run records (``Results.runs``).
    fields : tuple of str
        More columns to make sure of.

    Returns
    -------
    DataFrame
        A copy with ``status``, ``reason``, ``reference`` and ``diverged`` filled.
    """
    runs = runs.copy()
    if "status" not in runs:
        runs["status"] = "ok"
    runs["status"] = runs["status"].fillna("ok")
    if "reason" not in runs:
        runs["reason"] = ""
    runs["reason"] = runs["reason"].fillna("")
    motors = channels_of(runs)  # a per-channel field once per channel of the records
    needed = {
        f
        for m in METRICS.values()
        if m.source == "runs"
        for f in (*m.fields_for(motors), *((m.name,) if m.compute else ()))
    }
    for col in sorted(needed | set(fields)) + ["diverged", "reference", "events"]:
        if col not in runs:
            runs[col] = None
    runs["reference"] = runs["reference"].fillna(False).astype(bool)
    runs["diverged"] = runs["diverged"].fillna(False).astype(bool)
    return runs


def _status(r_all: pd.DataFrame) -> str:
    bad = r_all[r_all["status"] != "ok"]
    if not len(bad):
        return "ok"
    status = f"{bad['status'].iloc[0]}: {bad['reason'].iloc[0]}"
    n_ok = len(r_all) - len(bad)
    return status + (f" ({len(bad)} of {len(r_all)} runs)" if n_ok else "")


def _split(rows: pd.DataFrame):
    """``(group, detector) -> `` the rows of a table with that group and detector, in
    their order (an empty table where there are none)."""
    if rows.empty:
        return lambda group, det: pd.DataFrame()
    parts = dict(tuple(rows.groupby(["group", "detector"], sort=False, dropna=False)))
    none = rows.iloc[0:0]
    return lambda group, det: parts.get((group, det), none)


def _row(group, det, r_all: pd.DataFrame, e: pd.DataFrame, c: pd.DataFrame) -> dict:
    """One leaderboard row (its runs, events and curves): every registered metric with
    its interval."""
    r = r_all[r_all["status"] == "ok"]
    row = {"group": group, "detector": det, "reference": bool(r_all["reference"].iloc[0])}
    for m in METRICS.values():
        v, lo, hi, _ = m.summarize(r, e, c)
        row[m.name] = v
        if m.interval:
            row[f"{m.name}_lo"], row[f"{m.name}_hi"] = lo, hi
    row.update(
        events=len(e),
        runs=len(r_all),
        ok_runs=len(r),
        diverged_runs=int(r_all["diverged"].astype(bool).sum()),
        status=_status(r_all),
    )
    return row


def tiebreaks(sort: str) -> list[str]:
    """The metrics that break ties of ``sort``, in order (never a timing): every metric
    registered with ``tiebreak``; the row's name breaks what ties remain."""
    return [m.name for m in METRICS.values() if m.tiebreak and m.name != sort]


def _ranked(g: pd.DataFrame, sort: str) -> pd.DataFrame:
    """The group's detectors ranked: rows over the false-alarm budget after the others,
    then by ``sort``, ties broken by :func:`tiebreaks` and then the name; those with no
    usable run (failed to load, failed every run) after them, not ranked."""
    keys_dir = sort_keys()
    failed = g[~g["reference"] & (g["ok_runs"] == 0)].copy()
    failed.insert(0, "rank", None)
    ranked = g[~g["reference"] & (g["ok_runs"] > 0)].copy()
    keys = [sort, *tiebreaks(sort)]
    cols = ["_over"] + [f"_k{i}" for i in range(len(keys))] + ["_name"]
    ranked["_over"] = ranked["over_budget"].astype(bool)
    for c, k in zip(cols[1:-1], keys, strict=True):
        v = ranked[k].astype(float)
        ranked[c] = -v if keys_dir[k] else v
    ranked["_name"] = ranked["detector"].astype(str)
    ranked = ranked.sort_values(cols, na_position="last", kind="stable")
    ranked = ranked.drop(columns=cols)
    ranked.insert(0, "rank", range(1, len(ranked) + 1))
    return pd.concat([ranked, failed]) if len(failed) else ranked


def of_level(df: pd.DataFrame, level: str) -> pd.DataFrame:
    """The rows of one level (``budget`` or ``own``); a record without one is ``own``
    (written before rows had levels)."""
    if df.empty:
        return df
    levels = df["level"].fillna("own") if "level" in df else pd.Series("own", index=df.index)
    return df[levels == level]


def resolve_level(results: Results, level: str | None) -> str:
    """``level``, or (None) the ranking view: ``budget`` where the records have rows at
    the suite's false-alarm budget, else ``own`` (records written before they had)."""
    if level is not None:
        return level
    has = results.memoized(("has budget",), lambda: any(r.get("level") == "budget"
                                                        for r in results.runs))  # fmt: skip
    return "budget" if has else "own"


def suite_budget(results: Results) -> float | None:
    """The suite's false-alarm budget (per hour, either motor) the rows are ranked at;
    None for records from before suites had one."""
    v = _num(results.meta.get("false_alarm_budget"))
    return float(v) if v is not None else None


def leaderboard(
    results: Results, calibration: str = "recalibrated", sort: str = "detection_rate",
    level: str | None = None,
) -> pd.DataFrame:  # fmt: skip
    """One row per group x detector at one ``level`` (``budget``: every row set to the
    suite's false-alarm budget; ``own``: each row's own calibration), references last in
    each group; ``over_budget`` marks the rows whose false alarms per hour lie wholly
    above the budget (ranked after the others)."""
    if sort not in METRICS:
        raise ValueError(f"--sort must be one of {', '.join(METRICS)}, got {sort!r}")
    level = resolve_level(results, level)
    key = ("leaderboard", calibration, sort, level, tuple(METRICS))
    return results.memoized(key, lambda: _leaderboard(results, calibration, sort, level)).copy()


def _leaderboard(results: Results, calibration: str, sort: str, level: str) -> pd.DataFrame:
    runs = pd.DataFrame(results.runs)
    if runs.empty:
        return pd.DataFrame()
    runs = of_level(with_status(runs), level)
    if runs.empty:
        return pd.DataFrame()
    runs = runs[runs["calibration"] == calibration]
    events = of_level(_of_mode(results.events, calibration), level)
    curves = _of_mode(results.curves, calibration)
    budget = suite_budget(results)
    if not events.empty and {"case", "seed"} <= set(events):  # each event's run, once
        events = events.assign(_run=run_clusters(events))
    group_order = list(dict.fromkeys(runs["group"]))
    # Each row's events and curves, split once (the same rows in the same order as a
    # filter per row would give, without scanning every table for each of the rows).
    ev_of, cu_of = _split(events), _split(curves)
    rows = []
    for group in group_order:
        g_runs = runs[runs["group"] == group]
        for det in dict.fromkeys(g_runs["detector"]):
            rows.append(_row(group, det, g_runs[g_runs["detector"] == det],
                             ev_of(group, det), cu_of(group, det)))  # fmt: skip
    df = pd.DataFrame(rows)
    df["over_budget"] = [over_budget(lo, budget) for lo in df["false_alarms_per_hour_lo"]]
    out = []
    for group in group_order:
        g = df[df["group"] == group]
        refs = g[g["reference"]].copy()
        refs.insert(0, "rank", None)
        out += [_ranked(g, sort), refs]
    return pd.concat(out, ignore_index=True)


def _of_mode(rows: list[dict], calibration: str) -> pd.DataFrame:
    df = pd.DataFrame(rows)
    return df[df["calibration"] == calibration] if not df.empty else df


SUITE_GROUP = "the whole suite"  # the trade-off pooled over every group


def tradeoff_table(results: Results, calibration: str = "recalibrated") -> pd.DataFrame:
    """Per group and detector row, the pooled trade-off curve over the sweep's factors:
    false alarms per hour of healthy time, detection rate and mean delay (seconds); and
    first, per row, the curve pooled over the whole suite (:data:`SUITE_GROUP`: every
    event against every healthy hour, the long healthy flight included)."""
    key = ("tradeoff", calibration)
    return results.memoized(key, lambda: _tradeoff_table(results, calibration)).copy()


def _tradeoff_table(results: Results, calibration: str) -> pd.DataFrame:
    curves = _of_mode(results.curves, calibration)
    if curves.empty:
        return pd.DataFrame()
    parts = []
    if curves["group"].nunique() > 1:
        for det, c in curves.groupby("detector", sort=False):
            curve = pooled_curve(c)
            curve.insert(0, "detector", det)
            curve.insert(0, "group", SUITE_GROUP)
            curve.insert(2, "runs", len(c))
            parts.append(curve)
    for (group, det), c in curves.groupby(["group", "detector"], sort=False):
        curve = pooled_curve(c)
        curve.insert(0, "detector", det)
        curve.insert(0, "group", group)
        curve.insert(2, "runs", len(c))
        parts.append(curve)
    return pd.concat(parts, ignore_index=True)


def targets_table(results: Results, calibration: str = "recalibrated") -> pd.DataFrame:
    """Rows calibrated for a false-alarm rate: the target (per motor: each motor's alarm is
    set for it), how the level was set, the alarms per motor-hour it gives on its own
    calibration data, and those achieved over the suite's healthy time (run-level
    95 % interval; ``met``: the target is inside it; ``below``/``above``: the whole
    interval is). Per-motor alarms come from the trade-off sweep at the row's own level;
    ``either_per_hour`` counts an alarm of either motor once, as the leaderboard does."""
    runs = of_level(pd.DataFrame(results.runs), "own")  # the rows at their own targets
    if runs.empty or "evaluator_target_per_hour" not in runs:
        return pd.DataFrame()
    runs = with_status(runs)
    runs = runs[(runs["calibration"] == calibration) & (runs["status"] == "ok")]
    runs = runs[runs["evaluator_target_per_hour"].notna()]
    curves = _of_mode(results.curves, calibration)
    motors = spec_of(results).motors
    j = int(np.flatnonzero(TRADEOFF_FACTORS == 1.0)[0])
    rows = []
    for det, r in runs.groupby("detector", sort=False):
        target = float(r["evaluator_target_per_hour"].iloc[0])
        cal_hours = float(r["evaluator_calibration_hours"].astype(float).max())
        cal_alarms = [
            _num(r[f"evaluator_calibration_alarms_{m}"].iloc[0])
            if f"evaluator_calibration_alarms_{m}" in r
            else None
            for m in motors
        ]
        # A fitted tail's level: the rate it gives under the fit, 95 % (the widest motor).
        ends = {end: [float(v) for m in motors if f"evaluator_tail_rate_{end}_{m}" in r
                      for v in r[f"evaluator_tail_rate_{end}_{m}"].dropna()]
                for end in ("lo", "hi")}  # fmt: skip
        row = {
            "detector": det,
            "target_per_hour": target,
            "calibration": "/".join(sorted(set(r["evaluator_calibration"].astype(str)))),
            "tail_rate_lo": min(ends["lo"]) if ends["lo"] else None,
            "tail_rate_hi": max(ends["hi"]) if ends["hi"] else None,
            "calibration_hours": cal_hours,
            "calibration_per_hour": (
                sum(cal_alarms) / (len(motors) * cal_hours)
                if None not in cal_alarms and cal_hours > 0
                else None
            ),
        }
        c = curves[curves["detector"] == det] if not curves.empty else curves
        hours = c["healthy_hours"].to_numpy(dtype=float) if len(c) else np.zeros(0)
        per_motor = sum(
            np.array([v[j] for v in c[f"false_alarms_{m}"]], dtype=float) for m in motors
        ) if len(c) else np.zeros(0)  # fmt: skip
        v, lo, hi, n = rate_ci(per_motor, len(motors) * hours)
        either = rate_ci(r["false_alarms"].astype(float), r["healthy_minutes"].astype(float) / 60)
        verdict = None
        if v is not None:
            verdict = "met" if lo <= target <= hi else ("below" if hi < target else "above")
        row.update(
            healthy_hours=float(hours.sum()),
            false_alarms=int(per_motor.sum()) if len(c) else None,
            achieved_per_hour=v,
            lo=lo,
            hi=hi,
            either_per_hour=either[0],
            runs=n,
            target=verdict,
        )
        rows.append(row)
    return pd.DataFrame(rows)


def intermittent_table(
    results: Results, calibration: str = "recalibrated", level: str | None = None
) -> pd.DataFrame:
    """Events that end during the run: clearing delay after the fault ends, alarm toggles,
    and how many were carried (the alarm already on when they began)."""
    level = resolve_level(results, level)
    key = ("intermittent", calibration, level)
    return results.memoized(key, lambda: _intermittent_table(results, calibration, level)).copy()


def _intermittent_table(results: Results, calibration: str, level: str) -> pd.DataFrame:
    ev = of_level(pd.DataFrame(results.events), level)
    if ev.empty:
        return ev
    ev = ev[(ev["calibration"] == calibration) & ev["end"].notna()]
    rows = []
    for (group, det), g in ev.groupby(["group", "detector"], sort=False):
        clear = median_ci([_num(v) for v in g["clearing_delay"]])
        rows.append(
            {
                "group": group,
                "detector": det,
                "events": len(g),
                "median_clearing_delay_s": clear[0],
                "cleared": int(g["clearing_delay"].notna().sum()),
                "carried": int(g["carried"].fillna(False).astype(bool).sum())
                if "carried" in g
                else 0,
                "mean_toggles": float(g["toggles"].mean()),
            }
        )
    return pd.DataFrame(rows)


def closed_loop_table(results: Results) -> pd.DataFrame:
    """Closed-loop quality per case, medians over seeds: each output's RMS and peak (in
    degrees), then the control effort and its chattering, where the records have them."""
    cl = pd.DataFrame(results.closed_loop)
    if cl.empty:
        return cl
    names = [s.name for s in spec_of(results).outputs]
    wanted = [f"{kind}_{n}_deg" for kind in ("rms", "peak") for n in names]
    cols = [c for c in (*wanted, "effort_rms_V", "chattering_V") if c in cl.columns]
    out = cl.groupby("case", sort=False)[cols].median().reset_index()
    out.insert(1, "runs", cl.groupby("case", sort=False).size().to_numpy())
    return out
