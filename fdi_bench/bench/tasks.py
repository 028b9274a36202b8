"""The units of work of a suite run, as plain functions that any worker can execute.

A task receives everything it needs (scenario, seed, contestants, thresholds, settings)
and returns plain data; it keeps its trace only while it scores it. It simulates the trace
here and hands each contestant only the measurements, read-only, in the contestant's own
process (:mod:`fdi_bench.sandbox`); scoring uses this process's time base and truth.
The same functions run in-process, in a process pool or on a Dask cluster, so results do
not depend on where they ran.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fdi_bench.evaluate.calibration import CalibrationData
from fdi_bench.evaluate.decision import Decision, motor_alarms
from fdi_bench.sandbox.client import contestants_cpu, sandbox_for
from fdi_bench.sandbox.entrants import (
    DetectorFailure,
    EvaluatorEntrant,
    Reference,
    Unusable,
    row_name,
)
from fdi_bench.sandbox.transport import SharedRecord, SharedScores
from fdi_bench.score import scoring
from fdi_bench.score.metrics import METRICS
from fdi_bench.score.scoring import RunData
from fdi_bench.sim.scenario import Scenario
from fdi_bench.sim.signals import SignalSpec
from fdi_bench.sim.simulation import Trace, simulate, simulate_chunks

__all__ = [
    "CalibrationTask",
    "CalibrationRunsTask",
    "FitTask",
    "EvaluatorJob",
    "EvaluationTask",
    "ModeJob",
    "ScoreJob",
    "scores_of",
    "threshold_fields",
]

QUANTILE_STRIDE = 10  # calibration keeps every 10th |score| for the quantile rule
AUC_STRIDE = 10
SERIES_POINTS = 4000
FIT_PIECE = 60.0  # seconds of a long calibration run simulated and scored at a time
# Fields that measure the machine rather than the method: left out of comparisons.
TIMING_FIELDS = ("us_per_sample", "evaluator_us_per_sample")


def scores_of(
    entrant, trace: Trace, record: SharedRecord, timeout: float | None = None,
    resume: bool = False,
):  # fmt: skip
    """Scores (n, k), estimates and microseconds per sample, for a contestant or reference.

    A contestant runs in its own process on ``record`` (the trace's measurements, shared
    read-only); a reference scores the trace here. ``resume``: ``trace`` is the next piece
    of the record the last call scored.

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
    with _Timed(_part_of(entrant)):
        return sandbox_for(entrant).run(record, timeout, resume)


@dataclass(frozen=True)
class CaseInfo:
    """Which case a task belongs to (for the rows and the progress bar)."""

    label: str
    group: str
    sweep: str = ""
    sweep_values: tuple[tuple[str, object], ...] = ()


@dataclass(frozen=True)
class EvaluatorJob:
    """One evaluator row of an entrant in a mode: the evaluator, its fitted state (from a
    :class:`FitTask`: arrays, a ``failure`` text if the fit failed, or None if it was
    never fitted) and record key."""

    evaluator: EvaluatorEntrant
    state: dict | None
    key: str

    @property
    def label(self) -> str:
        return self.evaluator.label


@dataclass(frozen=True)
class ModeJob:
    """One calibration mode to score an entrant in: its thresholds and record key (None
    when only evaluator rows are still to compute), and the evaluator rows."""

    mode: str
    thresholds: tuple[float, float]
    key: str | None
    evaluators: tuple[EvaluatorJob, ...] = ()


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
class FitTask:
    """Fault-free runs of one calibration scenario (every calibration seed): each
    entrant's settled scores, to calibrate each evaluator on all seeds at once.

    With a ``duration`` (seconds, beyond the scenario's own) each run is simulated and
    scored in pieces of :data:`FIT_PIECE` seconds, the contestants resuming where the last
    piece left them, and the scores are kept on disk until the evaluators are fitted."""

    scenario: Scenario
    seeds: list[int]
    entrants: list
    evaluators: list[EvaluatorEntrant]
    settling: float
    keys: list[list[str]] = field(default_factory=list)  # per entrant, per evaluator
    timeout: float | None = None
    salt: int | None = None  # held-out draws; never leaves the harness's processes
    duration: float | None = None


@dataclass
class CalibrationRunsTask:
    """The fault-free runs of one calibration scenario, each simulated and scored once for
    both uses: per seed, the decision rule's |score| statistics (``calibrations``, one
    :class:`CalibrationTask` per seed of ``fit``, in its order, possibly with no
    entrants left to compute) and the evaluators' fit on all seeds (``fit``)."""

    calibrations: list[CalibrationTask]
    fit: FitTask


@dataclass
class ShowingTask:
    """Healthy evaluation flights of ``scenario`` (``duration`` s, per seed) shown to the
    contestants among the calibration flights of a held-out run, streamed in the same
    pieces: each contestant's scores are digested, and its evaluation on the flight must
    give the same (``fdi_bench.bench.healthy``). So a contestant cannot score calibration
    flights one way and the healthy flights that count its false alarms another."""

    scenario: Scenario
    seeds: list[int]
    duration: float
    entrants: list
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
    clearing_allowance: float = 0.0
    # A fault-free flight this long (s), streamed in pieces (``fdi_bench.bench.healthy``).
    duration: float | None = None
    # Per contestant, the digest of its scores when the flight was shown among the
    # calibration flights (a ShowingTask), or its failure there as [status, reason].
    shown: dict | None = None


# The running task's wall seconds per part, for ``--profile`` (per thread: a Dask worker
# may run several tasks at once).
_TASK = threading.local()
SIMULATE_PART, SCORE_PART = "simulate the closed loop", "score and record (harness)"


class _Timed:
    """Adds the wall time of its ``with`` block to the running task's part ``name``."""

    def __init__(self, name: str):
        self.name = name

    def __enter__(self):
        self.t0 = time.perf_counter()

    def __exit__(self, *exc) -> None:
        parts = getattr(_TASK, "parts", None)
        if parts is not None:  # outside a task (a direct call): nothing to add to
            parts[self.name] = parts.get(self.name, 0.0) + time.perf_counter() - self.t0


def _simulated(scenario, seed, salt) -> Trace:
    with _Timed(SIMULATE_PART):
        return simulate(scenario, seed, salt)


def _pieces(scenario, seed, chunk, salt):
    """:func:`simulate_chunks`, each piece's simulation timed."""
    it = simulate_chunks(scenario, seed, chunk, salt)
    while True:
        with _Timed(SIMULATE_PART):
            piece = next(it, None)
        if piece is None:
            return
        yield piece


def scored_pieces(entrants: list, pieces, timeout: float | None, failures: list,
                  reuse: bool = True):  # fmt: skip
    """Each piece of one record (``pieces``: whole, or resumed piece after piece) scored
    by each entrant that has not failed on it: ``(k, piece, i, scores)`` in order, while
    the piece is shared. An entrant's failure goes into ``failures[i]`` (a streamed
    record cannot resume past it) and it gets no further piece."""
    for k, piece in enumerate(pieces):
        with SharedRecord.of_trace(piece, reuse=reuse) as record:
            for i, det in enumerate(entrants):
                if failures[i] is not None:
                    continue
                try:
                    scores = scores_of(det, piece, record, timeout, resume=k > 0)[0]
                except DetectorFailure as exc:
                    failures[i] = exc
                    continue
                yield k, piece, i, scores


def _part_of(entrant) -> str:
    return f"detector {entrant.display_name}"


def timed(work, task) -> dict:
    """``work(task)``, its result carrying ``cpu_s`` (CPU seconds of this process and of
    its contestant processes on the task), ``pid`` (where it ran) and ``parts`` (wall
    seconds per part: the simulation, each detector's runs with their transfer, each
    evaluator, the harness's scoring as the rest), for ``--profile``."""
    t0, c0 = time.process_time(), contestants_cpu()
    w0 = time.perf_counter()
    _TASK.parts = {}
    try:
        res = work(task)
    finally:
        parts, _TASK.parts = _TASK.parts, None
    res["cpu_s"] = time.process_time() - t0 + contestants_cpu() - c0
    res["pid"] = os.getpid()
    parts[SCORE_PART] = max(0.0, time.perf_counter() - w0 - sum(parts.values()))
    res["parts"] = parts
    return res


def evaluator_state(ev) -> dict[str, np.ndarray]:
    """A calibrated evaluator's fitted attributes as arrays (store- and pickle-safe)."""
    state = {k: np.asarray(v, dtype=np.float64) for k, v in vars(ev).items()
             if k.endswith("_") and not k.startswith("_") and k != "calibration_"}  # fmt: skip
    state["calibration_"] = np.array(json.dumps(ev.calibration_, default=float))
    return state


_PROTOTYPES: dict[str, object] = {}  # built-in evaluator per spec, looked up once


def _prototype(spec: str):
    """The built-in evaluator ``spec``, unfitted (the registry is read once per spec)."""
    from fdi_bench.evaluate.registry import get_evaluator

    if spec not in _PROTOTYPES:
        _PROTOTYPES[spec] = get_evaluator(spec)
    return _PROTOTYPES[spec]


def fitted_evaluator(spec: str, state: dict[str, np.ndarray]):
    """The evaluator ``spec`` with the fitted ``state`` restored (built-ins only)."""
    ev = _prototype(spec).clone()  # unfitted: the parameters only
    for k, v in state.items():
        if k == "calibration_":
            ev.calibration_ = json.loads(str(v))
        elif k == "dt_":
            ev.dt_ = float(v)
        else:
            setattr(ev, k, np.asarray(v, dtype=np.float64))
    ev._state = None
    return ev


def run_fit(task: FitTask) -> dict:
    """Per entrant: each evaluator's fitted state, or the failure."""
    with tempfile.TemporaryDirectory(prefix="fdi-bench-fit-") as folder:
        return _fit_in(task, Path(folder))


class _ScoreSink:
    """One entrant's settled scores of every calibration run: in memory, or appended to
    a file per run (a long run's) and read back as a read-only memory map."""

    def __init__(self, folder: Path | None, name: str):
        self.folder, self.name = folder, name
        self.parts: list[list[np.ndarray]] = []
        self.paths: list[Path] = []
        self.rows: list[int] = []
        self.width = 0  # scores per sample: the plant's fault channels

    def new_run(self) -> None:
        self.parts.append([])
        self.rows.append(0)
        if self.folder is not None:
            self.paths.append(self.folder / f"{self.name}-{len(self.paths)}.f64")
            self.paths[-1].touch()

    def add(self, scores: np.ndarray) -> None:
        a = np.ascontiguousarray(scores, dtype=np.float64)
        self.rows[-1] += a.shape[0]
        self.width = a.shape[1]
        if self.folder is None:
            self.parts[-1].append(a)
        else:
            with open(self.paths[-1], "ab") as f:
                a.tofile(f)  # the bytes as they are in memory, not a copy of them first

    def records(self) -> list[np.ndarray]:
        if self.folder is None:
            return [np.concatenate(p) if len(p) != 1 else p[0] for p in self.parts]
        return [
            np.memmap(path, dtype=np.float64, mode="r", shape=(n, self.width))
            if n
            else np.zeros((0, self.width))
            for path, n in zip(self.paths, self.rows, strict=True)
        ]


def _fit_in(task: FitTask, folder: Path) -> dict:
    long = task.duration is not None
    sinks = [_ScoreSink(folder if long else None, str(i)) for i in range(len(task.entrants))]
    failures: list[DetectorFailure | None] = [None] * len(task.entrants)
    dt = None
    piece_samples = None
    for seed in task.seeds:
        sc = task.scenario
        if long:  # never held whole, so not bound by the one-trace memory limit
            sc = dataclasses.replace(sc, duration=float(task.duration))
        for sink in sinks:
            sink.new_run()
        chunk = FIT_PIECE if long else sc.duration
        pieces = _pieces(sc, seed, chunk, task.salt)
        last = None
        for _, trace, i, scores in scored_pieces(task.entrants, pieces, task.timeout,
                                                 failures, reuse=not long):  # fmt: skip
            if trace is not last:  # the piece's own quantities, once
                last, w = trace, scoring.from_time(trace.time, task.settling)
                dt, piece_samples = trace.dt, piece_samples or len(trace)
            sinks[i].add(scores[w])
    why = [None if f is None else str(f) for f in failures]
    return {"fits": _fitted(task, sinks, why, dt, piece_samples)}


def _fitted(task: FitTask, sinks: list[_ScoreSink], failures: list[str | None], dt,
            piece_samples) -> list[list[dict]]:  # fmt: skip
    """Per entrant, each evaluator's fitted state (or failure) on the collected scores."""
    fits = []
    for i in range(len(task.entrants)):
        records = None if failures[i] else sinks[i].records()
        # One view of them for all its built-in evaluators: their fits share its passes
        # (the mean and deviation of the scores, for one).
        data = None if records is None else CalibrationData(records, piece_samples)
        shared = None  # the records in shared memory, once, for the plug-in evaluators
        row = []
        try:
            for ev in task.evaluators:
                if not ev.applies_to(task.entrants[i]):
                    continue
                if failures[i] is not None:
                    row.append({"failure": np.array(failures[i])})
                elif ev.failure is not None:
                    row.append({"failure": np.array(": ".join(ev.failure))})
                elif ev.contestant is None:
                    with _Timed(f"evaluator {ev.key_label}"):
                        row.append(_builtin_fit(ev.spec, data, dt))
                else:
                    shared = shared or SharedScores(records)
                    # The limit is per trace of 10^6 samples: a long calibration gets more.
                    limit = task.timeout and task.timeout * max(1.0, shared.n / 1e6)
                    try:
                        with _Timed(f"evaluator {ev.key_label}"):
                            state = sandbox_for(ev.contestant).calibrate(
                                shared, dt, piece_samples, limit
                            )
                    except DetectorFailure as exc:
                        state = {"failure": np.array(str(exc))}
                    row.append(state)
        finally:
            if shared is not None:
                shared.close()
        fits.append(row)
        del records
    return fits


def _builtin_fit(spec: str, data, dt: float) -> dict:
    try:
        ev = _prototype(spec).clone().calibrate(data, dt)
    except ValueError as exc:  # e.g. no settled samples
        return {"failure": np.array(f"error: {exc}")}
    return evaluator_state(ev)


def run_calibration(task: CalibrationTask) -> dict:
    trace = _simulated(task.scenario, task.seed, task.salt)
    w = scoring.from_time(trace.time, task.settling)
    motors = task.scenario.spec.motors
    stats = []
    with SharedRecord.of_trace(trace) as record:
        for det in task.entrants:
            try:
                sc = scores_of(det, trace, record, task.timeout)[0]
            except DetectorFailure as exc:
                stats.append(_failed_stats(exc, motors))
                continue
            stats.append(_rule_stats(sc, w, task.rule, motors))
    return {"diverged": bool(trace.diverged), "stats": stats}


def run_calibration_and_fit(task: CalibrationRunsTask) -> dict:
    """Each seed's trace simulated once, and each entrant scored once on it, for both the
    rule's statistics and the evaluators' fit (its scores dropped once used)."""
    fit = task.fit
    sinks = [_ScoreSink(None, str(i)) for i in range(len(fit.entrants))]
    failures: list[str | None] = [None] * len(fit.entrants)
    in_fit = {det.display_name: i for i, det in enumerate(fit.entrants)}
    out: dict = {"calibrations": []}
    dt = piece_samples = None
    for ctask in task.calibrations:
        trace = _simulated(ctask.scenario, ctask.seed, ctask.salt)
        dt, piece_samples = trace.dt, piece_samples or len(trace)
        w = scoring.from_time(trace.time, fit.settling)
        w_rule = scoring.from_time(trace.time, ctask.settling)
        for sink in sinks:
            sink.new_run()
        for_rule = {det.display_name for det in ctask.entrants}
        stats = {}
        fit_only = [det for det in fit.entrants if det.display_name not in for_rule]
        with SharedRecord.of_trace(trace) as record:
            for det in [*ctask.entrants, *fit_only]:
                name = det.display_name
                i = in_fit.get(name)
                fitting = i is not None and failures[i] is None
                if not fitting and name not in for_rule:
                    continue  # it failed on an earlier run of the fit
                try:
                    sc = scores_of(det, trace, record, ctask.timeout)[0]
                except DetectorFailure as exc:
                    stats[name] = _failed_stats(exc, ctask.scenario.spec.motors)
                    if fitting:
                        failures[i] = str(exc)
                    continue
                if name in for_rule:
                    stats[name] = _rule_stats(sc, w_rule, ctask.rule, ctask.scenario.spec.motors)
                if fitting:
                    sinks[i].add(sc[w])
        rule_stats = [stats[det.display_name] for det in ctask.entrants]
        out["calibrations"].append({"diverged": bool(trace.diverged), "stats": rule_stats})
    out["fits"] = _fitted(fit, sinks, failures, dt, piece_samples)
    return out


def _failed_stats(exc: DetectorFailure, motors: tuple[str, ...]) -> dict:
    return {**{m: np.zeros(0) for m in motors}, "failure": np.array(str(exc))}


def _rule_stats(sc: np.ndarray, w: slice, rule: str, motors: tuple[str, ...]) -> dict:
    """|score| statistics of one entrant's scores after settling (``w``), per motor (the
    plant's fault channels ``motors``): the maximum (rule ``max``), or every
    :data:`QUANTILE_STRIDE`-th value."""
    stats = {}
    for m, motor in enumerate(motors):
        a = np.abs(sc[w, m])
        if rule == "max":
            stats[motor] = np.array([a.max()]) if a.size else np.zeros(0)
        else:
            stats[motor] = a[::QUANTILE_STRIDE].copy()
    return stats


def _decimate(n: int, points: int) -> slice:
    return slice(0, n, max(1, n // points))


class _Case:
    """What every entrant's scoring of one trace shares: the truth, masks, base fields."""

    def __init__(self, task: EvaluationTask, trace: Trace):
        sc = trace.scenario  # with its ranges drawn: the schedule this trace has
        self.task, self.trace = task, trace
        self.spec: SignalSpec = trace.spec
        t = trace.time
        self.t_end = float(t[-1] + trace.dt) if len(trace) else 0.0
        self.events = sc.fault_events()
        self.mask = scoring.evaluation_mask(t, trace.fault_active, task.settling, task.transition)
        faulty = np.any(trace.fault_active, axis=1)
        self.healthy = self.mask & ~faulty
        self.first_fault = int(np.argmax(faulty)) if faulty.any() else -1  # -1: none
        self.n_healthy = int(np.count_nonzero(self.healthy))
        self.truth = np.ascontiguousarray(trace.fault_active, dtype=np.bool_)
        self.auc_idx = np.flatnonzero(self.mask)[::AUC_STRIDE]
        dV_true = trace.applied - trace.inputs  # per motor, on the scored samples
        k = len(self.spec.channels)
        self.dV_true_masked = [np.ascontiguousarray(dV_true[:, m][self.mask]) for m in range(k)]
        self.auc_truth = [trace.fault_active[:, m][self.auc_idx] for m in range(k)]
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
        quality = scoring.closed_loop_quality(self.trace, first, sc.system.trim_input(sc.plant))
        row = {**self.base, **quality}
        if sc.ranges:  # what was drawn for this run (held out: known only from the salt)
            row["drawn"] = json.dumps(self.trace.scenario.drawn_values(sc.ranges))
        return row

    def series(self) -> dict:
        """The case's own decimated signals (time, angles, voltages, fault intervals)."""
        tr = self.trace
        s = _decimate(len(tr), SERIES_POINTS)
        ev = [
            [e.start, e.end if math.isfinite(e.end) else -1.0, self.spec.index(e.motor)]
            for e in self.events
        ]
        return {
            "time": tr.time[s].astype(np.float64),
            "states": tr.states[s, : len(self.spec.outputs)].astype(np.float32),
            "inputs": tr.inputs[s].astype(np.float32),
            "events": np.asarray(ev, dtype=np.float64).reshape(-1, 3),
        }

    def failed(self, name: str, job: ModeJob, exc: DetectorFailure) -> list[dict]:
        """The failure records of one entrant in one mode: its own, its evaluator rows'."""
        out = (
            [] if job.key is None else [self._failed(name, job.mode, job.key, job.thresholds, exc)]
        )
        for e in job.evaluators:
            ev = e.evaluator
            out.append(self._failed(row_name(name, ev), job.mode, e.key, self._no_thresholds,
                                    exc, ev.level))  # fmt: skip
        return out

    def _failed(self, name, mode, key, thr, exc: DetectorFailure, level: str = "own") -> dict:
        rec = {
            **self.base,
            "detector": name,
            "reference": False,
            "calibration": mode,
            "level": level,
            "status": exc.status,
            "reason": exc.reason,
            **threshold_fields(self.spec, thr),
        }
        return {"key": key, "run": rec, "events": [], "curve": None, "series": {}}

    @property
    def _no_thresholds(self) -> tuple[float, ...]:
        return (math.nan,) * len(self.spec.channels)

    def scored(self, det, job: ModeJob, scores, est, us, shared: tuple) -> list[dict]:
        """The records of one entrant in one mode: the suite's decision rule (if still to
        compute), then each evaluator's row, alarms from the evaluator run after settling.
        ``shared``: :meth:`of_scores` of these scores (the same for every row)."""
        task, tr = self.task, self.trace
        out = []
        if job.key is not None:
            al = motor_alarms(scores, job.thresholds, tr.dt, task.decision)
            out.append(
                self._record(det.display_name, det, job.mode, job.key, job.thresholds, al,
                             scores, est, us, task.want_series, (np.abs(scores), None),
                             shared)
            )  # fmt: skip
        start = scoring.from_time(tr.time, task.settling).start
        for e in job.evaluators:
            ev = e.evaluator
            name = row_name(det.display_name, ev)
            if ev.failure is not None:  # it failed to load, or has no budget to be set to
                exc = DetectorFailure(*ev.failure)
                out.append(self._failed(name, job.mode, e.key, self._no_thresholds, exc, ev.level))
                continue
            if e.state is None or "failure" in e.state:
                why = "" if e.state is None else str(e.state["failure"])
                status, _, reason = why.partition(": ")
                exc = DetectorFailure(status or "error", f"{reason} (in the evaluator's fit)")
                out.append(self._failed(name, job.mode, e.key, self._no_thresholds, exc, ev.level))
                continue
            al = np.empty(scores.shape, dtype=np.bool_)
            stat = np.empty(scores.shape)
            al[:start], stat[:start] = False, 0.0  # before settling: no alarm, statistic 0
            t0 = time.perf_counter()
            try:
                if start < len(scores):
                    al[start:], stat[start:] = _evaluated(e, scores[start:], task.timeout)
            except DetectorFailure as exc:
                exc = DetectorFailure(exc.status, f"{exc.reason} (in the evaluator)")
                out.append(self._failed(name, job.mode, e.key, self._no_thresholds, exc, ev.level))
                continue
            took = time.perf_counter() - t0  # the evaluator's, not the scoring's below
            thr = tuple(float(x) for x in e.state["thresholds_"])
            # The sweep scales the level on the statistic: only where it does not depend
            # on the level, and once per statistic (the rows at the budget repeat it).
            swept = ev.level == "own" and ev.level_free
            rec = self._record(name, det, job.mode, e.key, thr, al, scores, est, us, False,
                               (stat, ev.clear) if swept else None, shared,
                               evaluator=None if ev.rule else e.label,
                               level=ev.level)  # fmt: skip
            rec["run"].update(evaluator_fields(e, self.spec.motors))
            # Its own time, apart from the detector's (us_per_sample): per settled sample.
            evaluated = len(scores) - start
            rec["run"]["evaluator_us_per_sample"] = (
                took / evaluated * 1e6 if evaluated > 0 else None
            )
            out.append(rec)
        return out

    def _record(self, name, det, mode, key, thr, al, scores, est, us, want_series,
                statistic, shared, evaluator=None, level="own") -> dict:  # fmt: skip
        """The run record, event records, trade-off curve and series of one entrant, mode
        and alarm rule; ``statistic`` is (decision statistic (n, channels), its clear level) to
        sweep for the trade-off curve, or None for no curve."""
        task, tr = self.task, self.trace
        rec = run_fields(self.base, name, det, mode, level, thr, us, task.scenario, evaluator)
        evs = scoring.event_metrics(
            tr.time, al, self.truth, self.events, task.settling, self.t_end, tr.diverged,
            self.spec,
        )  # fmt: skip
        rec["events"] = len(evs)
        rec["detected"] = sum(e["detected"] for e in evs)
        rec["carried"] = sum(e["carried"] for e in evs)
        rec["isolated"] = sum(e["isolated"] for e in evs)
        rec.update(
            scoring.sample_metrics(
                tr.time,
                al,
                self.truth,
                task.settling,
                task.transition,
                tr.dt,
                mask=self.mask,
                healthy=self.healthy,
                allowance=task.clearing_allowance,
                spec=self.spec,
            )
        )
        per_motor, of_scores = shared
        rec.update(per_motor)
        run = RunData(
            tr.time, tr.dt, scores, est, al, tr.fault_active, self.mask, evs, thr, self.healthy,
            self.spec,
        )  # fmt: skip
        for m in METRICS.values():
            if m.compute is not None:
                rec[m.name] = of_scores[m.name] if m.name in of_scores else m.compute(run)
        events_out = [
            {
                **self.base,
                "detector": name,
                "reference": rec["reference"],
                "calibration": mode,
                "level": level,
                **e,
            }
            for e in evs
        ]
        series = self._scored_series(scores, thr) if want_series else {}
        curve = None
        if statistic is not None:
            curve = scoring.tradeoff_curve(
                tr.time, statistic[0], thr, statistic[1], self.healthy, evs, tr.dt,
                self.first_fault, self.spec,
            )  # fmt: skip
        return {"key": key, "run": rec, "events": events_out, "curve": curve, "series": series}

    def of_scores(self, scores, est) -> tuple[dict, dict]:
        """What an entrant's rows share, as it depends on its scores alone: the
        :meth:`per_motor` fields, and the values of the ``scores_only`` metrics."""
        tr = self.trace
        run = RunData(tr.time, tr.dt, scores, est, None, tr.fault_active, self.mask, [],
                      None, self.healthy, self.spec)  # fmt: skip
        shared = {m.name: m.compute(run) for m in METRICS.values()
                  if m.compute is not None and m.scores_only}  # fmt: skip
        return self.per_motor(scores, est), shared

    def per_motor(self, scores, est) -> dict:
        """ROC AUC, fault-free offset and estimate RMSE per motor (of the scores alone, so
        computed once for all of an entrant's rows)."""
        # Each column read in place, its masked values gathered in one pass: the values
        # numpy's indexing gives in the same order, so the same means.
        rec, mask, idx, n_healthy = {}, self.mask, self.auc_idx, self.n_healthy
        for m, (motor, ek) in enumerate(zip(self.spec.motors, self.spec.estimate_names,
                                            strict=True)):  # fmt: skip
            col = scores[:, m]
            rec[f"auc_{motor}"] = scoring.roc_auc(col[idx], self.auc_truth[m])
            rec[f"offset_{motor}"] = (
                float(np.mean(scoring.masked(col, self.healthy, n_healthy))) if n_healthy else None
            )
            rec[f"estimate_rmse_{motor}"] = (
                float(np.sqrt(np.mean(scoring.masked_square_error(est[ek], mask,
                                                                  self.dV_true_masked[m]))))
                if ek in est and self.dV_true_masked[m].size
                else None
            )  # fmt: skip
        return rec

    def _scored_series(self, scores, thr) -> dict:
        s = _decimate(len(self.trace), SERIES_POINTS)
        series = {
            "scores": scores[s].astype(np.float32),
            "thr": np.asarray(thr, dtype=np.float64),
        }
        for m, motor in enumerate(self.spec.motors):
            lab = self.auc_truth[m]  # the truth at the AUC's samples
            if lab.any() and (~lab).any():
                fpr, tpr = scoring.roc_curve(scores[self.auc_idx, m], lab)
                series[f"roc_{motor}"] = np.vstack([fpr, tpr])
        return series


def run_fields(base: dict, name: str, det, mode: str, level: str, thr, us, scenario,
               evaluator: str | None = None) -> dict:  # fmt: skip
    """The fields every ok run record starts with: who, at which level and thresholds
    (per fault channel of the scenario's plant), how fast, and what the plant's
    :meth:`~fdi_bench.sim.plant.Plant.study` keeps of the model the detector was given
    against the true plant."""
    rec = {
        **base,
        "detector": name,
        "reference": isinstance(det, Reference),
        "calibration": mode,
        "level": level,
        "status": "ok",
        "reason": "",
        **threshold_fields(scenario.spec, thr),
        "us_per_sample": us,
        **scenario.system.study(scenario),
    }
    if evaluator is not None:
        rec["evaluator"] = evaluator
    return rec


def threshold_fields(spec: SignalSpec, thr) -> dict:
    """A row's thresholds, ``threshold_<channel>`` per fault channel of ``spec``."""
    return {f"threshold_{m}": thr[i] for i, m in enumerate(spec.motors)}


def evaluator_fields(job: EvaluatorJob, motors: tuple[str, ...]) -> dict:
    """How an evaluator row's levels were set (read off the data, a fitted tail, ...), the
    alarms they give on its calibration data and its false-alarm target."""
    cal = json.loads(str(job.state["calibration_"]))
    rec = {
        "evaluator_calibration": str(cal.get("method", ""))[:40],
        "evaluator_calibration_hours": _float(cal.get("hours"), 0.0),
    }
    for m, motor in enumerate(motors):
        n = cal.get(f"alarms_{m}")
        if isinstance(n, int | float) and not isinstance(n, bool) and math.isfinite(n):
            rec[f"evaluator_calibration_alarms_{motor}"] = int(n)
        for end in ("lo", "hi"):  # a fitted tail: the rate its level gives, bounded
            v = cal.get(f"rate_{end}_{m}")
            if isinstance(v, int | float) and not isinstance(v, bool):
                rec[f"evaluator_tail_rate_{end}_{motor}"] = float(v)
    if job.evaluator.per_hour is not None:
        rec["evaluator_target_per_hour"] = job.evaluator.per_hour
    return rec


def _float(v, default: float) -> float:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    return float(v) if ok else default


def _evaluated(job: EvaluatorJob, scores: np.ndarray, timeout: float | None):
    """Alarms and statistic (n, channels) of a fitted evaluator on settled scores: a built-in
    here, a plug-in in its own process on a read-only copy of the scores."""
    ev = job.evaluator
    with _Timed(f"evaluator {ev.key_label}"):
        if ev.contestant is None:
            ran = fitted_evaluator(ev.spec, job.state).run(scores)
            return ran.alarms, ran.statistic
        with SharedScores([scores]) as block:
            return sandbox_for(ev.contestant).evaluate(job.state, block, timeout)


def run_evaluation(task: EvaluationTask) -> dict:
    """An evaluation task of whole runs (a long healthy flight is
    :func:`fdi_bench.bench.healthy.evaluate_streamed`'s)."""
    case = _Case(task, _simulated(task.scenario, task.seed, task.salt))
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
            out["runs"] += [r for m in job.modes for r in case.failed(det.display_name, m, exc)]
            continue
        shared = case.of_scores(scores, est)
        out["runs"] += [r for m in job.modes for r in case.scored(det, m, scores, est, us, shared)]
    return out
