"""A long fault-free flight scored for false alarms, streamed in pieces.

A suite case with a ``duration`` (a fault-free scenario flown longer than its own) gives
the healthy flight a false-alarm rate is measured on. It is simulated in pieces of
:data:`~fdi_bench.bench.tasks.FIT_PIECE` seconds (``simulate_chunks``); each detector
resumes on the next piece in its contestant process (``Detector.resume``), each evaluator
continues its statistic (``Evaluator.resume``), and every row keeps counts only: the
episode counts of :class:`~fdi_bench.score.scoring.SampleCounts`, the sweep's onsets of
:class:`~fdi_bench.score.scoring.SweepCounts` and the sums of the offsets and estimate
errors. A flight of hours costs the memory of a piece. Its records have the fields of any
run's (no event, no AUC: nothing is faulty; metrics computed on whole runs are left out).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time

import numpy as np

from fdi_bench.bench import tasks
from fdi_bench.bench.tasks import (
    EvaluationTask,
    ShowingTask,
    _pieces,
    _Timed,
    evaluator_fields,
    fitted_evaluator,
    run_fields,
    scored_pieces,
    scores_of,
    threshold_fields,
)
from fdi_bench.detect.registry import spec_with
from fdi_bench.sandbox.client import sandbox_for
from fdi_bench.sandbox.entrants import DetectorFailure, row_name
from fdi_bench.sandbox.transport import SharedRecord, SharedScores
from fdi_bench.score import scoring
from fdi_bench.score.metrics import METRICS

__all__ = ["evaluate_streamed", "show_flights", "scores_digest"]


def scores_digest() -> hashlib._Hash:
    """The running digest of a contestant's scores over a flight's pieces."""
    return hashlib.sha256(b"fdi-bench flight scores")


def _digest_add(digest, scores: np.ndarray) -> None:
    digest.update(np.ascontiguousarray(scores, dtype=np.float64).tobytes())


def show_flights(task: ShowingTask) -> dict:
    """Each contestant's scores on the flights of ``task``, as the evaluation will stream
    them: per seed, per entrant, their digest (hex) or its failure as [status, reason]."""
    sc = dataclasses.replace(task.scenario, duration=float(task.duration))
    shown = []
    for seed in task.seeds:
        digests = [scores_digest() for _ in task.entrants]
        failures: list[DetectorFailure | None] = [None] * len(task.entrants)
        pieces = _pieces(sc, seed, tasks.FIT_PIECE, task.salt)
        for _, _, i, scores in scored_pieces(task.entrants, pieces, task.timeout, failures,
                                             reuse=False):  # fmt: skip
            _digest_add(digests[i], scores)
        shown.append([d.hexdigest() if f is None else [f.status, f.reason]
                      for d, f in zip(digests, failures, strict=True)])  # fmt: skip
    return {"shown": shown}


def _as_shown(shown, digest) -> DetectorFailure | None:
    """Why a contestant's evaluation on a flight does not stand against its showing."""
    if isinstance(shown, list):  # it failed when the flight was shown
        status, reason = shown
        return DetectorFailure(status, f"{reason} (on this flight among the calibration flights)")
    if shown != digest.hexdigest():
        return DetectorFailure(
            "inconsistent",
            "scored this healthy flight otherwise than when it was shown among the "
            "calibration flights (the same measurements, pieces and resumes)",
        )
    return None


class _Statistic:
    """One row's alarm logic over a record fed piece by piece, from the first settled
    sample on (the suite's rule from the first sample, as ``motor_alarms`` runs it): a
    built-in evaluator here, a plug-in in its contestant process (its state kept there,
    under the row's record key)."""

    def __init__(self, evaluator, job=None, stream: str = "", timeout: float | None = None,
                 settled_only: bool = True):  # fmt: skip
        self.ev, self.job, self.stream, self.timeout = evaluator, job, stream, timeout
        self.settled_only = settled_only
        self.begun = False

    def step(self, scores: np.ndarray, start: int) -> tuple[np.ndarray, np.ndarray]:
        """Alarms and statistic (n, k) of a piece whose settled samples start at ``start``
        (0 once settled): none and 0 before."""
        n = scores.shape[0]
        first = start if self.settled_only and not self.begun else 0
        al, stat = np.zeros(scores.shape, dtype=np.bool_), np.zeros(scores.shape)
        if first < n:
            al[first:], stat[first:] = self._run(scores[first:])
            self.begun = True
        return al, stat

    def _run(self, scores):
        if self.job is None or self.job.evaluator.contestant is None:
            res = self.ev.resume(scores) if self.begun else self.ev.run(scores)
            return res.alarms, res.statistic
        with SharedScores([scores]) as block:
            box = sandbox_for(self.job.evaluator.contestant)
            return box.evaluate(self.job.state, block, self.timeout, self.stream, self.begun)


@dataclasses.dataclass
class _Row:
    name: str
    key: str
    mode: str
    level: str
    thresholds: tuple
    statistic: _Statistic | None
    sweep: scoring.SweepCounts | None
    counts: scoring.SampleCounts
    evaluator: str | None = None
    extra: dict = dataclasses.field(default_factory=dict)
    failure: DetectorFailure | None = None
    part: str = ""  # where its time goes in --profile ("": the harness's scoring)
    swept_on_scores: bool = False  # the rule's sweep scales |score|, not its statistic
    evaluated: list = dataclasses.field(default_factory=lambda: [0.0, 0])  # [s, samples]


class _Sums:
    """What a detector's rows share, from its scores alone: per motor (the fault channels
    of ``spec``) the sum of the scores over healthy samples (the offset) and of the
    squared estimate errors."""

    def __init__(self, spec):
        self.spec = spec
        k = len(spec.channels)
        self.score = np.zeros(k)
        self.square_error = np.zeros(k)
        self.has_estimate = [False] * k
        self.n = 0
        self.us, self.samples = 0.0, 0

    def add(self, scores, est, us, settled: slice, dv_true) -> None:
        """A piece's scores, estimates and speed; ``settled``: its healthy samples (no
        fault: from settling on, a slice)."""
        self.n += scores[settled].shape[0]
        for m, name in enumerate(self.spec.estimate_names):
            self.score[m] += float(scores[settled, m].sum())
            dv = est.get(name)
            if dv is not None:
                self.has_estimate[m] = True
                err = np.asarray(dv)[settled] - dv_true[settled, m]
                self.square_error[m] += float(err @ err)
        if math.isfinite(us):
            self.us += us * scores.shape[0]
            self.samples += scores.shape[0]

    def fields(self) -> dict:
        rec = {}
        for m, motor in enumerate(self.spec.motors):
            rec[f"auc_{motor}"] = None  # nothing is faulty: no ROC to draw
            rec[f"offset_{motor}"] = float(self.score[m] / self.n) if self.n else None
            rec[f"estimate_rmse_{motor}"] = (
                float(math.sqrt(self.square_error[m] / self.n))
                if self.n and self.has_estimate[m]
                else None
            )
        return rec

    def us_per_sample(self) -> float:
        return self.us / self.samples if self.samples else math.nan


def _rows_of(task: EvaluationTask, job, dt: float) -> list[_Row]:
    """The rows one entrant is scored in on the flight: per mode, the suite's rule (if
    still to compute) and each evaluator's, with their alarm logic."""
    det, out = job.entrant, []
    spec = task.scenario.spec
    rule = spec_with("far", confirm=task.decision.confirm, hold=task.decision.hold)
    for mode in job.modes:
        if mode.key is not None:  # the rule at its own thresholds: far with them set
            thr = tuple(float(x) for x in mode.thresholds)
            state = {"thresholds_": np.asarray(thr), "dt_": np.asarray(dt),
                     "calibration_": np.array("{}")}  # fmt: skip
            logic = _Statistic(fitted_evaluator(rule, state), settled_only=False)
            out.append(_Row(det.display_name, mode.key, mode.mode, "own", thr, logic,
                            scoring.SweepCounts(thr, None, dt, spec),
                            scoring.SampleCounts(task.clearing_allowance, dt, spec),
                            swept_on_scores=True))  # fmt: skip
        for e in mode.evaluators:
            ev = e.evaluator
            name = row_name(det.display_name, ev)
            row = _Row(name, e.key, mode.mode, ev.level, (math.nan,) * len(spec.channels),
                       None, None, scoring.SampleCounts(task.clearing_allowance, dt, spec),
                       evaluator=None if ev.rule else e.label,
                       part=f"evaluator {ev.key_label}")  # fmt: skip
            out.append(row)
            if ev.failure is not None:  # it failed to load, or has no budget to be set to
                row.failure = DetectorFailure(*ev.failure)
                continue
            if e.state is None or "failure" in e.state:
                why = "" if e.state is None else str(e.state["failure"])
                status, _, reason = why.partition(": ")
                row.failure = DetectorFailure(status or "error",
                                              f"{reason} (in the evaluator's fit)")  # fmt: skip
                continue
            row.thresholds = tuple(float(x) for x in e.state["thresholds_"])
            fitted = fitted_evaluator(ev.spec, e.state) if ev.contestant is None else None
            row.statistic = _Statistic(fitted, e, e.key, task.timeout)
            if ev.level == "own" and ev.level_free:
                row.sweep = scoring.SweepCounts(row.thresholds, ev.clear, dt, spec)
            row.extra = evaluator_fields(e, spec.motors)
    return out


def evaluate_streamed(task: EvaluationTask) -> dict:
    """The records of every entrant of ``task`` on its fault-free flight of
    ``task.duration`` seconds, simulated, scored and counted piece by piece."""
    sc = dataclasses.replace(task.scenario, duration=float(task.duration))
    entrants: list = []  # (job, its rows, its sums, its failure)
    digests: dict = {}  # per contestant shown the flight before: its scores' digest
    diverged, diverged_at = False, None
    # The piece as tasks says now (a study or a test may set it), as the calibration does.
    for k, piece in enumerate(_pieces(sc, task.seed, tasks.FIT_PIECE, task.salt)):
        dt = piece.dt
        if not entrants and k == 0:
            entrants = [[job, _rows_of(task, job, dt), _Sums(sc.spec), None]
                        for job in task.jobs]  # fmt: skip
            shown = task.shown or {}
            digests = {job.entrant.display_name: scores_digest() for job in task.jobs
                       if job.entrant.display_name in shown}  # fmt: skip
        diverged |= bool(piece.diverged)
        diverged_at = diverged_at if diverged_at is not None else piece.diverged_at
        settled = scoring.from_time(piece.time, task.settling)
        start = settled.start
        healthy = np.zeros(len(piece), dtype=np.bool_)
        healthy[settled] = True  # no fault: every settled sample
        truth = np.zeros((len(piece), len(sc.spec.channels)), dtype=np.bool_)
        dv_true = piece.applied - piece.inputs
        with SharedRecord.of_trace(piece, reuse=False) as record:
            for entry in entrants:
                job, rows, sums, failure = entry
                if failure is not None:
                    continue
                try:
                    scores, est, us = scores_of(job.entrant, piece, record, task.timeout,
                                                resume=k > 0)  # fmt: skip
                except DetectorFailure as exc:
                    entry[3] = exc
                    continue
                if (digest := digests.get(job.entrant.display_name)) is not None:
                    _digest_add(digest, scores)
                sums.add(scores, est, us, settled, dv_true)
                for row in rows:
                    _add(row, scores, start, healthy, truth)
    for entry in entrants:
        name = entry[0].entrant.display_name
        if entry[3] is None and name in digests:
            entry[3] = _as_shown(task.shown[name], digests[name])
    base = {
        "suite": task.suite, "case": task.case.label, "scenario": task.scenario.id,
        "group": task.case.group, "sweep": task.case.sweep, "seed": task.seed,
        "draw": "public" if task.salt is None else "held-out", "diverged": diverged,
        "diverged_at": diverged_at, "healthy_flight_s": float(task.duration),
    }  # fmt: skip
    out: dict = {"runs": [], "closed_loop": None, "series": {}}
    if task.want_closed_loop:  # no closed-loop quality over hours: the fields it has
        out["closed_loop"] = {**base, "cl_after": task.settling}
    for job, rows, sums, failure in entrants:
        for row in rows:
            out["runs"].append(_record(task, base, job.entrant, row, sums, failure))
    return out


def _add(row: _Row, scores, start: int, healthy, truth) -> None:
    if row.failure is not None:
        return
    try:
        if row.part:  # an evaluator's row: its own time, apart from the detector's
            st = row.statistic
            first = start if st.settled_only and not st.begun else 0  # as step() does
            t0 = time.perf_counter()
            with _Timed(row.part):
                al, stat = st.step(scores, start)
            row.evaluated[0] += time.perf_counter() - t0
            row.evaluated[1] += max(0, len(scores) - first)
        else:
            al, stat = row.statistic.step(scores, start)
    except DetectorFailure as exc:
        row.failure = DetectorFailure(exc.status, f"{exc.reason} (in the evaluator)")
        return
    row.counts.add(al, truth, healthy, healthy)
    if row.sweep is not None:
        row.sweep.add(np.abs(scores) if row.swept_on_scores else stat, healthy)


def _record(task, base, det, row: _Row, sums: _Sums, failure) -> dict:
    failure = failure or row.failure
    if failure is not None:
        rec = {**base, "detector": row.name, "reference": False, "calibration": row.mode,
               "level": row.level, "status": failure.status, "reason": failure.reason,
               **threshold_fields(task.scenario.spec, row.thresholds)}  # fmt: skip
        return {"key": row.key, "run": rec, "events": [], "curve": None, "series": {}}
    rec = run_fields(base, row.name, det, row.mode, row.level, row.thresholds,
                     sums.us_per_sample(), task.scenario, row.evaluator)  # fmt: skip
    rec.update(events=0, detected=0, carried=0, isolated=0)
    rec.update(row.counts.record())
    rec.update(sums.fields())
    for m in METRICS.values():  # computed on whole runs: a streamed flight has none
        if m.compute is not None:
            rec[m.name] = None
    rec.update(row.extra)
    if row.part:
        seconds, samples = row.evaluated
        rec["evaluator_us_per_sample"] = seconds / samples * 1e6 if samples else None
    curve = row.sweep.curve() if row.sweep is not None else None
    return {"key": row.key, "run": rec, "events": [], "curve": curve, "series": {}}
