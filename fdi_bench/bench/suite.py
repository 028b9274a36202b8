"""Benchmark suites: which scenarios, seeds, sweeps, detectors and decision rule.

A suite is a TOML file in ``scenarios/suites/`` (the file name is its id)::

    description = "..."
    seeds = 3                 # evaluation seeds first_seed .. first_seed + seeds - 1
    first_seed = 0            # e.g. a development suite's seeds apart from the test's
    calibration_seeds = 2     # fault-free calibration seeds, disjoint from those
    calibration_duration = 3600.0  # s of each, for the evaluators (default: the scenario's)
    settling = 20.0           # s, nothing is scored before
    transition = 5.0          # s skipped after each fault change in per-sample metrics
    false_alarm_budget = 10.0 # alarm onsets of either motor per hour of settled healthy
                              # flight: every row is ranked at this level (default 10)
    clearing_allowance = 2.0  # s after a fault's end an alarm carried out of it may take
                              # to clear before its on-time counts as false-alarm time
    detectors = ["diff-residual", "sm-uio"]   # default: every registered detector
    evaluators = ["threshold", "cusum"]       # default: the [decision] rule only

    [decision]                # see fdi_bench.evaluate.decision.Decision
    rule = "max"
    margin = 1.2

    [[cases]]
    scenario = "paper"
    group = "paper"           # leaderboard row group (default: the scenario id); one
                              # line of printable text, as a sweep's name
    calibration = ["recalibrated", "nominal"]   # default ["recalibrated"]

    [[cases]]                 # healthy flight: a fault-free case flown longer than its
    scenario = "fault-free"   # scenario, streamed in pieces and scored for false alarms
    duration = 620.0          # (its thresholds from the scenario's own calibration)

    [[sweeps]]                # one case per combination of the listed values
    name = "fault size"
    scenario = "back-persistent"
    set = { "faults[0].gamma" = [0.9, 0.8, 0.7] }

A suite scores one plant: every scenario it lists (cases, sweeps, ``--scenarios``) names
the same ``[plant] kind``, which is :attr:`Suite.plant` (its thresholds, channel names
and tables are that plant's); a suite whose scenarios name several fails to load, naming
them. Plants are compared in suites of their own.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fdi_bench.evaluate.decision import MAX_WINDOW, Decision
from fdi_bench.resources import suite_dirs
from fdi_bench.sim.plant import DEFAULT_PLANT
from fdi_bench.sim.scenario import Scenario, check_id, load_scenario
from fdi_bench.tomlfile import ScenarioError, TableReader, read_toml, toml_index
from fdi_bench.validation import did_you_mean

__all__ = ["Suite", "Case", "load_suite", "list_suites", "CALIBRATIONS"]

CALIBRATIONS = ("recalibrated", "nominal")
CALIBRATION_SEED_BASE = 1_000_000  # calibration seeds never meet evaluation seeds
MAX_SEEDS = 100_000  # evaluation (or calibration) seeds: below CALIBRATION_SEED_BASE
MAX_CASES = 100_000  # cases of a suite, sweeps expanded
MAX_CALIBRATION_SECONDS = 1e6  # about 11 days of simulated time per calibration run
DEFAULT_BUDGET = 10.0  # false alarms per hour of either motor, where a suite states none
DEFAULT_ALLOWANCE = 2.0  # seconds an alarm may take to clear after its fault's end
MAX_BUDGET = 3.6e6  # one alarm per millisecond: past it a rate per hour means nothing


@dataclass(frozen=True)
class Case:
    """One scenario to score, possibly a point of a sweep."""

    label: str
    scenario: Scenario
    group: str
    sweep: str = ""
    sweep_values: tuple[tuple[str, Any], ...] = ()
    calibrations: tuple[str, ...] = ("recalibrated",)
    # A fault-free case's flight in seconds, longer than its scenario's and streamed in
    # pieces (healthy flight to measure false alarms on); None: the scenario's duration.
    duration: float | None = None


@dataclass(frozen=True)
class Suite:
    id: str
    description: str
    cases: tuple[Case, ...]
    seeds: int = 3
    calibration_seeds: int = 2
    settling: float = 20.0
    transition: float = 5.0
    detectors: tuple[str, ...] | None = None
    decision: Decision = field(default_factory=Decision)
    source: str = "<memory>"
    first_seed: int = 0
    # Built-in evaluators crossed with every detector besides the [decision] rule (which
    # a bare "threshold" names); () = that rule only.
    evaluators: tuple[str, ...] = ()
    # Simulated seconds of each fault-free run the evaluators are calibrated on (None:
    # the calibration scenario's own duration); long runs go in pieces.
    calibration_duration: float | None = None
    # Bumped by the suite's authors when its cases change meaning, so that a number in a
    # paper names exactly what produced it; None: an unversioned suite.
    version: int | None = None
    # One-line explanations of results that would look like bugs, keyed by a detector's
    # row name or a group: the report prints them where those rows appear.
    notes: tuple[tuple[str, str], ...] = ()
    # The false-alarm budget every row is ranked at: alarm onsets of either motor per
    # hour of settled fault-free flight (each motor's level is set for half of it).
    false_alarm_budget: float = DEFAULT_BUDGET
    # Seconds after a fault's end within which an alarm carried out of it is its clearing;
    # past them its on-time is false-alarm time.
    clearing_allowance: float = DEFAULT_ALLOWANCE

    def __post_init__(self):
        kinds: dict[str, list[str]] = {}
        for c in self.cases:
            kinds.setdefault(c.scenario.kind, []).append(c.scenario.id)
        if len(kinds) > 1:
            each = "; ".join(
                f"{kind}: {', '.join(dict.fromkeys(ids))}" for kind, ids in kinds.items()
            )
            raise ScenarioError(
                self.source,
                "cases",
                f"the suite's scenarios name {len(kinds)} plants ({each}); a suite scores "
                "one plant: put each plant's scenarios in a suite of their own",
            )

    @property
    def plant(self) -> str:
        """The plant kind every scenario of the suite names (``[plant] kind``)."""
        return self.cases[0].scenario.kind if self.cases else DEFAULT_PLANT

    @property
    def label(self) -> str:
        """``id`` and version, e.g. ``paper v1``."""
        return self.id if self.version is None else f"{self.id} v{self.version}"

    @property
    def evaluation_seeds(self) -> list[int]:
        return list(range(self.first_seed, self.first_seed + self.seeds))

    @property
    def calibration_seed_list(self) -> list[int]:
        base = CALIBRATION_SEED_BASE + self.first_seed
        return [base + i for i in range(self.calibration_seeds)]

    def select(
        self,
        scenarios: list[str] | None = None,
        seeds: int | None = None,
        detectors: list[str] | None = None,
        evaluators: list[str] | None = None,
    ) -> Suite:
        """A copy restricted to some scenarios and seeds.

        ``scenarios`` names the suite's cases by scenario id, group or label; a scenario the
        suite does not have (an id or a TOML path) becomes a case of its own, in a group of
        its id, scored like the others.
        """
        cases = self.cases
        if scenarios:
            known = (
                {c.scenario.id for c in cases}
                | {c.group for c in cases}
                | {c.label for c in cases}
            )
            extra = [self._extra_case(s, known) for s in scenarios if s not in known]
            cases = tuple(c for c in cases if {c.scenario.id, c.group, c.label} & set(scenarios))
            cases += tuple(c for c in extra if c.label not in {x.label for x in cases})
        return dataclasses.replace(
            self,
            cases=cases,
            seeds=seeds if seeds is not None else self.seeds,
            detectors=tuple(detectors) if detectors else self.detectors,
            evaluators=self._evaluators(evaluators) if evaluators else self.evaluators,
        )

    def _extra_case(self, name: str, known: set[str]) -> Case:
        """``--scenarios NAME`` for a scenario the suite does not list."""
        try:
            sc = load_scenario(name)
        except ScenarioError as exc:
            if exc.key:  # the scenario exists and is malformed: its own error
                raise
            from fdi_bench.sim.scenario import list_scenarios

            raise ScenarioError(
                self.source,
                "--scenarios",
                f"{name!r} is neither a case of this suite nor a scenario"
                + did_you_mean(name, known | set(list_scenarios()))
                + f"; the suite has: {', '.join(sorted({c.scenario.id for c in self.cases}))}",
            ) from None
        if self.settling >= sc.duration:
            raise ScenarioError(
                self.source,
                "--scenarios",
                f"{name!r} lasts {sc.duration} s, not past the suite's settling time "
                f"({self.settling} s)",
            )
        return Case(sc.id, sc, sc.id)

    def _evaluators(self, specs: list[str]) -> tuple[str, ...]:
        try:
            return check_evaluators(specs)
        except ValueError as exc:
            raise ScenarioError(self.source, "--evaluators", str(exc)) from None


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _entries(r: TableReader, key: str, source: str):
    """``(i, reader, scenario)`` for each table of the array ``key`` (cases, sweeps)."""
    raw = r.raw(key, [])
    if not isinstance(raw, list):
        r.fail(key, f"must be an array of tables ([[{key}]])")
    for i, item in enumerate(raw):
        ri = TableReader(item, source, f"{key}[{i}]")
        sid = ri.string("scenario", None)
        if not sid:
            ri.fail("scenario", "is required: a scenario id or path")
        yield i, ri, _load_in_suite(sid, source, f"{key}[{i}].scenario")


def _cases(r: TableReader, source: str) -> list[Case]:
    out: list[Case] = []
    for _, ri, sc in _entries(r, "cases", source):
        group = _label(ri, "group", sc.id)
        cal = _calibrations(ri)
        duration = ri.number("duration", None, low=0.0, low_open=True,
                             high=MAX_CALIBRATION_SECONDS)  # fmt: skip
        if duration is not None and sc.faults:
            ri.fail("duration", "streams a fault-free case only (healthy flight to measure "
                    f"false alarms on): {sc.id!r} has faults")  # fmt: skip
        ri.finish(("scenario", "group", "calibration", "duration"))
        label = sc.id if duration is None else f"{sc.id} ({duration:g} s)"
        out.append(Case(label, sc, group, calibrations=cal,
                        duration=None if duration is None else float(duration)))  # fmt: skip
    for i, ri, base in _entries(r, "sweeps", source):
        name = _label(ri, "name", f"{base.id} sweep")
        sets_raw = ri.data.get("set")
        if isinstance(sets_raw, dict) and all(isinstance(v, list) for v in sets_raw.values()):
            size = math.prod(len(v) for v in sets_raw.values())  # before expanding
            if len(out) + size > MAX_CASES:
                ri.fail(
                    "set",
                    f"expands to {size} cases (the suite to {len(out) + size}), over the "
                    f"limit of {MAX_CASES}",
                )
        group = _label(ri, "group", f"sweep: {name}")
        cal = _calibrations(ri)
        sets = ri.raw("set")
        if not isinstance(sets, dict) or not sets:
            ri.fail(
                "set",
                "must be a table of scenario keys to lists of values, e.g. "
                '{ "faults[0].gamma" = [0.9, 0.8] }',
            )
        for k, vals in sets.items():
            if not isinstance(vals, list) or not vals:
                ri.fail(f"set.{k}", "must be a non-empty list of values")
        ri.finish(("scenario", "name", "group", "calibration", "set"))
        keys = list(sets)
        for combo in itertools.product(*(sets[k] for k in keys)):
            changes = dict(zip(keys, combo, strict=True))
            label = f"{base.id}[" + ",".join(f"{k}={_fmt(v)}" for k, v in changes.items()) + "]"
            try:
                sc = base.with_changes(changes, source=f"{source}: sweeps[{i}] {label}")
            except ScenarioError as exc:
                raise ScenarioError(
                    source, f"sweeps[{i}].set", f"{label}: {exc.key}: {exc.detail}"
                ) from None
            out.append(Case(label, sc, group, name, tuple(changes.items()), cal))
    seen: set[str] = set()
    for c in out:
        if c.label in seen:
            raise ScenarioError(source, "cases", f"scenario {c.label!r} appears twice")
        seen.add(c.label)
    if not out:
        raise ScenarioError(source, "cases", "the suite has no cases and no sweeps")
    return out


def _label(ri: TableReader, name: str, default: str) -> str:
    """A group or sweep name: it labels table rows, so one line of printable text (a
    newline would split a Markdown table, a control character rewrite a terminal)."""
    v = ri.string(name, default)
    if not v.strip() or not v.isprintable():
        ri.fail(name, f"must be one line of printable text (it labels rows), got {v!r:.60}")
    return v


def _calibrations(ri: TableReader) -> tuple[str, ...]:
    cal = ri.raw("calibration", ["recalibrated"])
    if isinstance(cal, str):
        cal = [cal]
    if not isinstance(cal, list) or not cal or any(c not in CALIBRATIONS for c in cal):
        ri.fail("calibration", f"must be a list drawn from {', '.join(CALIBRATIONS)}, got {cal!r}")
    return tuple(dict.fromkeys(cal))


def _load_in_suite(sid: str, source: str, key: str) -> Scenario:
    path = Path(sid)
    if sid.endswith(".toml") and not path.is_absolute():
        path = Path(source).parent / sid
        sid = str(path) if path.exists() else sid
    try:
        return load_scenario(sid)
    except ScenarioError as exc:
        if exc.key:
            raise
        raise ScenarioError(source, key, exc.detail if exc.source == sid else str(exc)) from None


# The keys of a suite file's top level.
SUITE_KEYS = ("id", "version", "description", "seeds", "first_seed", "calibration_seeds",
              "calibration_duration", "settling", "transition", "false_alarm_budget",
              "clearing_allowance", "detectors", "evaluators", "decision", "cases", "sweeps",
              "notes")  # fmt: skip


def _entrant_specs(r: TableReader) -> tuple[list[str] | None, tuple]:
    """The suite's ``detectors`` (None: not given) and its checked ``evaluators``."""
    dets = r.raw("detectors")
    if dets is not None and (
        not isinstance(dets, list) or not all(isinstance(d, str) for d in dets)
    ):
        r.fail("detectors", "must be a list of detector names or specs")
    evs = r.raw("evaluators", [])
    if not isinstance(evs, list) or not all(isinstance(e, str) for e in evs):
        r.fail("evaluators", "must be a list of evaluator names or specs")
    try:
        return dets, check_evaluators(evs)
    except ValueError as exc:
        r.fail("evaluators", str(exc))


def _decision(rd: TableReader) -> Decision:
    """The suite's ``[decision]`` table: the rule of its own thresholds."""
    try:
        decision = Decision(
            rule=rd.string("rule", "max", allowed=("max", "quantile")),
            margin=rd.number("margin", 1.2, low=0.0, low_open=True),
            quantile=rd.number("quantile", 0.999, low=0.0, low_open=True, high=1.0),
            confirm=rd.number("confirm", 0.0, low=0.0, high=MAX_WINDOW),
            hold=rd.number("hold", 0.0, low=0.0, high=MAX_WINDOW),
        )
    except ScenarioError:
        raise  # already names the file and key
    except ValueError as exc:
        rd.fail("", str(exc))
    rd.finish(("rule", "margin", "quantile", "confirm", "hold"))
    return decision


def _check_settling(r: TableReader, cases, settling: float, cal_duration) -> None:
    """The settling time ends before every case (and its flight), and before a long
    calibration's end."""
    for c in cases:
        if settling >= c.scenario.duration:
            r.fail(
                "settling",
                f"{settling} s is not before the end of {c.label} ({c.scenario.duration} s)",
            )
        if c.duration is not None and settling >= c.duration:
            r.fail("settling", f"{settling} s is not before the end of {c.label}")
    if cal_duration is not None and cal_duration <= settling:
        r.fail("calibration_duration", f"{cal_duration} s is not after the settling time")


def suite_from_dict(data: dict, source: str = "<memory>", default_id: str = "suite") -> Suite:
    r = TableReader(data, source, "")
    sid = r.string("id", default_id)
    check_id(r, sid)
    description = r.string("description", "")
    version = r.number("version", None, low=1, high=10**6, integer=True)
    notes = _notes(r)
    seeds = r.number("seeds", 3, low=1, high=MAX_SEEDS, integer=True)
    first_seed = r.number("first_seed", 0, low=0, high=MAX_SEEDS, integer=True)
    cal_seeds = r.number("calibration_seeds", 2, low=1, high=MAX_SEEDS, integer=True)
    settling = r.number("settling", 20.0, low=0.0)
    cal_duration = r.raw("calibration_duration")
    if cal_duration is not None:
        cal_duration = r.number("calibration_duration", None, low=0.0, low_open=True,
                                high=MAX_CALIBRATION_SECONDS)  # fmt: skip
    transition = r.number("transition", 5.0, low=0.0)
    budget = r.number("false_alarm_budget", DEFAULT_BUDGET, low=0.0, low_open=True,
                      high=MAX_BUDGET)  # fmt: skip
    allowance = r.number("clearing_allowance", DEFAULT_ALLOWANCE, low=0.0, high=MAX_WINDOW)
    dets, evaluators = _entrant_specs(r)
    decision = _decision(TableReader(r.raw("decision", {}), source, "decision"))
    cases = _cases(r, source)
    _check_settling(r, cases, settling, cal_duration)
    r.finish(SUITE_KEYS)
    return Suite(
        sid,
        description,
        tuple(cases),
        seeds,
        cal_seeds,
        settling,
        transition,
        tuple(dets) if dets else None,
        decision,
        source,
        first_seed,
        evaluators,
        cal_duration,
        version,
        notes,
        budget,
        allowance,
    )


MAX_NOTE_CHARS = 600


def _notes(r: TableReader) -> tuple[tuple[str, str], ...]:
    raw = r.raw("notes", {})
    if not isinstance(raw, dict):
        r.fail("notes", "must be a table of detector row names or group names to texts")
    out = []
    for key, text in raw.items():
        if not isinstance(text, str) or not text.strip() or "\n" in text.strip():
            r.fail(f"notes.{key}", "must be one line of text")
        if len(text) > MAX_NOTE_CHARS:
            r.fail(f"notes.{key}", f"must be at most {MAX_NOTE_CHARS} characters")
        out.append((str(key), " ".join(text.split())))
    return tuple(out)


def check_evaluators(specs: list[str]) -> tuple[str, ...]:
    """The evaluator specs as given: built-ins with valid parameters, ``module:Class``
    plug-ins, the names of installed entry points (``fdi_bench.evaluators``) or, when
    drop-in folders are given (``$FDI_BENCH_EVALUATOR_PATH``, ``--evaluator-path``), any
    other name: one of theirs.

    Plug-in code is not imported here: it is loaded and checked in a contestant process
    when the suite runs (a drop-in name that no drop-in has is an error then).
    """
    if not specs:
        return ()  # nothing to check: the evaluator modules need not be imported
    import importlib.metadata

    from fdi_bench.detect.registry import DetectorSpecError, dropin_modules, parse_spec
    from fdi_bench.evaluate.registry import EVALUATORS, builtin_names, get_evaluator

    builtin = builtin_names()
    installed = {ep.name for ep in importlib.metadata.entry_points(group=EVALUATORS.group)}
    dropins = bool(dropin_modules(EVALUATORS))  # their names are known once they load
    out = []
    for spec in specs:
        try:
            name, _ = parse_spec(spec)
        except DetectorSpecError as exc:
            raise ValueError(str(exc)) from None
        if ":" not in name and name not in builtin | installed and not dropins:
            close = did_you_mean(name, builtin | installed)
            raise ValueError(
                f"unknown evaluator {name!r}{close}; built-in: {', '.join(sorted(builtin))}"
                " (a plug-in is a drop-in found with --evaluator-path DIR, package.module:"
                "Class, or an installed entry point of fdi_bench.evaluators)"
            )
        if name in builtin:
            try:
                get_evaluator(spec)
            except DetectorSpecError as exc:
                raise ValueError(str(exc)) from None
        out.append(spec)
    if len(set(out)) != len(out):
        raise ValueError("an evaluator is listed twice")
    return tuple(out)


def list_suites() -> list[str]:
    """Ids of the suites found in the ``suites/`` folders."""
    return sorted(toml_index(suite_dirs()))


def load_suite(id_or_path: str | Path) -> Suite:
    """Load and validate a suite by id (``"paper"``) or path."""
    path, data = read_toml(id_or_path, toml_index(suite_dirs()), "suite")
    return suite_from_dict(data, source=str(path), default_id=path.stem)
