"""Planning a suite run's evaluation: one task per case and seed with the records it still
has to compute, keyed by content, and for assembling one :class:`RowRef` per record and
one :class:`CaseRef` per case (:class:`EvaluationPlan`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from fdi_bench.bench.plan import (
    VERSION,
    CalibrationPlan,
    FitPlan,
    draw_token,
    scenario_content,
    showing_key,
)
from fdi_bench.bench.suite import Suite
from fdi_bench.bench.tasks import CaseInfo, EvaluationTask, EvaluatorJob, ModeJob, ScoreJob
from fdi_bench.hashing import content_key
from fdi_bench.sandbox.entrants import identity, usable
from fdi_bench.scale.fingerprints import record_fingerprint
from fdi_bench.scale.store import RecordStore

__all__ = ["EvaluationPlan", "RowRef", "CaseRef", "plan_evaluation"]


@dataclass(frozen=True)
class RowRef:
    """One record of the results, with the case fields stamped on when assembling."""

    key: str
    cl_key: str
    series: str | None  # entrant whose series to keep (seed 0, first mode), or None
    stamp: dict


@dataclass(frozen=True)
class CaseRef:
    """A case's own signals (seed 0)."""

    key: str
    label: str


@dataclass
class EvaluationPlan:
    rows: list[RowRef] = field(default_factory=list)
    cases: list[CaseRef] = field(default_factory=list)
    tasks: list[EvaluationTask] = field(default_factory=list)
    # (cl key, the case keys whose signals the task's trace gives)
    task_keys: list[tuple[str, tuple[str, ...]]] = field(default_factory=list)
    loaded: dict[str, dict] = field(default_factory=dict)  # records read while planning
    cached: int = 0
    shared: int = 0  # rows whose record an earlier case of the same content has
    cached_units: list[str] = field(default_factory=list)


def _stored_ok(store: RecordStore, key: str, with_series: bool) -> dict | None:
    """A stored evaluation record that succeeded (with its series, if it keeps one), or
    None; failures are always tried again."""
    rec = store.load("eval", key)
    if rec is None or rec["run"]["status"] != "ok":
        return None
    if with_series and not store.has("series", key):
        return None
    return rec


def _stamp(case, seed: int) -> dict:
    # Records are keyed by content, so two cases with the same content share them; which
    # case a row belongs to is stamped on when the results are assembled.
    stamp = {
        "case": case.label,
        "scenario": case.scenario.id,
        "group": case.group,
        "sweep": case.sweep,
        "seed": seed,
    }
    stamp.update({f"sweep:{k}": v for k, v in case.sweep_values})
    return stamp


def plan_evaluation(
    suite: Suite,
    entrants: list,
    thresholds,
    cal: CalibrationPlan,
    store: RecordStore,
    timeout,
    salt: int | None = None,
    fits: tuple[FitPlan, dict] | None = None,
    shown: dict | None = None,
) -> EvaluationPlan:
    """One task per case x seed with the records it still has to compute.

    Records are keyed by content, so two cases of the same content (a sweep's point that
    is another case, say) have the same keys: the first case's task computes them once,
    and the other case's rows share them (``shared``), as they would share them from the
    store in a later run. Its own signals come from that task's trace too. ``shown``
    (:func:`showing_key` -> per contestant, its digest) what the contestants scored on
    the healthy flights they were shown among the calibration flights."""
    planner = _EvaluationPlanner(suite, entrants, thresholds, cal, store, timeout, salt, fits,
                                 shown)  # fmt: skip
    for case in suite.cases:
        planner.add_case(case)
    return planner.plan


class _EvaluationPlanner:
    """:func:`plan_evaluation`, case by case: the rows, the records to compute and those
    the store or an earlier case of this plan holds already."""

    def __init__(self, suite, entrants, thresholds, cal, store, timeout, salt, fits, shown):
        self.suite, self.entrants, self.thresholds, self.cal = suite, entrants, thresholds, cal
        self.store, self.timeout, self.salt, self.fits = store, timeout, salt, fits
        self.shown = shown or {}
        self.settings = [suite.decision.__dict__, suite.settling, suite.transition,
                         suite.calibration_seed_list, suite.clearing_allowance]  # fmt: skip
        self.code = {
            k: [record_fingerprint(k), draw_token(salt)] for k in ("eval", "cl", "series")
        }
        self.plan = EvaluationPlan()
        self.first_seed = suite.evaluation_seeds[0]
        self.seen: set[str] = set()  # the record keys of this plan so far
        self.unit_of: dict[str, tuple[int | None, str]] = {}  # cl key -> (its task, first case)

    def _to_compute(self, key: str, with_series: bool) -> bool:
        """Whether this plan computes the record ``key``: not if an earlier row of the plan
        does (shared) or the store holds it (loaded)."""
        plan = self.plan
        if key in self.seen:
            plan.shared += 1
            compute = False
        elif (rec := _stored_ok(self.store, key, with_series)) is not None:
            plan.loaded[key] = rec
            plan.cached += 1
            compute = False
        else:
            compute = True
        self.seen.add(key)
        return compute

    def add_case(self, case) -> None:
        """The rows and tasks of one case, every evaluation seed."""
        content = scenario_content(case.scenario)
        streamed = case.duration is not None  # a long healthy flight, in pieces
        if streamed:  # its records are not those of a whole run of the same length
            content.update(duration=case.duration, streamed=True)
        case_key = content_key("case", VERSION, self.code["series"], case.label, content)
        for seed in self.suite.evaluation_seeds:
            cl_key = content_key("cl", VERSION, self.code["cl"], content, seed,
                                 self.suite.settling)  # fmt: skip
            want_series = seed == self.first_seed and not streamed
            stamp = _stamp(case, seed)
            jobs = []
            for d in self.entrants:
                modes = self._modes(d, case, content, seed, cl_key, stamp, want_series)
                if modes:
                    jobs.append(ScoreJob(d, tuple(modes)))
            self._add_unit(case, seed, jobs, cl_key, case_key, want_series, streamed)
            if seed == self.first_seed and not streamed:  # a streamed flight has no figures
                self.plan.cases.append(CaseRef(case_key, case.label))

    def _modes(self, d, case, content, seed, cl_key, stamp, want_series) -> list:
        """Entrant ``d``'s rows on one case and seed, per calibration mode: the suite's
        rule at the mode's thresholds, then each evaluator's row; the jobs still to run."""
        modes = []
        for mode in case.calibrations:
            cal_key = self.cal.case_scenario[(case.label, mode)]
            thr = self.thresholds[(d.display_name, cal_key)]
            key = content_key(
                "eval", VERSION, self.code["eval"], content, seed, identity(d), mode,
                [repr(x) for x in thr], self.settings, want_series,
            )  # fmt: skip
            keep = want_series and mode == case.calibrations[0]
            self.plan.rows.append(RowRef(key, cl_key, d.display_name if keep else None, stamp))
            own = key if self._to_compute(key, keep and usable(d)) else None
            extra = []
            for ev, state_key, state in self._evaluator_rows(cal_key, d):
                ev_key = content_key(
                    "eval", VERSION, self.code["eval"], record_fingerprint("fit"), content,
                    seed, identity(d), mode, *ev.identity[:1], state_key, self.settings,
                    *ev.identity[2:],
                )  # fmt: skip
                self.plan.rows.append(RowRef(ev_key, cl_key, None, stamp))
                if self._to_compute(ev_key, False):
                    extra.append(EvaluatorJob(ev, state, ev_key))
            if own is not None or extra:
                modes.append(ModeJob(mode, thr, own, tuple(extra)))
        return modes

    def _evaluator_rows(self, cal_key: str, d) -> list:
        """``(evaluator, fit key, fitted state)`` of each evaluator row of entrant ``d``
        (references get the rule's row at the budget only: they bound the rule's rows)."""
        if self.fits is None:
            return []
        plan, states = self.fits
        out = []
        for ev in plan.rows:
            if ev.applies_to(d):
                k = (cal_key, d.display_name, ev.key_label)
                out.append((ev, plan.keys.get(k, "unfitted"), states.get(k)))
        return out

    def _add_unit(self, case, seed, jobs, cl_key, case_key, want_series, streamed) -> None:
        """The task of one case and seed, if it has anything to compute (its score jobs,
        its closed-loop record, its case's signals), else a unit that needs none."""
        plan, store, suite = self.plan, self.store, self.suite
        task, first = self.unit_of.get(cl_key, (None, ""))
        want_cl = not first and not store.has("cl", cl_key)
        want_case_series = want_series and not store.has("series", case_key)
        if want_case_series and task is not None:  # that task's trace has these signals
            cl, case_keys = plan.task_keys[task]
            plan.task_keys[task] = (cl, (*case_keys, case_key))
            want_case_series = False
        if jobs or want_cl or want_case_series:
            info = CaseInfo(case.label, case.group, case.sweep, tuple(case.sweep_values))
            key = showing_key(case.scenario, case.duration, seed) if streamed else None
            plan.tasks.append(
                EvaluationTask(
                    info, case.scenario, seed, jobs, suite.settling, suite.transition,
                    suite.decision, suite.id, want_closed_loop=want_cl,
                    want_series=want_series, timeout=self.timeout, salt=self.salt,
                    clearing_allowance=suite.clearing_allowance, duration=case.duration,
                    shown=self.shown.get(key) if streamed else None,
                )
            )  # fmt: skip
            plan.task_keys.append((cl_key, (case_key,) if want_case_series else ()))
            task = len(plan.tasks) - 1 if task is None else task
        else:
            why = f"the run of {first}" if first else "cached"
            plan.cached_units.append(f"{case.label} seed {seed} ({why})")
        self.unit_of.setdefault(cl_key, (task, case.label))
