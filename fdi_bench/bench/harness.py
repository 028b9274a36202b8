"""Running a suite: simulate each case and seed once, score every detector on that trace.

The harness is the only place that joins detector output with the truth. A run has three
steps: *plan* (:mod:`fdi_bench.bench.plan`: typed tasks for what the record store does
not hold yet), *execute* (:mod:`fdi_bench.scale.executors`: in-process, a process pool or
Dask, the same tasks) and *assemble* (:mod:`fdi_bench.bench.assemble`: records in plan
order become :class:`~fdi_bench.score.results.Results`).

Thresholds are calibrated per detector on fault-free versions of each scenario, with
seeds disjoint from the evaluation seeds: *recalibrated* on the scenario's own fault-free
run, or *nominal*, on a fault-free run where the plant equals the design model (what a
designer who trusts the model would calibrate on).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fdi_bench.bench.assemble import assemble, store_result
from fdi_bench.bench.held_out import check_salt, new_salt
from fdi_bench.bench.plan import (
    VERSION,
    balanced,
    calibration_scenario,
    fits_from,
    joint_calibration_tasks,
    plan_calibration,
    plan_evaluation,
    plan_fits,
    plan_showings,
    scenario_key,
    showing_key,
    thresholds_from,
)
from fdi_bench.bench.suite import Suite
from fdi_bench.bench.tasks import FIT_PIECE, CalibrationRunsTask, ShowingTask
from fdi_bench.bench.worker import run_task
from fdi_bench.detect.registry import (
    DetectorSpecError,
    Entry,
    PluginLoadError,
    builtin_modules,
    dropin_modules,
    find_entry,
    merge_entries,
    parse_spec,
    spec_with,
)
from fdi_bench.resources import package_folder
from fdi_bench.sandbox import containment
from fdi_bench.sandbox.client import (
    Sandbox,
    close_all,
    compile_seconds,
    contestants_cpu,
    sandbox_for,
    sandbox_reports,
)
from fdi_bench.sandbox.entrants import (
    NOT_APPLICABLE,
    REFERENCE_NAMES,
    REFERENCES,
    Contestant,
    DetectorFailure,
    EvaluatorEntrant,
    Unusable,
    not_applicable,
)
from fdi_bench.sandbox.names import name_problem, unique_names
from fdi_bench.sandbox.transport import SharedRecord
from fdi_bench.scale.executors import Executor
from fdi_bench.scale.store import RecordStore
from fdi_bench.score.results import Results
from fdi_bench.sim.randomness import SALT_BITS, generator, parse_salt

__all__ = [
    "Results",
    "run_suite",
    "default_timeout",
    "calibration_scenario",
    "scenario_key",
    "own_cpu",
]


def own_cpu() -> float:
    """CPU seconds of this process, its reaped children and its live contestants."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system + contestants_cpu()


class _Progress:
    """Progress on stderr: a bar with its ETA on a terminal, else (``enabled`` None) a
    line every :data:`PROGRESS_EVERY` seconds, so that a run piped to a file or a CI log
    says what it is doing; ``enabled`` False: nothing."""

    def __init__(self, total: int, enabled: bool | None):
        self.total, self.done = total, 0
        self.mode = "off" if enabled is False else "bar" if enabled else "lines"
        self.start = self.last = time.perf_counter()

    def step(self, what: str) -> None:
        self.done += 1
        if self.mode == "off" or self.total == 0:
            return
        now = time.perf_counter()
        el = now - self.start
        eta = el / self.done * (self.total - self.done)
        if self.mode == "lines":
            if now - self.last >= PROGRESS_EVERY:
                self.last = now
                last = "".join(c if c.isprintable() else "?" for c in what)[:60]
                sys.stderr.write(f"fdi-bench: {self.done}/{self.total} units done, "
                                 f"{el:.0f} s elapsed, about {eta:.0f} s left "
                                 f"(last: {last})\n")  # fmt: skip
                sys.stderr.flush()
            return
        width = 28
        fill = int(width * self.done / self.total)
        bar = "#" * fill + "-" * (width - fill)
        sys.stderr.write(f"\r[{bar}] {self.done}/{self.total} {what[:38]:38s} ETA {eta:5.0f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.mode == "bar" and self.total:
            sys.stderr.write("\n")
            sys.stderr.flush()


PROGRESS_EVERY = 10.0  # seconds between progress lines where stderr is no terminal


# Built-in modules listed in this process, by (module, file size and mtime): a second run
# in the same process (a notebook, a study, the tests) need not import them again.
_LISTED: dict[tuple, list[Entry]] = {}


def _file_key(module: str) -> tuple:
    path = package_folder("detectors") / f"{module.rsplit('.', 1)[-1]}.py"
    try:
        st = path.stat()
    except OSError:
        return (module, None)
    return (module, st.st_size, st.st_mtime_ns)


def _list_module(
    module: str | None, limit: float | None, kind: str = "detector", box: Sandbox | None = None
) -> list[Entry]:
    """The entries of one module (None: the entry points), listed in a process of its own
    (``box``: one already asked with :meth:`Sandbox.begin_entries`)."""
    box = box or Sandbox(kind=kind)
    stem = (module or "entry points").rsplit(".", 1)[-1]
    try:
        out = []
        for e in box.entries(module, limit):
            name, origin = str(e.get("name", "?")), str(e.get("origin", ""))
            target, error = str(e.get("target", "")), str(e.get("error", ""))
            if problem := name_problem(name):  # the listing process said so: its word
                name, error = stem, f"its name {problem}"
            out.append(Entry(name, origin, target, error=error))
        return out
    except DetectorFailure as exc:
        return [Entry(stem, f"builtin:{stem}", module or "", error=exc.reason)]
    finally:
        box.close()


def _registry(limit: float | None) -> list[Entry]:
    """The registry, each built-in module imported in a process of its own (so that none
    can patch another), the entry points in one more. A built-in module that listed
    cleanly is remembered until its file changes; the entry points are listed each time."""
    builtins = builtin_modules()
    needed = [m for m in builtins if _LISTED.get(_file_key(m)) is None]
    needed += [*dropin_modules(), None]  # drop-ins are listed afresh every run (edited)
    boxes = {}
    for module in needed:  # every listing process imports at once
        boxes[module] = Sandbox(kind="detector")
        boxes[module].begin_entries(module)
    found = []
    for module in builtins:
        key = _file_key(module)
        entries = _LISTED.get(key)
        if entries is None:
            entries = _list_module(module, limit, box=boxes.pop(module))
            if not any(e.error for e in entries):
                _LISTED[key] = entries
        found += entries
    for module, box in boxes.items():
        found += _list_module(module, limit, box=box)
    return merge_entries(found)


def _contestant(spec: str, target: str, params: dict, limit: float | None):
    """Load ``target`` in its own process: a Contestant, or Unusable saying why not."""
    c = Contestant(spec, target, tuple(sorted(params.items())))
    box = sandbox_for(c)
    try:
        box.load(limit)
    except DetectorFailure as exc:
        if box.description is None:
            return Unusable(spec, "failed-to-load", exc.reason)
        # It loaded but failed its warm-up run: the box remembers, its rows will say so.
    d = box.description
    name = d.get("display_name")
    if problem := name_problem(name):
        return Unusable(spec, "failed-to-load", f"its display_name {problem}")
    plants = d.get("plants")
    if plants is not None and not (
        isinstance(plants, list) and all(isinstance(p, str) for p in plants)
    ):
        return Unusable(spec, "failed-to-load", "its plants are not a list of plant kinds")
    return Contestant(
        spec, target, c.params, name, str(d.get("params_repr", "")), str(d.get("code", "")),
        plants=None if plants is None else tuple(plants),
    )  # fmt: skip


def _resolve(suite: Suite, detectors: list[str] | None, limit: float | None,
             begin: Callable[[list[Contestant]], None] | None = None) -> list:  # fmt: skip
    """Contestants, each loaded in its own process; a spec that fails to load becomes an
    ``Unusable`` row. An unknown name or parameter, or a detector listed twice, is the
    user's mistake: it raises. A name that contestants report twice is not: it is made
    unique (:func:`_named`). ``begin`` is given the package's own detectors among them
    before they load here (:meth:`~fdi_bench.scale.executors.Executor.start`)."""
    specs = detectors or suite.detectors
    registry = None
    todo: list = []  # (spec, target, params), or an Unusable
    if specs:
        for spec in specs:
            name, params = parse_spec(spec)
            target = name
            if ":" not in name:
                registry = registry if registry is not None else _registry(limit)
                try:
                    target = find_entry(name, registry).target
                except PluginLoadError as exc:
                    todo.append(Unusable(spec, "failed-to-load", str(exc)))
                    continue
            todo.append((spec, target, params))
        _twice(todo)
    else:
        for e in _registry(limit):
            if e.ok:
                todo.append((e.name, e.target, {}))
            elif e.status == "failed":
                todo.append(Unusable(e.name, "failed-to-load", e.error))
    specs_found = [i for i in todo if not isinstance(i, Unusable)]
    loading = [Contestant(s, target, tuple(sorted(p.items()))) for s, target, p in specs_found]
    if begin is not None:
        own = set(builtin_modules())
        begin([c for c in loading if c.target.partition(":")[0] in own])
    from fdi_bench.detect.checks import check_trace

    dets = []
    with SharedRecord.of_trace(check_trace(False)) as record:
        # Every contestant process loads and warms up at once; then the answers are read.
        for c in loading:
            sandbox_for(c).begin_load(record)
        for item in todo:
            dets.append(item if isinstance(item, Unusable) else _contestant(*item, limit))
    return _named(dets)


def _twice(todo: list) -> None:
    """Raise on a detector the user listed twice: two specs that load the same class with
    the same parameters (what a contestant reports plays no part)."""
    seen: set[str] = set()
    for item in todo:
        if isinstance(item, Unusable):
            spec, key = item.name, item.name
        else:
            spec, target, params = item
            key = Contestant(spec, target, tuple(sorted(params.items()))).key
        if key in seen:
            raise DetectorSpecError(f"detector {spec!r} is listed twice")
        seen.add(key)


def _claim(d) -> int:
    """How good a detector's claim to its reported name is (lower is better): a registry
    entry's own name (or that name with parameters) first, then a spec that failed to
    load (the user's text), then any other name a contestant reported."""
    if isinstance(d, Unusable):
        return 1
    name = parse_spec(d.spec)[0]
    own = ":" not in name and d.display_name.split("[", 1)[0] == name
    return 0 if own else 2


def _named(dets: list) -> list:
    """``dets`` with distinct names, none a reference's: a name reported twice is kept by
    the better claim (:func:`_claim`), the others get ``name~k``."""
    claims = [_claim(d) for d in dets]
    names = unique_names([d.display_name for d in dets], claims, REFERENCE_NAMES)
    return [
        d
        if d.display_name == n
        else dataclasses.replace(d, **{"name" if isinstance(d, Unusable) else "display_name": n})
        for d, n in zip(dets, names, strict=True)
    ]


def _resolve_evaluators(suite: Suite, limit: float | None, checks: bool) -> list:
    """The suite's evaluators that add rows (all but a bare ``threshold``, the suite's
    [decision] whose rows exist anyway). Built-ins are instantiated here; a plug-in (a
    drop-in, ``module:Class`` or an installed entry point) is loaded, warmed up and
    checked in its own process, and one that fails there becomes an entrant whose rows
    say why."""
    from fdi_bench.detect.registry import builtin_entries
    from fdi_bench.evaluate.registry import EVALUATORS, builtin_names

    builtin = builtin_names()
    points = None
    out = []
    for spec in suite.evaluators:
        if spec.strip() == "threshold":
            continue
        name, params = parse_spec(spec)
        if name in builtin:
            out.append(_builtin_evaluator(spec))
            continue
        target = name
        if ":" not in name:
            if points is None:
                found = [
                    e
                    for module in dropin_modules(EVALUATORS)
                    for e in _list_module(module, limit, "evaluator")
                ]
                points = merge_entries([*found, *_list_module(None, limit, "evaluator")])
            try:  # with the built-ins: an unknown name is told the closest of them all
                known = [*points, *builtin_entries(EVALUATORS)]
                target = find_entry(name, known, "evaluator").target
            except PluginLoadError as exc:
                failure = ("failed-to-load", str(exc))
                out.append(EvaluatorEntrant(spec, spec, "", failure=failure))
                continue
        out.append(_evaluator_contestant(spec, target, params, limit, checks))
    # A label reported twice is kept by a built-in (named here, not by a contestant),
    # then by a spec that failed to load; a plug-in's copy is made unique.
    claims = [0 if e.contestant is None and e.failure is None else
              1 if e.contestant is None else 2 for e in out]  # fmt: skip
    labels = unique_names([e.label for e in out], claims)
    return [e if e.label == x else dataclasses.replace(e, label=x)
            for e, x in zip(out, labels, strict=True)]  # fmt: skip


def _builtin_evaluator(spec: str, **kw) -> EvaluatorEntrant:
    """A built-in evaluator as an entrant (its row label is its display name)."""
    from fdi_bench.evaluate.registry import get_evaluator
    from fdi_bench.sandbox.server import source_hash

    ev = get_evaluator(spec)
    code, per_hour = source_hash(type(ev)), _number(ev, "per_hour")
    level_free = bool(getattr(ev, "level_free", True))
    return EvaluatorEntrant(spec, kw.pop("label", ev.display_name), code, None, ev.clear,
                            per_hour, level_free=level_free, **kw)  # fmt: skip


def _budget_rows(suite: Suite, evaluators: list[EvaluatorEntrant], limit: float | None,
                 checks: bool) -> list[EvaluatorEntrant]:  # fmt: skip
    """The rows set to the suite's false-alarm budget: the [decision] rule as ``far``
    (its confirm and hold, the level for half the budget per motor), and each evaluator
    with its ``per_hour`` target set to that half (a given level ``h`` dropped). An
    evaluator with no ``per_hour`` target has nothing to set: its budget rows say so."""
    share = suite.false_alarm_budget / 2.0
    dec = suite.decision
    rule = spec_with("far", per_hour=share, confirm=dec.confirm, hold=dec.hold)
    out = [_builtin_evaluator(rule, label="", level="budget", rule=True)]
    for e in evaluators:
        if e.failure is not None:
            out.append(dataclasses.replace(e, level="budget"))
            continue
        if e.per_hour is None:
            why = (
                NOT_APPLICABLE,
                "it has no per_hour target to set to the suite's "
                "false-alarm budget; its rows at its own level are in the secondary view",
            )
            out.append(dataclasses.replace(e, level="budget", failure=why))
            continue
        if e.contestant is None:
            from fdi_bench.evaluate.registry import get_evaluator

            given = "h" in get_evaluator(e.spec).get_params()
            spec = spec_with(e.spec, per_hour=share, **({"h": None} if given else {}))
            out.append(_builtin_evaluator(spec, label=e.label, level="budget"))
            continue
        c = e.contestant
        params = {**dict(c.params), "per_hour": share}
        spec = spec_with(e.spec, per_hour=share)
        got = _evaluator_contestant(spec, c.target, params, limit, checks)
        out.append(dataclasses.replace(got, label=e.label, level="budget"))
    return out


def _number(obj, name: str) -> float | None:
    v = getattr(obj, name, None)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def _evaluator_contestant(spec, target, params, limit, checks) -> EvaluatorEntrant:
    c = Contestant(spec, target, tuple(sorted(params.items())), kind="evaluator")
    box = sandbox_for(c)
    try:
        d = box.load(limit)
    except DetectorFailure as exc:
        if box.description is None:
            return EvaluatorEntrant(spec, spec, "", failure=("failed-to-load", exc.reason))
        d = box.description  # it loaded, then failed its warm-up: its rows will say so
        failure = (exc.status, exc.reason)
    else:
        failure = None
    name = d.get("display_name")
    if problem := name_problem(name):
        why = f"its display_name {problem}"
        return EvaluatorEntrant(spec, spec, "", failure=("failed-to-load", why))
    c = Contestant(spec, target, c.params, name, str(d.get("params_repr", "")),
                   str(d.get("code", "")), kind="evaluator")  # fmt: skip
    clear, per_hour = d.get("clear"), d.get("per_hour")
    ok = all(v is None or (isinstance(v, float) and math.isfinite(v)) for v in (clear, per_hour))
    entrant = EvaluatorEntrant(spec, name, c.code, c, clear if ok else None,
                               per_hour if ok else None,
                               level_free=d.get("level_free") is not False)  # fmt: skip
    if not ok:
        why = ("wrong-type", "clear or per_hour is not a number")
        return dataclasses.replace(entrant, failure=why)
    if failure is not None:
        return dataclasses.replace(entrant, failure=failure)
    if checks:
        try:
            failed = box.checks(limit * 20 if limit else None)
        except DetectorFailure as exc:
            return dataclasses.replace(entrant, failure=(exc.status, exc.reason))
        if failed:
            why = "; ".join(f"{n}: {m}" for n, m in failed)
            return dataclasses.replace(entrant, failure=("non-conformant", why))
    return entrant


def _conformance(dets: list, timeout: float | None) -> list:
    """Try each detector on a short record, then run the conformance checks.

    A detector that raises, exits, crashes, returns the wrong shape or NaN, or runs past
    the limit there is marked with that status; one that runs but fails a check (e.g. is
    not causal) is marked ``non-conformant``. Either way it is not scored, and its rows
    say why.
    """
    from fdi_bench.detect.checks import check_trace

    out: list = []
    asked = []
    with SharedRecord.of_trace(check_trace(False)) as record:
        for d in dets:
            if not isinstance(d, Contestant):
                out.append(d)
                continue
            box = sandbox_for(d)
            try:
                box.run(record, timeout)
            except DetectorFailure as exc:
                where = (
                    ""
                    if exc.reason.endswith("(on the check record)")
                    else " (on the check record)"
                )
                out.append(Unusable(d.display_name, exc.status, f"{exc.reason}{where}"))
                continue
            box.begin_checks()  # it checks itself while the next one runs
            asked.append((len(out), d, box))
            out.append(d)
    for i, d, box in asked:
        try:  # the checks run the detector ~10 times
            failed = box.checks(timeout * 20 if timeout else None)
        except DetectorFailure as exc:
            reason = (
                f"the conformance checks ran past {20 * timeout:g} s"
                if exc.status == "timeout"
                else exc.reason
            )
            out[i] = Unusable(d.display_name, exc.status, reason)
            continue
        if failed:
            out[i] = Unusable(
                d.display_name,
                "non-conformant",
                "; ".join(f"{name}: {msg}" for name, msg in failed),
            )
    return out


def run_suite(
    suite: Suite,
    *,
    detectors: list[str] | None = None,
    jobs: int = 1,
    dask: str | None = None,
    out: str | None = None,
    cache: bool = True,
    cache_dir: str | Path | None = None,
    progress: bool | None = None,
    timeout: float | str | None = "real-time",
    checks: bool = True,
    held_out: bool | str = False,
    log: Callable[[str], None] | None = None,
    sandbox: str = "best",
    limits: containment.Limits | None = None,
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
        Results folder; its ``cache/`` holds the records unless ``cache_dir`` is given.
        Default: a temporary folder.
    cache : bool
        False recomputes everything in a store of the run's own, removed after it: the
        shared store is neither read nor written.
    cache_dir : str or Path, optional
        The record store: what is there already is not computed again. Pass
        ``fdi_bench.resources.records_dir()`` to share the store ``fdi-bench run`` uses.
    progress : bool, optional
        Progress on stderr: True a bar, False nothing; default a bar on a terminal, else
        a line every :data:`PROGRESS_EVERY` seconds (units done and total, elapsed).
    timeout : float, "real-time" or None
        Seconds one detector may take on one record (or one streamed piece of one); past
        it the run is marked ``timeout``. ``"real-time"`` (the default,
        :func:`default_timeout`): the longest record's flight time, at least
        :data:`MIN_TIMEOUT`. None: no limit.
    checks : bool
        Run the conformance checks first; a detector that fails one is not scored and its
        rows say why.
    held_out : bool or str
        Draw the scenarios' ranges (fault times and sizes, initial angles) from a secret
        salt instead of from the seeds alone, and the noise keyed by it: True for a random
        salt, or a salt of at least 128 bits as hexadecimal digits (to reproduce a
        held-out run). The salt is recorded in ``meta`` once the run has ended; contestants
        never see it.
    sandbox : {"best", "strict", "seccomp", "process"}
        How the contestant processes are contained (:mod:`fdi_bench.sandbox.containment`):
        the best level the machine gives; that, or refuse the run (``strict``); or a
        lower level by choice. The level reached is ``meta["sandbox"]``.
    limits : Limits, optional
        What each contestant process may use (default :class:`containment.Limits`).

    Each detector runs in a process of its own that sees measurements only
    (:mod:`fdi_bench.sandbox`). One that fails to load, fails a check, raises, exits,
    crashes, returns the wrong shape or NaN/inf, or runs past the limit gets rows with that
    ``status`` and ``reason``; the other detectors' records do not change. One whose
    ``plants`` leave out the suite's plant (``Suite.plant``, ``meta["plant"]``) is not run:
    its rows are ``not-applicable``, and it is not ranked.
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
                cache_dir=cache_dir,
                progress=progress,
                timeout=timeout,
                checks=checks,
                held_out=held_out,
                log=log,
                sandbox=sandbox,
                limits=limits,
            )
    salt_hex = _salt(held_out)
    salt = None if salt_hex is None else parse_salt(salt_hex)
    if timeout == "real-time":
        timeout = default_timeout(suite)
    elif timeout is not None and not (isinstance(timeout, int | float) and timeout > 0):
        raise ValueError(f"timeout must be seconds > 0, 'real-time' or None, got {timeout!r}")
    containment.harden_harness()  # no contestant reads or writes this process's memory
    containment.configure(containment.wanted_level(sandbox), limits or containment.Limits())
    # Without the cache, a store of this run's own, removed after it: it neither reads
    # nor writes the shared one (a run that computes everything anew protects no other).
    private = None if cache else tempfile.TemporaryDirectory(prefix="fdi-bench-records-")
    try:
        # A cluster is reached (or refused) before any work.
        with Executor(run_task, jobs, dask) as ex:
            t0, c0 = time.perf_counter(), own_cpu()
            folder = Path(out) / "cache" if cache_dir is None else Path(cache_dir)
            store = RecordStore(folder if private is None else private.name)
            # With no evaluation record to read, every worker will run every detector: the
            # workers may start them while they are checked here. Otherwise a rerun may
            # need none of them (all cached, or only an edited plug-in's records).
            begin = None if store.holds_any("eval") else ex.start
            dets = _resolve(suite, detectors, timeout, begin=begin)
            # A detector that declares the plants it supports, without the suite's: its
            # rows say so (not-applicable), it is neither checked nor run nor ranked.
            dets = [not_applicable(d, suite.plant) for d in dets]
            reached = containment.worst(sandbox_reports("sandbox"))
            files = containment.worst_files(sandbox_reports("files"))
            if sandbox == "strict" and (reached, files) != ("namespaces", "landlock"):
                raise containment.SandboxError(
                    "--sandbox strict: this machine contains contestants only as "
                    f"'{containment.level_name(reached, files)}' (user namespaces or "
                    "Landlock refused?); run without strict to accept that level"
                )
            if checks:
                dets = _conformance(dets, timeout)
            evaluators = _resolve_evaluators(suite, timeout, checks)
            evaluators += _budget_rows(suite, evaluators, timeout, checks)
            loading, loading_cpu = time.perf_counter() - t0, own_cpu() - c0
            if compiled := compile_seconds():  # said when it began (sandbox)
                print(f"fdi-bench: the contestants' kernels compiled in {compiled:.0f} s "
                      "(cached now)", file=sys.stderr, flush=True)  # fmt: skip
            results = _run(
                ex,
                suite,
                dets,
                evaluators,
                store,
                jobs=jobs,
                dask=dask,
                timeout=timeout,
                progress=progress,
                salt=salt,
                log=log,
            )
            m = results.meta
            m["held_out_salt"] = salt_hex  # never in the tasks' records: the run has ended
            m["sandbox"] = containment.worst(sandbox_reports("sandbox") | {reached})
            m["sandbox_files"] = containment.worst_files(sandbox_reports("files") | {files})
            m["sandbox_description"] = containment.level_name(m["sandbox"], m["sandbox_files"])
            m["limits"] = dict((limits or containment.Limits()).__dict__)
            m["timeout_s"] = timeout  # per record or streamed piece; None: no limit
            m["phases_s"] = {"load and check": loading, **m["phases_s"]}
            m["phases_cpu_s"] = {"load and check": loading_cpu, **m["phases_cpu_s"]}
            return results
    finally:
        close_all()  # no contestant process (or thread it started) outlives the run
        if private is not None:
            private.cleanup()


def _meta(suite: Suite, dets: list) -> dict:
    dec = suite.decision
    return {
        "suite": suite.id,
        "suite_version": suite.version,
        "plant": suite.plant,
        "notes": dict(suite.notes),
        "description": suite.description,
        "source": suite.source,
        "version": VERSION,
        "seeds": suite.evaluation_seeds,
        "calibration_seeds": suite.calibration_seed_list,
        "calibration_duration": suite.calibration_duration,
        "settling": suite.settling,
        "transition": suite.transition,
        "false_alarm_budget": suite.false_alarm_budget,
        "clearing_allowance": suite.clearing_allowance,
        "decision": dec.__dict__ | {"description": dec.describe()},
        "detectors": [d.display_name for d in dets],
        "evaluators": list(suite.evaluators),
        "references": [r.name for r in REFERENCES],
        "versions": _versions(),
    }


def _versions() -> dict[str, str]:
    """The versions that produced the records: Python and the libraries that compute."""
    import importlib.metadata
    import platform

    out = {"python": platform.python_version()}
    for dist in ("numpy", "scipy", "control", "numba", "pandas", "matplotlib"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


MIN_TIMEOUT = 60.0  # s: the default limit of a record of any length


def default_timeout(suite: Suite) -> float:
    """The default limit on one record: as long as the longest record lasts in flight
    time (a monitor that cannot keep up with the rig in real time is too slow for it),
    and at least :data:`MIN_TIMEOUT` seconds. A streamed flight counts by its pieces."""
    longest = max([c.scenario.duration for c in suite.cases] + [FIT_PIECE], default=0.0)
    return max(MIN_TIMEOUT, float(longest))


def _salt(held_out: bool | str) -> str | None:
    """The run's salt as hexadecimal digits: none, a new random one, or the one given."""
    if held_out is False or held_out is None:
        return None
    if held_out is True:
        return new_salt()
    if isinstance(held_out, str):
        return check_salt(held_out, "held_out")
    raise ValueError(
        f"held_out must be True, False or a salt of at least {SALT_BITS // 4} hexadecimal "
        f"digits, got {type(held_out).__name__}"
    )


def _run(ex, suite, dets, evaluators, store, *, jobs, dask, timeout, progress, salt,
         log) -> Results:  # fmt: skip
    """Plan, execute and assemble, with one executor open for both phases."""
    entrants: list = [*dets, *REFERENCES]
    start = time.perf_counter()
    counts = {"computed": 0, "cached": 0, "shared": 0, "failed": 0}
    phases: dict[str, float] = {}
    cpus: dict[str, float] = {}
    mark = [start, own_cpu(), 0.0]  # wall, this process's CPU, other workers' CPU

    def phase(name: str) -> None:  # wall and CPU time since the last mark
        now, cpu = time.perf_counter(), own_cpu()
        phases[name] = phases.get(name, 0.0) + now - mark[0]
        cpus[name] = cpus.get(name, 0.0) + cpu - mark[1] + mark[2]
        mark[:] = [now, cpu, 0.0]

    parts: dict[str, float] = {}  # wall seconds per part, summed over the tasks

    def done(res: dict) -> dict:  # a task's CPU, where another process did it
        cpu, pid = res.pop("cpu_s", 0.0), res.pop("pid", None)
        if pid != os.getpid():
            mark[2] += cpu
        for name, sec in res.pop("parts", {}).items():
            parts[name] = parts.get(name, 0.0) + sec
        return res

    cal = plan_calibration(suite, entrants, store, timeout, salt)
    counts["cached"] += cal.cached
    # Fits on the calibration runs themselves are planned with them, so that each run is
    # simulated and scored once; a long calibration's own runs come after the thresholds.
    joint = suite.calibration_duration is None
    fit = plan_fits(suite, entrants, evaluators, cal, store, timeout, salt) if joint else None
    tasks = joint_calibration_tasks(suite, cal, fit) if joint else cal.tasks
    tasks = balanced(tasks, 1 if dask else jobs)  # a cluster's size is its own
    if joint:
        counts["cached"] += fit.cached
    n_eval_units = len(suite.cases) * len(suite.evaluation_seeds)
    bar = _Progress(
        len(tasks) + n_eval_units, (sys.stderr.isatty() or None) if progress is None else progress
    )

    def store_calibration(task, res) -> None:
        for key, stats in zip(task.keys, res["stats"], strict=True):
            store.put_arrays("cal", key, {**stats, "diverged": np.array(res["diverged"])})
            counts["computed"] += 1

    def store_fit(task, res) -> None:
        for keys, states in zip(task.keys, res["fits"], strict=True):
            for key, state in zip(keys, states, strict=True):
                store.put_arrays("fit", key, state)
                counts["computed"] += 1

    for i, res in ex.map(tasks):
        task, res = tasks[i], done(res)
        if isinstance(task, CalibrationRunsTask):
            for ctask, cres in zip(task.calibrations, res["calibrations"], strict=True):
                store_calibration(ctask, cres)
            store_fit(task.fit, res)
            bar.step(f"calibrate and fit on {task.fit.scenario.id}")
        else:
            store_calibration(task, res)
            bar.step(f"calibrate {task.scenario.id} seed {task.seed}")
    thresholds, thr_rows, broken = thresholds_from(suite, entrants, cal, store)
    phase("calibrate and fit" if joint and fit.rows else "calibrate thresholds")

    scored = [broken.get(d.display_name, d) for d in entrants]
    shown: dict = {}
    if not joint:
        fit = plan_fits(suite, scored, evaluators, cal, store, timeout, salt)
        counts["cached"] += fit.cached
        # Held out: the healthy flights among the calibration flights, in a secret order.
        showings = plan_showings(suite, scored, timeout, salt)
        tasks = [*fit.tasks, *showings]
        if showings:
            order = generator([0x5E0], salt).permutation(len(tasks))
            tasks = [tasks[i] for i in order]
        bar.total += len(tasks)
        for i, res in ex.map(tasks):
            task, res = tasks[i], done(res)
            if isinstance(task, ShowingTask):
                for seed, digests in zip(task.seeds, res["shown"], strict=True):
                    names = [d.display_name for d in task.entrants]
                    key = showing_key(task.scenario, task.duration, seed)
                    shown[key] = dict(zip(names, digests, strict=True))
            else:
                store_fit(task, res)
            bar.step(f"fit evaluators on {task.scenario.id}")
        phase("fit evaluators")
    fits = (fit, fits_from(fit, store)) if fit.rows else None
    ev = plan_evaluation(suite, scored, thresholds, cal, store, timeout, salt, fits, shown)
    counts["cached"] += ev.cached
    counts["shared"] += ev.shared
    for what in ev.cached_units:
        bar.step(what)
    for i, res in ex.map(ev.tasks):
        computed, failed = store_result(store, done(res), ev.task_keys[i])
        counts["computed"] += computed
        counts["failed"] += failed
        bar.step(f"{ev.tasks[i].case.label} seed {ev.tasks[i].seed}")
    bar.close()
    phase("simulate and score")

    results = assemble(Results(suite.id, _meta(suite, dets), thresholds=thr_rows), ev, store)
    phase("assemble")
    wall = time.perf_counter() - start
    results.meta.update(
        {
            "wall_time_s": wall,
            "runs": n_eval_units,
            "calibration_runs": len(cal.scenarios) * len(suite.calibration_seed_list),
            "records_computed": counts["computed"],
            "records_cached": counts["cached"],
            "records_shared": counts["shared"],
            "records_failed": counts["failed"],
            "jobs": 0 if dask else jobs,
            "draw": "public" if salt is None else "held-out",
            "held_out_salt": None,  # set by run_suite once the run has ended
            "ranged_scenarios": sorted({c.scenario.id for c in suite.cases if c.scenario.ranges}),
            "records_corrupt": len(store.corrupt),
            "phases_s": phases,
            "phases_cpu_s": cpus,
            "parts_s": dict(sorted(parts.items(), key=lambda kv: -kv[1])),
        }
    )
    if log:
        log(
            f"{n_eval_units} runs: {counts['computed']} records computed, "
            f"{counts['cached']} cached, {counts['failed']} failed, in {wall:.1f} s"
        )
    return results
