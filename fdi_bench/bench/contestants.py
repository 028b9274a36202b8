"""The contestants of a run, loaded and checked: detector specs resolved through the
registry (each built-in module listed, and each contestant loaded and warmed up, in a
process of its own), names made distinct, the suite's evaluators (built-ins here, plug-ins
in their own processes, and the rows at the suite's false-alarm budget), and the
conformance checks that decide which of them are scored."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

from fdi_bench.bench.suite import Suite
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
from fdi_bench.sandbox.client import (
    Sandbox,
    sandbox_for,
)
from fdi_bench.sandbox.entrants import (
    NOT_APPLICABLE,
    REFERENCE_NAMES,
    Contestant,
    DetectorFailure,
    EvaluatorEntrant,
    Unusable,
)
from fdi_bench.sandbox.names import name_problem, unique_names
from fdi_bench.sandbox.transport import SharedRecord

__all__ = [
    "list_module",
    "detector_registry",
    "resolve_detectors",
    "resolve_evaluators",
    "budget_rows",
    "check_conformance",
]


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


def list_module(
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


def detector_registry(limit: float | None) -> list[Entry]:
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
            entries = list_module(module, limit, box=boxes.pop(module))
            if not any(e.error for e in entries):
                _LISTED[key] = entries
        found += entries
    for module, box in boxes.items():
        found += list_module(module, limit, box=box)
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


def resolve_detectors(suite: Suite, detectors: list[str] | None, limit: float | None,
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
                registry = registry if registry is not None else detector_registry(limit)
                try:
                    target = find_entry(name, registry).target
                except PluginLoadError as exc:
                    todo.append(Unusable(spec, "failed-to-load", str(exc)))
                    continue
            todo.append((spec, target, params))
        _twice(todo)
    else:
        for e in detector_registry(limit):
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


def resolve_evaluators(suite: Suite, limit: float | None, checks: bool) -> list:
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
                    for e in list_module(module, limit, "evaluator")
                ]
                points = merge_entries([*found, *list_module(None, limit, "evaluator")])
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


def budget_rows(suite: Suite, evaluators: list[EvaluatorEntrant], limit: float | None,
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


def check_conformance(dets: list, timeout: float | None) -> list:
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
