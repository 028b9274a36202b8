"""Running a suite: simulate each case and seed once, score every detector on that trace.

The harness is the only place that joins detector output with the truth. Thresholds are
calibrated per detector on fault-free versions of each scenario, with seeds disjoint from
the evaluation seeds: *recalibrated* on the scenario's own fault-free run, or *nominal*,
on a fault-free run where the plant equals the design model (what a designer who trusts
the model would calibrate on).
"""

from __future__ import annotations

import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

import fdi_bench
from fdi_bench.bench.decision import calibrate
from fdi_bench.bench.suite import Suite
from fdi_bench.bench.tasks import (
    QUANTILE_STRIDE,
    REFERENCES,
    CalibrationTask,
    EvaluationTask,
    Unusable,
    detector_name,
    time_limit,
)
from fdi_bench.detect.registry import (
    DetectorSpecError,
    PluginLoadError,
    get_detector,
    list_detectors,
)
from fdi_bench.scale.executors import Executor
from fdi_bench.scale.store import RecordStore, content_key
from fdi_bench.sim.scenario import Scenario, scenario_from_dict

__all__ = ["REFERENCES", "Results", "run_suite", "calibration_scenario", "scenario_key"]


def calibration_scenario(sc: Scenario, mode: str) -> Scenario:
    """The fault-free scenario thresholds for ``sc`` are calibrated on."""
    d = sc.to_dict()
    d["faults"] = []
    if mode == "nominal":
        d["plant"] = dict(d["model"])
    d["id"] = f"{sc.id}~{mode}"
    d["description"] = f"fault-free calibration run for {sc.id} ({mode})"
    return scenario_from_dict(d, source=f"<calibration of {sc.id}>")


def scenario_content(sc: Scenario) -> dict:
    """What determines a scenario's trace: its resolved contents without id/description."""
    d = sc.to_dict()
    d.pop("id")
    d.pop("description")
    return d


def scenario_key(sc: Scenario) -> str:
    """Content hash of a scenario (its id and description left out)."""
    return content_key(scenario_content(sc))


@dataclass
class Results:
    """Everything a suite run produced; ``report`` renders it, ``records`` saves it."""

    suite: str
    meta: dict
    runs: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    closed_loop: list[dict] = field(default_factory=list)
    thresholds: list[dict] = field(default_factory=list)
    series: dict[str, np.ndarray] = field(default_factory=dict)


class _Progress:
    """Progress bar and ETA on stderr, only when asked (default: stderr is a terminal)."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.done, self.enabled = total, 0, enabled
        self.start = time.perf_counter()

    def step(self, what: str) -> None:
        self.done += 1
        if not self.enabled or self.total == 0:
            return
        el = time.perf_counter() - self.start
        eta = el / self.done * (self.total - self.done)
        width = 28
        fill = int(width * self.done / self.total)
        bar = "#" * fill + "-" * (width - fill)
        sys.stderr.write(f"\r[{bar}] {self.done}/{self.total} {what[:38]:38s} ETA {eta:5.0f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.total:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _resolve(suite: Suite, detectors: list[str] | None) -> list:
    """Detector instances; a spec that fails to load becomes an ``Unusable`` row."""
    specs = detectors or suite.detectors
    if specs:
        dets = []
        for spec in specs:
            try:
                dets.append(get_detector(spec))
            except PluginLoadError as exc:  # other spec errors are the user's: they raise
                dets.append(Unusable(spec, "failed-to-load", str(exc)))
    else:
        dets = [e.cls() for e in list_detectors() if e.ok]
        dets += [
            Unusable(e.name, "failed-to-load", e.error)
            for e in list_detectors()
            if e.status == "failed"
        ]
    names = [detector_name(d) for d in dets]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DetectorSpecError(f"detector {dup[0]!r} is listed twice")
    if any(n in REFERENCES for n in names):
        raise DetectorSpecError(
            f"{', '.join(REFERENCES)} are reference rows, added by the harness"
        )
    return dets


def _conformance(dets: list, timeout: float | None) -> list:
    """Try each detector on a short record, then run the conformance checks.

    A detector that raises, returns the wrong shape or NaN, or runs past the limit there is
    marked with that status; one that runs but fails a check (e.g. is not causal) is
    marked ``non-conformant``. Either way it is not scored, and its rows say why.
    """
    from fdi_bench.bench.tasks import DetectorFailure, scores_of
    from fdi_bench.detect.checks import check_trace, run_checks

    out = []
    for d in dets:
        if isinstance(d, Unusable):
            out.append(d)
            continue
        try:
            scores_of(d, check_trace(False), timeout)
        except DetectorFailure as exc:
            out.append(Unusable(d.display_name, exc.status, f"{exc.reason} (on the check record)"))
            continue
        try:
            with time_limit(timeout * 20 if timeout else None):
                failed = [r for r in run_checks(d) if not r.passed]
        except BaseException as exc:  # the time limit: the checks run the detector ~10 times
            if isinstance(exc, KeyboardInterrupt | SystemExit):
                raise
            out.append(
                Unusable(
                    d.display_name,
                    "timeout",
                    f"the conformance checks ran past {20 * timeout:g} s",
                )
            )
            continue
        if failed:
            out.append(
                Unusable(
                    d.display_name,
                    "non-conformant",
                    "; ".join(f"{r.name}: {r.message}" for r in failed),
                )
            )
        else:
            out.append(d)
    return out


def _identity(det) -> list:
    """What makes a detector's output what it is: class, parameters and name."""
    if isinstance(det, str):
        return ["reference", det]
    if isinstance(det, Unusable):
        return ["unusable", det.name, det.status, det.reason]
    cls = type(det)
    return [
        f"{cls.__module__}:{cls.__qualname__}",
        repr(sorted(det.get_params().items())),
        det.display_name,
    ]


def _stored_ok(store: RecordStore, key: str) -> dict | None:
    """A stored evaluation record that succeeded, or None; failures are always tried again."""
    if not store.has("eval", key):
        return None
    try:
        rec = store.get_json("eval", key)
    except (OSError, ValueError):
        return None
    return rec if rec.get("run", {}).get("status", "ok") == "ok" else None


def run_suite(
    suite: Suite,
    *,
    detectors: list[str] | None = None,
    jobs: int = 1,
    dask: str | None = None,
    out: str | None = None,
    cache: bool = True,
    progress: bool | None = None,
    timeout: float | None = None,
    checks: bool = True,
    log: Callable[[str], None] | None = None,
) -> Results:
    """Run every case x seed x detector of ``suite`` and score it.

    Parameters
    ----------
    detectors : list of str, optional
        Detector specs; default: the suite's list, else every registered detector.
    jobs : int
        Worker processes (1: in this process). Records do not depend on it.
    dask : str, optional
        Address of a Dask scheduler to send the tasks to instead.
    out : str, optional
        Results folder whose ``cache/`` holds the records: what is there already is not
        computed again. Default: a temporary folder.
    cache : bool
        False recomputes everything (and overwrites the stored records).
    progress : bool, optional
        Progress bar on stderr; default: when stderr is a terminal.
    timeout : float, optional
        Seconds one detector may take on one trace; past it the run is marked ``timeout``.
    checks : bool
        Run the conformance checks first; a detector that fails one is not scored and its
        rows say why.

    A detector that fails to load, fails a check, raises, returns the wrong shape or
    NaN/inf, or runs past the limit gets rows with that ``status`` and ``reason``; the
    other detectors' records do not change.
    """
    if out is None:
        with tempfile.TemporaryDirectory(prefix="fdi-bench-") as tmp:
            return run_suite(
                suite,
                detectors=detectors,
                jobs=jobs,
                dask=dask,
                out=tmp,
                cache=cache,
                progress=progress,
                timeout=timeout,
                checks=checks,
                log=log,
            )
    dets = _resolve(suite, detectors)
    if checks:
        dets = _conformance(dets, timeout)
    store = RecordStore(out, enabled=cache)
    with Executor(jobs, dask) as ex:
        return _run(
            ex,
            suite,
            dets,
            store,
            jobs=jobs,
            dask=dask,
            timeout=timeout,
            progress=progress,
            log=log,
        )


def _run(ex, suite, dets, store, *, jobs, dask, timeout, progress, log) -> Results:
    """The body of ``run_suite``, with one executor open for both phases."""
    allv: list = [*dets, *REFERENCES]
    dec = suite.decision
    settle = suite.settling
    version = fdi_bench.__version__
    start = time.perf_counter()
    counts = {"computed": 0, "cached": 0, "failed": 0}

    # Untimed warm-up: compile (or load) the kernels here, so that compile time stays out
    # of the us/sample figures and worker processes find them in the on-disk JIT cache.
    from fdi_bench.detect.checks import check_trace

    warm = check_trace(False)
    for d in dets:
        if not isinstance(d, Unusable):
            try:
                with time_limit(timeout):
                    d.run(warm)
            except BaseException as exc:  # scored (and reported) as a failure later
                if isinstance(exc, KeyboardInterrupt):
                    raise

    # -- plan calibration ------------------------------------------------------------
    cal_scen: dict[str, Scenario] = {}
    case_cal: dict[tuple[str, str], str] = {}
    for case in suite.cases:
        for mode in case.calibrations:
            cs = calibration_scenario(case.scenario, mode)
            k = scenario_key(cs)
            cal_scen.setdefault(k, cs)
            case_cal[(case.label, mode)] = k
    cal_keys: dict[tuple[str, int, str], str] = {}
    cal_tasks: list[CalibrationTask] = []
    for ck, cs in cal_scen.items():
        content = scenario_content(cs)
        for seed in suite.calibration_seed_list:
            task = CalibrationTask(cs, seed, [], dec.rule, settle, timeout=timeout)
            for d in allv:
                if isinstance(d, Unusable):
                    continue
                key = content_key(
                    "cal", version, content, seed, _identity(d), dec.rule, settle, QUANTILE_STRIDE
                )
                cal_keys[(ck, seed, detector_name(d))] = key
                if store.has("cal", key):
                    counts["cached"] += 1
                else:
                    task.detectors.append(d)
                    task.keys.append(key)
            if task.detectors:
                cal_tasks.append(task)

    n_eval_units = len(suite.cases) * len(suite.evaluation_seeds)
    bar = _Progress(
        len(cal_tasks) + n_eval_units, sys.stderr.isatty() if progress is None else progress
    )
    for i, res in ex.map(cal_tasks):
        task = cal_tasks[i]
        for key, stats in zip(task.keys, res["stats"], strict=True):
            store.put_arrays("cal", key, {**stats, "diverged": np.array(res["diverged"])})
            counts["computed"] += 1
        bar.step(f"calibrate {task.scenario.id} seed {task.seed}")

    thresholds: dict[tuple[str, str], tuple[float, float]] = {}
    thr_rows = []
    broken: dict[str, Unusable] = {}
    for ck, cs in cal_scen.items():
        for d in allv:
            name = detector_name(d)
            if isinstance(d, Unusable):
                thresholds[(name, ck)] = (float("nan"), float("nan"))
                continue
            parts = [
                store.get_arrays("cal", cal_keys[(ck, s, name)])
                for s in suite.calibration_seed_list
            ]
            fails = [str(p["failure"]) for p in parts if "failure" in p]
            if fails:
                status, _, reason = fails[0].partition(": ")
                broken.setdefault(name, Unusable(name, status, f"{reason} (in calibration)"))
            thr = (
                calibrate([p["front"] for p in parts], dec),
                calibrate([p["back"] for p in parts], dec),
            )
            thresholds[(name, ck)] = thr
            thr_rows.append(
                {
                    "detector": name,
                    "calibration_scenario": cs.id,
                    "calibration_key": ck,
                    "threshold_front": thr[0],
                    "threshold_back": thr[1],
                    "calibration_runs_diverged": int(sum(bool(p["diverged"]) for p in parts)),
                }
            )

    # -- plan evaluation -------------------------------------------------------------
    settings = [dec.__dict__, settle, suite.transition, suite.calibration_seed_list]
    # ("eval", record key, closed-loop key, series name prefix, the case fields of the row)
    # or ("case", series key, "", case label, {})
    plan: list[tuple[str, str, str, str | None, dict]] = []
    eval_tasks: list[EvaluationTask] = []
    first_seed = suite.evaluation_seeds[0]
    scored = [broken.get(detector_name(d), d) for d in allv]
    loaded: dict[str, dict] = {}  # records read while planning, not read again
    task_keys: list[tuple[str, str]] = []  # (closed-loop key, case series key) per task
    for case in suite.cases:
        content = scenario_content(case.scenario)
        case_series_key = content_key("case", version, case.label, content)
        info = {
            "label": case.label,
            "group": case.group,
            "sweep": case.sweep,
            "sweep_values": list(case.sweep_values),
        }
        for seed in suite.evaluation_seeds:
            cl_key = content_key("cl", version, content, seed, settle)
            want_series = seed == first_seed
            # Records are keyed by content, so two cases with the same content share them;
            # which case a row belongs to is stamped on when the results are assembled.
            stamp = {
                "case": case.label,
                "scenario": case.scenario.id,
                "group": case.group,
                "sweep": case.sweep,
                "seed": seed,
            }
            stamp.update({f"sweep:{k}": v for k, v in case.sweep_values})
            jobs_for: list = []
            for d in scored:
                modes = []
                for mode in case.calibrations:
                    thr = thresholds[(detector_name(d), case_cal[(case.label, mode)])]
                    key = content_key(
                        "eval",
                        version,
                        content,
                        seed,
                        _identity(d),
                        mode,
                        [repr(x) for x in thr],
                        settings,
                        want_series,
                    )
                    primary = mode == case.calibrations[0]
                    series_name = (
                        f"{case.label}|{detector_name(d)}" if want_series and primary else None
                    )
                    plan.append(("eval", key, cl_key, series_name, stamp))
                    rec = _stored_ok(store, key)
                    if rec is not None:
                        loaded[key] = rec
                        counts["cached"] += 1
                    else:
                        modes.append((mode, thr, key))
                if modes:
                    jobs_for.append((d, modes))
            want_cl = not store.has("cl", cl_key)
            if jobs_for or want_cl:
                eval_tasks.append(
                    EvaluationTask(
                        info,
                        case.scenario,
                        seed,
                        jobs_for,
                        settle,
                        suite.transition,
                        dec,
                        suite.id,
                        want_closed_loop=want_cl,
                        want_series=want_series,
                        timeout=timeout,
                    )
                )
                task_keys.append((cl_key, case_series_key))
            else:
                bar.step(f"{case.label} seed {seed} (cached)")
            if seed == first_seed:
                plan.append(("case", case_series_key, "", case.label, {}))

    for i, res in ex.map(eval_tasks):
        task = eval_tasks[i]
        cl_key, case_series_key = task_keys[i]
        if res["closed_loop"] is not None:
            store.put_json("cl", cl_key, res["closed_loop"])
        if res["series"]:
            store.put_arrays("series", case_series_key, res["series"])
        for item in res["runs"]:
            if item["series"]:
                store.put_arrays("series", item["key"], item["series"])
            store.put_json("eval", item["key"], {"run": item["run"], "events": item["events"]})
            counts["computed"] += 1
            if item["run"].get("status", "ok") != "ok":
                counts["failed"] += 1
        bar.step(f"{task.case['label']} seed {task.seed}")
    bar.close()

    # -- consolidate, in plan order (never completion order) ------------------------------
    results = Results(
        suite=suite.id,
        meta={
            "suite": suite.id,
            "description": suite.description,
            "source": suite.source,
            "version": version,
            "seeds": suite.evaluation_seeds,
            "calibration_seeds": suite.calibration_seed_list,
            "settling": settle,
            "transition": suite.transition,
            "decision": dec.__dict__ | {"description": dec.describe()},
            "detectors": [detector_name(d) for d in dets],
            "references": list(REFERENCES),
        },
        thresholds=thr_rows,
    )

    def stamped(row: dict, stamp: dict) -> dict:
        return {**{k: v for k, v in row.items() if not k.startswith("sweep:")}, **stamp}

    seen_cl: set[tuple[str, str]] = set()
    for kind, key, cl_key, series_name, stamp in plan:
        if kind == "case":  # the case's own signals (angles, voltages, events), seed 0
            if store.path("series", key).exists():
                for k, v in store.get_arrays("series", key).items():
                    results.series[f"{k}|{series_name}"] = v
            continue
        rec = loaded.get(key) or store.get_json("eval", key)
        results.runs.append(stamped(rec["run"], stamp))
        results.events.extend(stamped(e, stamp) for e in rec["events"])
        if (cl_key, stamp["case"]) not in seen_cl:
            seen_cl.add((cl_key, stamp["case"]))
            results.closed_loop.append(stamped(store.get_json("cl", cl_key), stamp))
        if series_name and store.path("series", key).exists():
            for k, v in store.get_arrays("series", key).items():
                if k.startswith("roc_"):
                    results.series[f"roc|{series_name}|{k[4:]}"] = v
                else:
                    results.series[f"{k}|{series_name}"] = v
    failures: dict[str, dict] = {}
    for r in results.runs:
        if r.get("status", "ok") != "ok":
            failures.setdefault(
                r["detector"],
                {"detector": r["detector"], "status": r["status"], "reason": r["reason"]},
            )
    results.meta["failures"] = list(failures.values())
    wall = time.perf_counter() - start
    results.meta.update(
        {
            "wall_time_s": wall,
            "runs": n_eval_units,
            "calibration_runs": len(cal_scen) * len(suite.calibration_seed_list),
            "records_computed": counts["computed"],
            "records_cached": counts["cached"],
            "records_failed": counts["failed"],
            "jobs": 0 if dask else jobs,
        }
    )
    if log:
        log(
            f"{n_eval_units} runs: {counts['computed']} records computed, "
            f"{counts['cached']} cached, {counts['failed']} failed, in {wall:.1f} s"
        )
    return results
