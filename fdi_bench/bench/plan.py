"""Planning a suite run: which calibration and evaluation tasks, keyed by content.

The plan is typed: :class:`CalibrationPlan` and :class:`FitPlan` hold the tasks still to
compute (the evaluation's plan is :mod:`fdi_bench.bench.evaluation_plan`). Records
already in the store are not planned again.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from fdi_bench.bench.suite import Suite
from fdi_bench.bench.tasks import (
    QUANTILE_STRIDE,
    CalibrationRunsTask,
    CalibrationTask,
    FitTask,
    ShowingTask,
    threshold_fields,
)
from fdi_bench.evaluate.decision import calibrate
from fdi_bench.hashing import content_key
from fdi_bench.sandbox.entrants import (
    EvaluatorEntrant,
    Reference,
    Unusable,
    identity,
    transient,
    usable,
)
from fdi_bench.scale.fingerprints import record_fingerprint
from fdi_bench.scale.store import RecordStore
from fdi_bench.sim.randomness import salt_digest
from fdi_bench.sim.scenario import Scenario, scenario_from_dict
from fdi_bench.version import __version__

__all__ = [
    "CalibrationPlan",
    "plan_calibration",
    "thresholds_from",
    "FitPlan",
    "plan_fits",
    "joint_calibration_tasks",
    "fits_from",
    "plan_showings",
    "showing_key",
    "calibration_scenario",
    "scenario_key",
]

VERSION = __version__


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
    return sc.content()


def scenario_key(sc: Scenario) -> str:
    """Content hash of a scenario (its id and description left out)."""
    return content_key(scenario_content(sc))


@dataclass
class CalibrationPlan:
    scenarios: dict[str, Scenario]  # calibration scenario key -> scenario
    case_scenario: dict[tuple[str, str], str]  # (case label, mode) -> scenario key
    keys: dict[tuple[str, int, str], str]  # (scenario key, seed, entrant) -> record key
    tasks: list[CalibrationTask] = field(default_factory=list)
    cached: int = 0


def draw_token(salt: int | None) -> str:
    """What the record keys say about the draws: public, or held out with which salt (by
    a digest: the store never holds the salt)."""
    return "public" if salt is None else f"held-out:{salt_digest(salt)}"


def plan_calibration(
    suite: Suite, entrants: list, store: RecordStore, timeout, salt: int | None = None
) -> CalibrationPlan:
    """Fault-free calibration runs per case and mode, shared where their content is."""
    dec, settle = suite.decision, suite.settling
    code = [record_fingerprint("cal"), draw_token(salt)]
    plan = CalibrationPlan({}, {}, {})
    for case in suite.cases:
        for mode in case.calibrations:
            cs = calibration_scenario(case.scenario, mode)
            k = scenario_key(cs)
            plan.scenarios.setdefault(k, cs)
            plan.case_scenario[(case.label, mode)] = k
    for ck, cs in plan.scenarios.items():
        content = scenario_content(cs)
        for seed in suite.calibration_seed_list:
            task = CalibrationTask(cs, seed, [], dec.rule, settle, timeout=timeout, salt=salt)
            for d in filter(usable, entrants):
                key = content_key(
                    "cal", VERSION, code, content, seed, identity(d), dec.rule, settle,
                    QUANTILE_STRIDE,
                )  # fmt: skip
                plan.keys[(ck, seed, d.display_name)] = key
                if served(store, "cal", key):
                    plan.cached += 1
                else:
                    task.entrants.append(d)
                    task.keys.append(key)
            if task.entrants:
                plan.tasks.append(task)
    return plan


def thresholds_from(suite: Suite, entrants: list, plan: CalibrationPlan, store: RecordStore):
    """Thresholds per (entrant, calibration scenario key), the threshold rows, and the
    entrants that failed during calibration (as ``Unusable``)."""
    thresholds: dict[tuple[str, str], tuple[float, ...]] = {}
    rows, broken = [], {}
    for ck, cs in plan.scenarios.items():
        for d in entrants:
            name = d.display_name
            if not usable(d):
                thresholds[(name, ck)] = (float("nan"),) * len(cs.spec.channels)
                continue
            parts = [
                store.get_arrays("cal", plan.keys[(ck, s, name)])
                for s in suite.calibration_seed_list
            ]
            fails = [str(p["failure"]) for p in parts if "failure" in p]
            if fails:
                status, _, reason = fails[0].partition(": ")
                broken.setdefault(name, Unusable(name, status, f"{reason} (in calibration)"))
            motors = cs.spec.motors
            thr = tuple(calibrate([p[m] for p in parts], suite.decision) for m in motors)
            thresholds[(name, ck)] = thr
            rows.append(
                {
                    "detector": name,
                    "calibration_scenario": cs.id,
                    "calibration_key": ck,
                    **threshold_fields(cs.spec, thr),
                    "calibration_runs_diverged": int(sum(bool(p["diverged"]) for p in parts)),
                }
            )
    return thresholds, rows, broken


# -- evaluators: fitted on every calibration seed of a calibration scenario at once ------


@dataclass
class FitPlan:
    rows: list[EvaluatorEntrant]  # the evaluators that add rows
    # (calibration scenario key, entrant, the evaluator's key_label) -> record key
    keys: dict[tuple[str, str, str], str]
    tasks: list[FitTask] = field(default_factory=list)
    cached: int = 0


def plan_fits(
    suite: Suite, entrants: list, evaluators: list[EvaluatorEntrant], cal: CalibrationPlan,
    store: RecordStore, timeout, salt: int | None = None,
) -> FitPlan:  # fmt: skip
    """One task per calibration scenario that fits the evaluators on all its seeds (the
    rows at the suite's false-alarm budget among them: the rule's and each evaluator's)."""
    rows = list(evaluators)
    plan = FitPlan(rows, {})
    if not rows:
        return plan
    code = [record_fingerprint("fit"), draw_token(salt)]
    seeds = suite.calibration_seed_list
    duration = suite.calibration_duration
    for ck, cs in cal.scenarios.items():
        content = scenario_content(cs)
        task = FitTask(cs, seeds, [], rows, suite.settling, timeout=timeout, salt=salt,
                       duration=duration)  # fmt: skip
        for d in entrants:
            mine = [ev for ev in rows if ev.applies_to(d)]
            if not usable(d) or not mine:
                continue
            keys, missing = [], False
            for ev in mine:
                key = content_key(
                    "fit", VERSION, code, content, seeds, identity(d), *ev.identity,
                    suite.settling,
                    *(() if duration is None else (("duration", duration),)),
                )  # fmt: skip
                plan.keys[(ck, d.display_name, ev.key_label)] = key
                keys.append(key)
                missing |= not served(store, "fit", key)
            if missing:
                task.entrants.append(d)
                task.keys.append(keys)
            else:
                plan.cached += len(keys)
        if task.entrants:
            plan.tasks.append(task)
    return plan


def showing_key(scenario: Scenario, duration: float, seed: int) -> tuple:
    """Which healthy flight a showing's digests belong to."""
    return scenario_key(scenario), float(duration), int(seed)


def plan_showings(suite: Suite, entrants: list, timeout, salt: int | None) -> list:
    """The healthy flights to show the contestants among the calibration flights: under
    held-out draws with a long calibration only (a public draw can be told apart by its
    seed anyway, and short calibration runs by their length). One task per flight
    scenario and as many evaluation seeds as a calibration scenario has seeds, so that a
    showing looks like a calibration scenario's task."""
    if salt is None or suite.calibration_duration is None:
        return []
    shown = [d for d in entrants if usable(d) and not isinstance(d, Reference)]
    per = max(1, len(suite.calibration_seed_list))
    seeds = list(suite.evaluation_seeds)
    tasks, seen = [], set()
    for case in suite.cases:
        key = (scenario_key(case.scenario), case.duration)
        if case.duration is None or key in seen or not shown:
            continue
        seen.add(key)
        for i in range(0, len(seeds), per):
            tasks.append(ShowingTask(case.scenario, seeds[i : i + per], float(case.duration),
                                     shown, timeout=timeout, salt=salt))  # fmt: skip
    return tasks


def joint_calibration_tasks(suite: Suite, cal: CalibrationPlan, fit: FitPlan) -> list:
    """The calibration and fit tasks with each fault-free run simulated and scored once: a
    :class:`CalibrationRunsTask` per calibration scenario that has a fit to compute (its
    runs are the calibration runs themselves), the other calibration tasks as they are.

    Only for fits on the calibration scenarios' own runs (no ``calibration_duration``)."""
    fits = {scenario_key(t.scenario): t for t in fit.tasks}
    if any(t.duration is not None for t in fits.values()):
        raise ValueError("a long calibration is simulated by its own fit tasks")
    by_run = {(scenario_key(t.scenario), t.seed): t for t in cal.tasks}
    joint, used = [], set()
    for ck, ft in fits.items():
        runs = []
        for seed in ft.seeds:
            ct = by_run.get((ck, seed))
            if ct is None:  # its statistics are stored: the run is for the fit only
                ct = CalibrationTask(ft.scenario, seed, [], suite.decision.rule, ft.settling,
                                     timeout=ft.timeout, salt=ft.salt)  # fmt: skip
            used.add(id(ct))
            runs.append(ct)
        joint.append(CalibrationRunsTask(runs, ft))
    return joint + [t for t in cal.tasks if id(t) not in used]


def balanced(tasks: list, jobs: int) -> list:
    """The calibration tasks for a pool of ``jobs`` workers: when they do not fill the last
    round (7 tasks on 2 workers: a worker idles a whole task at the end), each of that
    round's :class:`CalibrationRunsTask` is split by entrants into ``jobs // left`` parts,
    which simulate its runs again but score a share of the entrants each. Every record
    keeps its key, and its value (a run's scores depend on its scenario and seed only)."""
    left = len(tasks) % jobs if jobs > 1 else 0
    parts = jobs // left if left else 1
    if parts < 2:
        return list(tasks)
    head, tail = tasks[: len(tasks) - left], tasks[len(tasks) - left :]
    return head + [part for t in tail for part in split_by_entrants(t, parts)]


def split_by_entrants(task, parts: int) -> list:
    """A :class:`CalibrationRunsTask` as up to ``parts`` tasks on the same runs, each with
    every ``parts``-th of its entrants (in their order, so that costly and cheap ones mix),
    with their keys; other tasks, and one with fewer entrants than parts, as they are."""
    if not isinstance(task, CalibrationRunsTask):
        return [task]
    names = list(dict.fromkeys(
        d.display_name for d in [*task.fit.entrants, *(e for c in task.calibrations
                                                       for e in c.entrants)]
    ))  # fmt: skip
    parts = min(parts, len(names))
    if parts < 2:
        return [task]

    def share(entrants, keys, part):
        kept = [(d, k) for d, k in zip(entrants, keys, strict=True)
                if names.index(d.display_name) % parts == part]  # fmt: skip
        return [d for d, _ in kept], [k for _, k in kept]

    out = []
    for part in range(parts):
        calibrations = []
        for c in task.calibrations:
            ents, keys = share(c.entrants, c.keys, part)
            calibrations.append(replace(c, entrants=ents, keys=keys))
        ents, keys = share(task.fit.entrants, task.fit.keys, part)
        out.append(CalibrationRunsTask(calibrations, replace(task.fit, entrants=ents, keys=keys)))
    return out


def fits_from(plan: FitPlan, store: RecordStore) -> dict[tuple[str, str, str], dict | None]:
    """Fitted states per (calibration scenario key, entrant, label) (None: not fitted)."""
    return {k: (store.get_arrays("fit", key) if store.has("fit", key) else None)
            for k, key in plan.keys.items()}  # fmt: skip


def served(store: RecordStore, kind: str, key: str) -> bool:
    """Whether a stored calibration or fit record may stand for this run's: it is there
    and did not end in a failure that may not be the contestant's own (:data:`TRANSIENT`:
    tried again)."""
    rec = store.load(kind, key)
    return rec is not None and not ("failure" in rec and transient(rec["failure"]))
