"""The units of work of a suite run, as plain functions that any worker can execute.

A task receives everything it needs (scenario, seed, detectors, thresholds, settings) and
returns plain data; it keeps its trace only while it scores it. The same functions run
in-process, in a process pool or on a Dask cluster, so results do not depend on where
they ran.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from fdi_bench.bench import metrics
from fdi_bench.bench.decision import Decision, alarms
from fdi_bench.sim.plant import equilibrium_voltage
from fdi_bench.sim.scenario import Scenario
from fdi_bench.sim.simulation import Trace, simulate

__all__ = [
    "REFERENCES",
    "CalibrationTask",
    "EvaluationTask",
    "DetectorFailure",
    "Unusable",
    "run_task",
    "detector_name",
    "scores_of",
    "time_limit",
]

REFERENCES = ("oracle", "null")  # bounds of every table, never ranked
QUANTILE_STRIDE = 10  # calibration keeps every 10th |score| for the quantile rule
AUC_STRIDE = 10
SERIES_POINTS = 4000
# Fields that measure the machine rather than the method: left out of comparisons.
TIMING_FIELDS = ("us_per_sample",)


class DetectorFailure(Exception):
    """A detector misbehaved on a trace: ``status`` says how, ``reason`` what happened."""

    def __init__(self, status: str, reason: str):
        super().__init__(f"{status}: {reason}")
        self.status, self.reason = status, reason


class _Timeout(BaseException):
    """Raised by the alarm inside a detector that runs past its limit (not an Exception, so
    that a detector's own ``except Exception`` cannot swallow it)."""


@contextlib.contextmanager
def time_limit(seconds: float | None):
    """Interrupt the block after ``seconds`` where signals allow (the main thread)."""
    usable = (
        seconds
        and hasattr(signal, "setitimer")
        and threading.current_thread() is threading.main_thread()
    )
    if not usable:
        yield
        return

    def _ring(signum, frame):
        raise _Timeout()

    old = signal.signal(signal.SIGALRM, _ring)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def scores_of(det, trace: Trace, timeout: float | None = None):
    """Scores (n, 2), estimates and microseconds per sample, for a detector or reference.

    Raises
    ------
    DetectorFailure
        If the detector raises, runs past ``timeout`` seconds, or returns scores of the
        wrong shape or with NaN/inf.
    """
    if det == "oracle":
        return trace.fault_active.astype(np.float64), {}, math.nan
    if det == "null":
        return np.zeros((len(trace), 2)), {}, math.nan
    t0 = time.perf_counter()
    try:
        with time_limit(timeout):
            res = det.run(trace)
    except _Timeout:
        raise DetectorFailure("timeout", f"ran longer than the {timeout:g} s limit") from None
    except Exception as exc:
        raise DetectorFailure("error", f"{type(exc).__name__}: {exc}") from None
    wall = time.perf_counter() - t0
    if timeout and wall > timeout:  # where no alarm could interrupt it (worker threads)
        raise DetectorFailure("timeout", f"took {wall:.1f} s, over the {timeout:g} s limit")
    values = getattr(res, "values", None)
    n = len(trace)
    if (
        not isinstance(values, np.ndarray)
        or values.ndim != 2
        or values.shape[0] != n
        or (values.shape[1] < 2)
    ):
        shape = getattr(values, "shape", type(values).__name__)
        raise DetectorFailure("wrong-shape", f"returned {shape}, expected ({n}, >=2)")
    if not np.issubdtype(values.dtype, np.floating) and not np.issubdtype(
        values.dtype, np.integer
    ):
        raise DetectorFailure("wrong-type", f"returned dtype {values.dtype}, expected float")
    bad = ~np.isfinite(values[:, :2])
    if bad.any():
        k = int(np.flatnonzero(bad.any(axis=1))[0])
        raise DetectorFailure(
            "non-finite", f"NaN or inf in the scores, first at t = {trace.time[k]:.4f} s"
        )
    return np.asarray(values[:, :2], dtype=np.float64), res.estimates, wall / max(n, 1) * 1e6


@dataclass(frozen=True)
class Unusable:
    """Stands in for a detector that cannot be scored (failed to load or its checks)."""

    name: str
    status: str
    reason: str

    @property
    def display_name(self) -> str:
        return self.name


def detector_name(det) -> str:
    return det if isinstance(det, str) else det.display_name


@dataclass
class CalibrationTask:
    """Fault-free run ``scenario`` x ``seed``: |score| statistics for each detector."""

    scenario: Scenario
    seed: int
    detectors: list  # Detector instances or reference names
    rule: str
    settling: float
    keys: list[str] = field(default_factory=list)  # store key per detector
    timeout: float | None = None


@dataclass
class EvaluationTask:
    """One case x seed: every listed detector scored on the same trace."""

    case: dict  # label, group, sweep, sweep_values
    scenario: Scenario
    seed: int
    detectors: list  # (detector, [(mode, (thr_front, thr_back), key), ...])
    settling: float
    transition: float
    decision: Decision
    suite: str
    want_closed_loop: bool = True
    want_series: bool = False
    timeout: float | None = None


def run_task(task):
    """Execute a task; picklable entry point for process pools and Dask."""
    if isinstance(task, CalibrationTask):
        return _calibrate(task)
    return _evaluate(task)


def _calibrate(task: CalibrationTask) -> dict:
    trace = simulate(task.scenario, task.seed)
    w = trace.time >= task.settling
    out = {"diverged": bool(trace.diverged), "stats": []}
    for det in task.detectors:
        try:
            sc, _, _ = scores_of(det, trace, task.timeout)
        except DetectorFailure as exc:
            out["stats"].append(
                {"front": np.zeros(0), "back": np.zeros(0), "failure": np.array(str(exc))}
            )
            continue
        stats = {}
        for m, motor in enumerate(("front", "back")):
            a = np.abs(sc[w, m])
            if task.rule == "max":
                stats[motor] = np.array([a.max()]) if a.size else np.zeros(0)
            else:
                stats[motor] = a[::QUANTILE_STRIDE].copy()
        out["stats"].append(stats)
    return out


def _decimate(n: int, points: int) -> slice:
    return slice(0, n, max(1, n // points))


def _evaluate(task: EvaluationTask) -> dict:
    sc = task.scenario
    settle = task.settling
    trace = simulate(sc, task.seed)
    t = trace.time
    t_end = float(t[-1] + trace.dt) if len(trace) else 0.0
    truth = trace.fault_active
    events = sc.fault_events()
    base = {
        "suite": task.suite,
        "case": task.case["label"],
        "scenario": sc.id,
        "group": task.case["group"],
        "sweep": task.case["sweep"],
        "seed": task.seed,
        "diverged": bool(trace.diverged),
        "diverged_at": trace.diverged_at,
    }
    for k, v in task.case["sweep_values"]:
        base[f"sweep:{k}"] = v
    out: dict = {"runs": [], "closed_loop": None, "series": {}}
    if task.want_closed_loop:
        first = min((e.start for e in events if e.start >= settle), default=settle)
        out["closed_loop"] = {
            **base,
            **metrics.closed_loop_quality(trace, first, equilibrium_voltage(sc.plant)),
        }
    mask = metrics.evaluation_mask(t, truth, settle, task.transition)
    healthy = mask & ~np.any(truth, axis=1)
    auc_idx = np.flatnonzero(mask)[::AUC_STRIDE]
    dV_true = trace.applied - trace.inputs
    if task.want_series:
        s = _decimate(len(trace), SERIES_POINTS)
        out["series"]["time"] = t[s].astype(np.float64)
        out["series"]["states"] = trace.states[s, :3].astype(np.float32)
        out["series"]["inputs"] = trace.inputs[s].astype(np.float32)
        ev = [
            [e.start, e.end if math.isfinite(e.end) else -1.0, e.motor == "back"] for e in events
        ]
        out["series"]["events"] = np.asarray(ev, dtype=np.float64).reshape(-1, 3)
    for det, modes in task.detectors:
        name = detector_name(det)
        try:
            if isinstance(det, Unusable):
                raise DetectorFailure(det.status, det.reason)
            scores, est, us = scores_of(det, trace, task.timeout)
        except DetectorFailure as exc:
            for mode, thr, key in modes:
                rec = {
                    **base,
                    "detector": name,
                    "reference": False,
                    "calibration": mode,
                    "status": exc.status,
                    "reason": exc.reason,
                    "threshold_front": thr[0],
                    "threshold_back": thr[1],
                }
                out["runs"].append({"key": key, "run": rec, "events": [], "series": {}})
            continue
        for mode, thr, key in modes:
            al = np.column_stack(
                [alarms(scores[:, m], thr[m], trace.dt, task.decision) for m in range(2)]
            )
            rec = {
                **base,
                "detector": name,
                "reference": name in REFERENCES,
                "calibration": mode,
                "status": "ok",
                "reason": "",
                "threshold_front": thr[0],
                "threshold_back": thr[1],
                "us_per_sample": us,
                "model_K_f": sc.model.K_f,
                "plant_K_f": sc.plant.K_f,
                "model_tau_g_over_L_a": sc.model.tau_g / sc.model.L_a,
            }
            evs = metrics.event_metrics(
                t, al, truth, events, settle, t_end, diverged=trace.diverged
            )
            rec["events"] = len(evs)
            rec["detected"] = sum(e["detected"] for e in evs)
            rec["isolated"] = sum(e["isolated"] for e in evs)
            rec.update(metrics.sample_metrics(t, al, truth, settle, task.transition, trace.dt))
            for m, motor in enumerate(("front", "back")):
                rec[f"auc_{motor}"] = metrics.roc_auc(scores[auc_idx, m], truth[auc_idx, m])
                rec[f"offset_{motor}"] = (
                    float(np.mean(scores[healthy, m])) if healthy.any() else None
                )
                ek = f"dV_{motor}"
                rec[f"estimate_rmse_{motor}"] = (
                    float(np.sqrt(np.mean((est[ek][mask] - dV_true[mask, m]) ** 2)))
                    if ek in est and mask.any()
                    else None
                )
            events_out = [
                {
                    **base,
                    "detector": name,
                    "reference": name in REFERENCES,
                    "calibration": mode,
                    **e,
                }
                for e in evs
            ]
            series = {}
            if task.want_series:
                s = _decimate(len(trace), SERIES_POINTS)
                series["scores"] = scores[s].astype(np.float32)
                series["thr"] = np.asarray(thr, dtype=np.float64)
                for m, motor in enumerate(("front", "back")):
                    lab = truth[auc_idx, m]
                    if lab.any() and (~lab).any():
                        fpr, tpr = metrics.roc_curve(scores[auc_idx, m], lab)
                        series[f"roc_{motor}"] = np.vstack([fpr, tpr])
            out["runs"].append({"key": key, "run": rec, "events": events_out, "series": series})
    del trace
    return out
