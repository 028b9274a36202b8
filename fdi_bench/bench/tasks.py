"""The units of work of a suite run, as plain functions that any worker can execute.

A task receives everything it needs (scenario, seed, contestants, thresholds, settings)
and returns plain data; it keeps its trace only while it scores it. It simulates the trace
here and hands each contestant only the measurements, read-only, in the contestant's own
process (:mod:`fdi_bench.bench.sandbox`); scoring uses this process's time base and truth.
The same functions run in-process, in a process pool or on a Dask cluster, so results do
not depend on where they ran.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fdi_bench.bench import scoring
from fdi_bench.bench.decision import Decision, alarms
from fdi_bench.bench.entrants import DetectorFailure, Reference, Unusable
from fdi_bench.bench.metrics import METRICS
from fdi_bench.bench.sandbox import SharedRecord, sandbox_for
from fdi_bench.bench.scoring import RunData
from fdi_bench.sim.plant import equilibrium_voltage
from fdi_bench.sim.scenario import Scenario
from fdi_bench.sim.signals import HELICOPTER
from fdi_bench.sim.simulation import Trace, simulate

__all__ = [
    "CalibrationTask",
    "EvaluationTask",
    "ModeJob",
    "ScoreJob",
    "run_task",
    "scores_of",
]

MOTORS = HELICOPTER.motors
QUANTILE_STRIDE = 10  # calibration keeps every 10th |score| for the quantile rule
AUC_STRIDE = 10
SERIES_POINTS = 4000
# Fields that measure the machine rather than the method: left out of comparisons.
TIMING_FIELDS = ("us_per_sample",)


def scores_of(entrant, trace: Trace, record: SharedRecord, timeout: float | None = None):
    """Scores (n, 2), estimates and microseconds per sample, for a contestant or reference.

    A contestant runs in its own process on ``record`` (the trace's measurements, shared
    read-only); a reference scores the trace here.

    Raises
    ------
    DetectorFailure
        If the entrant is unusable, or the detector raises, exits, crashes, runs past
        ``timeout`` seconds, or returns scores of the wrong shape or with NaN/inf.
    """
    if isinstance(entrant, Reference):
        return entrant.scores(trace), {}, math.nan
    if isinstance(entrant, Unusable):
        raise DetectorFailure(entrant.status, entrant.reason)
    return sandbox_for(entrant).run(record, timeout)


@dataclass(frozen=True)
class CaseInfo:
    """Which case a task belongs to (for the rows and the progress bar)."""

    label: str
    group: str
    sweep: str = ""
    sweep_values: tuple[tuple[str, object], ...] = ()


@dataclass(frozen=True)
class ModeJob:
    """One calibration mode to score an entrant in: its thresholds and record key."""

    mode: str
    thresholds: tuple[float, float]
    key: str


@dataclass(frozen=True)
class ScoreJob:
    """An entrant (detector, reference or unusable) and the modes to score it in."""

    entrant: object
    modes: tuple[ModeJob, ...]


@dataclass
class CalibrationTask:
    """Fault-free run ``scenario`` x ``seed``: |score| statistics for each entrant."""

    scenario: Scenario
    seed: int
    entrants: list
    rule: str
    settling: float
    keys: list[str] = field(default_factory=list)  # store key per entrant
    timeout: float | None = None
    salt: int | None = None  # held-out draws; never leaves the harness's processes


@dataclass
class EvaluationTask:
    """One case x seed: every listed entrant scored on the same trace."""

    case: CaseInfo
    scenario: Scenario
    seed: int
    jobs: list[ScoreJob]
    settling: float
    transition: float
    decision: Decision
    suite: str
    want_closed_loop: bool = True
    want_series: bool = False
    timeout: float | None = None
    salt: int | None = None  # held-out draws; never leaves the harness's processes


def run_task(task):
    """Execute a task; picklable entry point for process pools and Dask."""
    if isinstance(task, CalibrationTask):
        return _calibrate(task)
    return _evaluate(task)


def _calibrate(task: CalibrationTask) -> dict:
    trace = simulate(task.scenario, task.seed, task.salt)
    with SharedRecord.of_trace(trace) as record:
        return _calibration_stats(task, trace, record)


def _calibration_stats(task: CalibrationTask, trace: Trace, record: SharedRecord) -> dict:
    w = trace.time >= task.settling
    out = {"diverged": bool(trace.diverged), "stats": []}
    for det in task.entrants:
        try:
            sc, _, _ = scores_of(det, trace, record, task.timeout)
        except DetectorFailure as exc:
            out["stats"].append(
                {**{m: np.zeros(0) for m in MOTORS}, "failure": np.array(str(exc))}
            )
            continue
        stats = {}
        for m, motor in enumerate(MOTORS):
            a = np.abs(sc[w, m])
            if task.rule == "max":
                stats[motor] = np.array([a.max()]) if a.size else np.zeros(0)
            else:
                stats[motor] = a[::QUANTILE_STRIDE].copy()
        out["stats"].append(stats)
    return out


def _decimate(n: int, points: int) -> slice:
    return slice(0, n, max(1, n // points))


class _Case:
    """What every entrant's scoring of one trace shares: the truth, masks, base fields."""

    def __init__(self, task: EvaluationTask, trace: Trace):
        sc = trace.scenario  # with its ranges drawn: the schedule this trace has
        self.task, self.trace = task, trace
        t = trace.time
        self.t_end = float(t[-1] + trace.dt) if len(trace) else 0.0
        self.events = sc.fault_events()
        self.mask = scoring.evaluation_mask(t, trace.fault_active, task.settling, task.transition)
        self.healthy = self.mask & ~np.any(trace.fault_active, axis=1)
        self.auc_idx = np.flatnonzero(self.mask)[::AUC_STRIDE]
        self.dV_true = trace.applied - trace.inputs
        self.base = {
            "suite": task.suite,
            "case": task.case.label,
            "scenario": sc.id,
            "group": task.case.group,
            "sweep": task.case.sweep,
            "seed": task.seed,
            "draw": "public" if task.salt is None else "held-out",
            "diverged": bool(trace.diverged),
            "diverged_at": trace.diverged_at,
        }
        for k, v in task.case.sweep_values:
            self.base[f"sweep:{k}"] = v

    def closed_loop(self) -> dict:
        sc = self.task.scenario
        first = min(
            (e.start for e in self.events if e.start >= self.task.settling),
            default=self.task.settling,
        )
        quality = scoring.closed_loop_quality(self.trace, first, equilibrium_voltage(sc.plant))
        return {**self.base, **quality}

    def series(self) -> dict:
        """The case's own decimated signals (time, angles, voltages, fault intervals)."""
        tr = self.trace
        s = _decimate(len(tr), SERIES_POINTS)
        ev = [
            [e.start, e.end if math.isfinite(e.end) else -1.0, HELICOPTER.index(e.motor)]
            for e in self.events
        ]
        return {
            "time": tr.time[s].astype(np.float64),
            "states": tr.states[s, :3].astype(np.float32),
            "inputs": tr.inputs[s].astype(np.float32),
            "events": np.asarray(ev, dtype=np.float64).reshape(-1, 3),
        }

    def failed(self, name: str, job: ModeJob, exc: DetectorFailure) -> dict:
        rec = {
            **self.base,
            "detector": name,
            "reference": False,
            "calibration": job.mode,
            "status": exc.status,
            "reason": exc.reason,
            "threshold_front": job.thresholds[0],
            "threshold_back": job.thresholds[1],
        }
        return {"key": job.key, "run": rec, "events": [], "series": {}}

    def scored(self, det, job: ModeJob, scores, est, us) -> dict:
        """The run record, event records and series of one entrant in one mode."""
        task, tr, sc = self.task, self.trace, self.task.scenario
        name, thr = det.display_name, job.thresholds
        al = np.column_stack(
            [alarms(scores[:, m], thr[m], tr.dt, task.decision) for m in range(len(MOTORS))]
        )
        rec = {
            **self.base,
            "detector": name,
            "reference": isinstance(det, Reference),
            "calibration": job.mode,
            "status": "ok",
            "reason": "",
            "threshold_front": thr[0],
            "threshold_back": thr[1],
            "us_per_sample": us,
            "model_K_f": sc.model.K_f,
            "plant_K_f": sc.plant.K_f,
            "model_tau_g_over_L_a": sc.model.tau_g / sc.model.L_a,
        }
        evs = scoring.event_metrics(
            tr.time, al, tr.fault_active, self.events, task.settling, self.t_end, tr.diverged
        )
        rec["events"] = len(evs)
        rec["detected"] = sum(e["detected"] for e in evs)
        rec["isolated"] = sum(e["isolated"] for e in evs)
        rec.update(
            scoring.sample_metrics(
                tr.time, al, tr.fault_active, task.settling, task.transition, tr.dt
            )
        )
        rec.update(self._per_motor(scores, est))
        run = RunData(tr.time, tr.dt, scores, est, al, tr.fault_active, self.mask, evs, thr)
        for m in METRICS.values():
            if m.compute is not None:
                rec[m.name] = m.compute(run)
        events_out = [
            {
                **self.base,
                "detector": name,
                "reference": rec["reference"],
                "calibration": job.mode,
                **e,
            }
            for e in evs
        ]
        series = self._scored_series(scores, thr) if task.want_series else {}
        return {"key": job.key, "run": rec, "events": events_out, "series": series}

    def _per_motor(self, scores, est) -> dict:
        """ROC AUC, fault-free offset and estimate RMSE per motor."""
        rec, truth, mask, idx = {}, self.trace.fault_active, self.mask, self.auc_idx
        for m, motor in enumerate(MOTORS):
            rec[f"auc_{motor}"] = scoring.roc_auc(scores[idx, m], truth[idx, m])
            rec[f"offset_{motor}"] = (
                float(np.mean(scores[self.healthy, m])) if self.healthy.any() else None
            )
            ek = f"dV_{motor}"
            rec[f"estimate_rmse_{motor}"] = (
                float(np.sqrt(np.mean((est[ek][mask] - self.dV_true[mask, m]) ** 2)))
                if ek in est and mask.any()
                else None
            )
        return rec

    def _scored_series(self, scores, thr) -> dict:
        s = _decimate(len(self.trace), SERIES_POINTS)
        series = {
            "scores": scores[s].astype(np.float32),
            "thr": np.asarray(thr, dtype=np.float64),
        }
        for m, motor in enumerate(MOTORS):
            lab = self.trace.fault_active[self.auc_idx, m]
            if lab.any() and (~lab).any():
                fpr, tpr = scoring.roc_curve(scores[self.auc_idx, m], lab)
                series[f"roc_{motor}"] = np.vstack([fpr, tpr])
        return series


def _evaluate(task: EvaluationTask) -> dict:
    case = _Case(task, simulate(task.scenario, task.seed, task.salt))
    with SharedRecord.of_trace(case.trace) as record:
        return _scored_case(task, case, record)


def _scored_case(task: EvaluationTask, case: _Case, record: SharedRecord) -> dict:
    out: dict = {"runs": [], "closed_loop": None, "series": {}}
    if task.want_closed_loop:
        out["closed_loop"] = case.closed_loop()
    if task.want_series:
        out["series"] = case.series()
    for job in task.jobs:
        det = job.entrant
        try:
            scores, est, us = scores_of(det, case.trace, record, task.timeout)
        except DetectorFailure as exc:
            out["runs"] += [case.failed(det.display_name, m, exc) for m in job.modes]
            continue
        out["runs"] += [case.scored(det, m, scores, est, us) for m in job.modes]
    return out
