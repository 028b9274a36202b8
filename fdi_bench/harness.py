"""Running a suite: simulate each case and seed once, score every detector on that trace.

The harness is the only place that joins detector output with the truth. Thresholds are
calibrated per detector on fault-free versions of each scenario, with seeds disjoint from
the evaluation seeds: *recalibrated* on the scenario's own fault-free run, or *nominal*,
on a fault-free run where the plant equals the design model (what a designer who trusts
the model would calibrate on).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fdi_bench import metrics
from fdi_bench.decision import alarms, calibrate
from fdi_bench.detector import Detector
from fdi_bench.plant import equilibrium_voltage
from fdi_bench.registry import get_detector, list_detectors
from fdi_bench.scenario import Scenario, scenario_from_dict
from fdi_bench.simulation import Trace, simulate
from fdi_bench.suite import Suite

__all__ = ["REFERENCES", "Results", "run_suite", "calibration_scenario"]

REFERENCES = ("oracle", "null")  # bounds of every table, never ranked
_QUANTILE_STRIDE = 10  # calibration keeps every 10th |score| for the quantile rule
_AUC_STRIDE = 10
_SERIES_POINTS = 4000


def calibration_scenario(sc: Scenario, mode: str) -> Scenario:
    """The fault-free scenario thresholds for ``sc`` are calibrated on."""
    d = sc.to_dict()
    d["faults"] = []
    if mode == "nominal":
        d["plant"] = dict(d["model"])
    d["id"] = f"{sc.id}~{mode}"
    d["description"] = f"fault-free calibration run for {sc.id} ({mode})"
    return scenario_from_dict(d, source=f"<calibration of {sc.id}>")


def scenario_key(sc: Scenario) -> str:
    """Content hash of a scenario (its id and description left out)."""
    d = sc.to_dict()
    d.pop("id")
    d.pop("description")
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class Results:
    """Everything a suite run produced; ``report`` renders it, ``storage`` saves it."""

    suite: str
    meta: dict
    runs: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    closed_loop: list[dict] = field(default_factory=list)
    thresholds: list[dict] = field(default_factory=list)
    series: dict[str, np.ndarray] = field(default_factory=dict)


class _Progress:
    def __init__(self, total: int, enabled: bool):
        self.total, self.done, self.enabled = total, 0, enabled
        self.start = time.perf_counter()

    def step(self, what: str) -> None:
        self.done += 1
        if not self.enabled:
            return
        el = time.perf_counter() - self.start
        eta = el / self.done * (self.total - self.done)
        width = 28
        fill = int(width * self.done / max(self.total, 1))
        bar = "#" * fill + "-" * (width - fill)
        sys.stderr.write(f"\r[{bar}] {self.done}/{self.total} {what[:40]:40s} ETA {eta:5.0f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _resolve(suite: Suite, detectors: list[str] | None) -> list[Detector]:
    specs = detectors or suite.detectors
    if specs:
        dets = [get_detector(s) for s in specs]
    else:
        dets = [e.cls() for e in list_detectors() if e.ok]
    names = [d.display_name for d in dets]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        from fdi_bench.registry import DetectorSpecError

        raise DetectorSpecError(f"detector {sorted(dup)[0]!r} is listed twice")
    if any(n in REFERENCES for n in names):
        from fdi_bench.registry import DetectorSpecError

        raise DetectorSpecError(
            f"{', '.join(REFERENCES)} are reference rows, added by the harness"
        )
    return dets


def _scores(det, trace: Trace) -> tuple[np.ndarray, dict[str, np.ndarray], float]:
    """Scores (n, 2), estimates and microseconds per sample for a detector or reference."""
    if det == "oracle":
        return trace.fault_active.astype(np.float64), {}, math.nan
    if det == "null":
        return np.zeros((len(trace), 2)), {}, math.nan
    t0 = time.perf_counter()
    res = det.run(trace)
    us = (time.perf_counter() - t0) / max(len(trace), 1) * 1e6
    return res.scores, res.estimates, us


def _name(det) -> str:
    return det if isinstance(det, str) else det.display_name


def _decimate(n: int, points: int) -> slice:
    return slice(0, n, max(1, n // points))


def run_suite(
    suite: Suite,
    *,
    detectors: list[str] | None = None,
    progress: bool | None = None,
    log: Callable[[str], None] | None = None,
) -> Results:
    """Run every case x seed x detector of ``suite`` and score it.

    Parameters
    ----------
    detectors : list of str, optional
        Detector specs; default: the suite's list, else every registered detector.
    progress : bool, optional
        Progress bar on stderr; default: when stderr is a terminal.
    """
    dets = _resolve(suite, detectors)
    allv: list = [*dets, *REFERENCES]
    dec = suite.decision
    settle = suite.settling
    start = time.perf_counter()

    # Untimed warm-up, so that compile time stays out of the us/sample figures.
    from fdi_bench.checks import _check_data

    warm = _check_data(False)
    for d in dets:
        d.run(warm)

    cal_scen: dict[str, Scenario] = {}
    case_keys: dict[tuple[str, str], str] = {}
    for case in suite.cases:
        for mode in case.calibrations:
            cs = calibration_scenario(case.scenario, mode)
            k = scenario_key(cs)
            cal_scen.setdefault(k, cs)
            case_keys[(case.label, mode)] = k
    n_cal = len(cal_scen) * len(suite.calibration_seed_list)
    n_eval = len(suite.cases) * len(suite.evaluation_seeds)
    bar = _Progress(n_cal + n_eval, sys.stderr.isatty() if progress is None else progress)
    results = Results(
        suite=suite.id,
        meta={
            "suite": suite.id,
            "description": suite.description,
            "source": suite.source,
            "seeds": suite.evaluation_seeds,
            "calibration_seeds": suite.calibration_seed_list,
            "settling": settle,
            "transition": suite.transition,
            "decision": dec.__dict__ | {"description": dec.describe()},
            "detectors": [_name(d) for d in dets],
            "references": list(REFERENCES),
        },
    )

    # -- calibration ----------------------------------------------------------------
    thresholds: dict[tuple[str, str], tuple[float, float]] = {}
    for key, cs in cal_scen.items():
        samples: dict[str, list[list[np.ndarray]]] = {_name(d): [[], []] for d in allv}
        diverged = 0
        for seed in suite.calibration_seed_list:
            trace = simulate(cs, seed)
            diverged += trace.diverged
            w = trace.time >= settle
            for d in allv:
                sc, _, _ = _scores(d, trace)
                for m in range(2):
                    a = np.abs(sc[w, m])
                    if a.size == 0:
                        continue
                    if dec.rule == "max":
                        samples[_name(d)][m].append(np.array([a.max()]))
                    else:
                        samples[_name(d)][m].append(a[::_QUANTILE_STRIDE].copy())
            bar.step(f"calibrate {cs.id} seed {seed}")
            del trace
        for name, (sf, sb) in samples.items():
            thr = (calibrate(sf, dec), calibrate(sb, dec))
            thresholds[(name, key)] = thr
            results.thresholds.append(
                {
                    "detector": name,
                    "calibration_key": key,
                    "calibration_scenario": cs.id,
                    "threshold_front": thr[0],
                    "threshold_back": thr[1],
                    "calibration_runs_diverged": int(diverged),
                }
            )

    # -- evaluation -----------------------------------------------------------------
    for case in suite.cases:
        sc = case.scenario
        events = sc.fault_events()
        first = min((e.start for e in events if e.start >= settle), default=settle)
        v_eq = equilibrium_voltage(sc.plant)
        for seed in suite.evaluation_seeds:
            trace = simulate(sc, seed)
            t = trace.time
            t_end = float(t[-1] + trace.dt) if len(trace) else 0.0
            truth = trace.fault_active
            base = {
                "suite": suite.id,
                "case": case.label,
                "scenario": sc.id,
                "group": case.group,
                "sweep": case.sweep,
                "seed": seed,
                "diverged": bool(trace.diverged),
                "diverged_at": trace.diverged_at,
            }
            for k, v in case.sweep_values:
                base[f"sweep:{k}"] = v
            cl = metrics.closed_loop_quality(trace, first, v_eq)
            results.closed_loop.append({**base, **cl})
            mask = metrics.evaluation_mask(t, truth, settle, suite.transition)
            healthy = mask & ~np.any(truth, axis=1)
            auc_idx = np.flatnonzero(mask)[::_AUC_STRIDE]
            dV_true = trace.applied - trace.inputs
            for d in allv:
                name = _name(d)
                scores, est, us = _scores(d, trace)
                for mode in case.calibrations:
                    thr = thresholds[(name, case_keys[(case.label, mode)])]
                    al = np.column_stack(
                        [alarms(scores[:, m], thr[m], trace.dt, dec) for m in range(2)]
                    )
                    rec = {
                        **base,
                        "detector": name,
                        "reference": name in REFERENCES,
                        "calibration": mode,
                        "threshold_front": thr[0],
                        "threshold_back": thr[1],
                        "us_per_sample": us,
                        "model_K_f": sc.model.K_f,
                        "plant_K_f": sc.plant.K_f,
                        "model_tau_g_over_L_a": sc.model.tau_g / sc.model.L_a,
                    }
                    evs = metrics.event_metrics(t, al, truth, events, settle, t_end)
                    rec["events"] = len(evs)
                    rec["detected"] = sum(e["detected"] for e in evs)
                    rec["isolated"] = sum(e["isolated"] for e in evs)
                    rec.update(
                        metrics.sample_metrics(t, al, truth, settle, suite.transition, trace.dt)
                    )
                    for m, motor in enumerate(("front", "back")):
                        rec[f"auc_{motor}"] = metrics.roc_auc(
                            scores[auc_idx, m], truth[auc_idx, m]
                        )
                        rec[f"offset_{motor}"] = (
                            float(np.mean(scores[healthy, m])) if healthy.any() else None
                        )
                        key = f"dV_{motor}"
                        rec[f"estimate_rmse_{motor}"] = (
                            float(np.sqrt(np.mean((est[key][mask] - dV_true[mask, m]) ** 2)))
                            if key in est and mask.any()
                            else None
                        )
                    results.runs.append(rec)
                    for e in evs:
                        results.events.append(
                            {
                                **base,
                                "detector": name,
                                "reference": name in REFERENCES,
                                "calibration": mode,
                                **e,
                            }
                        )
                    if seed == suite.evaluation_seeds[0] and mode == case.calibrations[0]:
                        s = _decimate(len(trace), _SERIES_POINTS)
                        p = f"{case.label}|{name}"
                        results.series[f"scores|{p}"] = scores[s].astype(np.float32)
                        results.series[f"thr|{p}"] = np.asarray(thr, dtype=np.float64)
                        idx = auc_idx
                        for m, motor in enumerate(("front", "back")):
                            if truth[idx, m].any() and (~truth[idx, m]).any():
                                fpr, tpr = metrics.roc_curve(scores[idx, m], truth[idx, m])
                                results.series[f"roc|{p}|{motor}"] = np.vstack([fpr, tpr])
            if seed == suite.evaluation_seeds[0]:
                s = _decimate(len(trace), _SERIES_POINTS)
                results.series[f"time|{case.label}"] = t[s].astype(np.float64)
                results.series[f"states|{case.label}"] = trace.states[s, :3].astype(np.float32)
                results.series[f"inputs|{case.label}"] = trace.inputs[s].astype(np.float32)
                ev = [
                    [e.start, e.end if math.isfinite(e.end) else -1.0, e.motor == "back"]
                    for e in events
                ]
                results.series[f"events|{case.label}"] = np.asarray(ev, dtype=np.float64).reshape(
                    -1, 3
                )
            bar.step(f"{case.label} seed {seed}")
            del trace
    bar.close()
    results.meta["wall_time_s"] = time.perf_counter() - start
    results.meta["runs"] = n_eval
    results.meta["calibration_runs"] = n_cal
    if log:
        log(
            f"{n_eval} evaluation runs and {n_cal} calibration runs in "
            f"{results.meta['wall_time_s']:.1f} s"
        )
    return results
