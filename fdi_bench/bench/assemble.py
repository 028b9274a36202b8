"""Assembling a suite run: the stored records, in plan order, become :class:`Results`."""

from __future__ import annotations

from fdi_bench.bench.evaluation_plan import EvaluationPlan
from fdi_bench.sandbox.entrants import NOT_APPLICABLE
from fdi_bench.scale.store import RecordStore
from fdi_bench.score.results import Results, SeriesKey

__all__ = ["store_result", "assemble"]


def store_result(
    store: RecordStore, result: dict, keys: tuple[str, tuple[str, ...]]
) -> tuple[int, int]:
    """Write what one evaluation task returned, its trace's signals under each case key
    given (cases of the same content); (records computed, of which failed)."""
    cl_key, case_keys = keys
    if result["closed_loop"] is not None:
        store.put_json("cl", cl_key, result["closed_loop"])
    if result["series"]:
        for case_key in case_keys:
            store.put_arrays("series", case_key, result["series"])
    computed = failed = 0
    for item in result["runs"]:
        if item["series"]:
            store.put_arrays("series", item["key"], item["series"])
        body = {"run": item["run"], "events": item["events"], "curve": item.get("curve")}
        store.put_json("eval", item["key"], body)
        computed += 1
        failed += item["run"].get("status", "ok") not in ("ok", NOT_APPLICABLE)
    return computed, failed


# What names a trade-off curve in the results (the curve's own fields follow).
_CURVE_KEYS = ("suite", "group", "case", "scenario", "seed", "detector", "calibration")


def _stamped(row: dict, stamp: dict) -> dict:
    return {**{k: v for k, v in row.items() if not k.startswith("sweep:")}, **stamp}


def _series_key(name: str, case: str, detector: str) -> SeriesKey:
    """Member ``name`` of a stored record's series (``scores``, ``thr``, ``roc_front``)."""
    if name.startswith("roc_"):
        return SeriesKey("roc", case, detector, name[4:])
    return SeriesKey(name, case, detector)


def assemble(results: Results, plan: EvaluationPlan, store: RecordStore) -> Results:
    """Fill ``results`` with the runs, events, closed-loop rows and series of the plan, in
    plan order (never completion order), so that they do not depend on scheduling."""
    seen_cl: set[tuple[str, str]] = set()
    for row in plan.rows:
        rec = plan.loaded.get(row.key) or store.get_json("eval", row.key)
        case = row.stamp["case"]
        results.runs.append(_stamped(rec["run"], row.stamp))
        results.events.extend(_stamped(e, row.stamp) for e in rec["events"])
        if rec.get("curve"):
            run = results.runs[-1]
            who = {k: run[k] for k in _CURVE_KEYS if k in run}
            results.curves.append({**who, **rec["curve"]})
        if (row.cl_key, case) not in seen_cl:
            seen_cl.add((row.cl_key, case))
            results.closed_loop.append(_stamped(store.get_json("cl", row.cl_key), row.stamp))
        series = store.load("series", row.key) if row.series else None
        for k, v in (series or {}).items():
            results.series[_series_key(k, case, row.series)] = v
    for ref in plan.cases:  # the case's own signals (angles, voltages, events), seed 0
        for k, v in (store.load("series", ref.key) or {}).items():
            results.series[SeriesKey(k, ref.label)] = v
    failures: dict[str, dict] = {}
    for r in results.runs:
        if r.get("status", "ok") not in ("ok", NOT_APPLICABLE):
            failures.setdefault(
                r["detector"],
                {"detector": r["detector"], "status": r["status"], "reason": r["reason"]},
            )
    results.meta["failures"] = list(failures.values())
    return results
