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

import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fdi_bench.bench.assemble import assemble, store_result
from fdi_bench.bench.contestants import (
    budget_rows,
    check_conformance,
    resolve_detectors,
    resolve_evaluators,
)
from fdi_bench.bench.evaluation_plan import plan_evaluation
from fdi_bench.bench.held_out import check_salt, new_salt
from fdi_bench.bench.plan import (
    VERSION,
    balanced,
    calibration_scenario,
    fits_from,
    joint_calibration_tasks,
    plan_calibration,
    plan_fits,
    plan_showings,
    scenario_key,
    showing_key,
    thresholds_from,
)
from fdi_bench.bench.progress import Progress, RunClock, own_cpu
from fdi_bench.bench.suite import Suite
from fdi_bench.bench.tasks import FIT_PIECE, CalibrationRunsTask, ShowingTask
from fdi_bench.bench.worker import run_task
from fdi_bench.sandbox import containment
from fdi_bench.sandbox.client import (
    close_all,
    compile_seconds,
    sandbox_reports,
)
from fdi_bench.sandbox.entrants import (
    REFERENCES,
    not_applicable,
)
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
]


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
        a line every :data:`~fdi_bench.bench.progress.PROGRESS_EVERY` seconds (units done
        and total, elapsed).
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
    kw = dict(detectors=detectors, jobs=jobs, dask=dask, cache=cache, cache_dir=cache_dir,
              progress=progress, timeout=timeout, checks=checks, held_out=held_out, log=log,
              sandbox=sandbox, limits=limits)  # fmt: skip
    if out is None:
        with tempfile.TemporaryDirectory(prefix="fdi-bench-") as tmp:
            return _run_suite(suite, tmp, **kw)
    return _run_suite(suite, out, **kw)


def _run_suite(suite: Suite, out: str, *, detectors, jobs, dask, cache, cache_dir, progress,
               timeout, checks, held_out, log, sandbox, limits) -> Results:  # fmt: skip
    """:func:`run_suite` into the folder ``out``."""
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
            dets, evaluators, level = _entrants(
                ex, store, suite, detectors, timeout, checks, sandbox
            )
            loading, loading_cpu = time.perf_counter() - t0, own_cpu() - c0
            results = _run(ex, suite, dets, evaluators, store, jobs=jobs, dask=dask,
                           timeout=timeout, progress=progress, salt=salt, log=log)  # fmt: skip
            m = results.meta
            m["held_out_salt"] = salt_hex  # never in the tasks' records: the run has ended
            m.update(_sandbox_meta(level, limits))
            m["timeout_s"] = timeout  # per record or streamed piece; None: no limit
            m["phases_s"] = {"load and check": loading, **m["phases_s"]}
            m["phases_cpu_s"] = {"load and check": loading_cpu, **m["phases_cpu_s"]}
            return results
    finally:
        close_all()  # no contestant process (or thread it started) outlives the run
        if private is not None:
            private.cleanup()


def _entrants(ex, store, suite, detectors, timeout, checks, sandbox):
    """The run's detectors (loaded, checked; not-applicable ones marked) and evaluators,
    and the containment level their processes reached (``strict`` refuses a lower one)."""
    # With no evaluation record to read, every worker will run every detector: the
    # workers may start them while they are checked here. Otherwise a rerun may need none
    # of them (all cached, or only an edited plug-in's records).
    begin = None if store.holds_any("eval") else ex.start
    dets = resolve_detectors(suite, detectors, timeout, begin=begin)
    # A detector that declares the plants it supports, without the suite's: its rows say
    # so (not-applicable), it is neither checked nor run nor ranked.
    dets = [not_applicable(d, suite.plant) for d in dets]
    level = (containment.worst(sandbox_reports("sandbox")),
             containment.worst_files(sandbox_reports("files")))  # fmt: skip
    if sandbox == "strict" and level != ("namespaces", "landlock"):
        raise containment.SandboxError(
            "--sandbox strict: this machine contains contestants only as "
            f"'{containment.level_name(*level)}' (user namespaces or Landlock refused?); "
            "run without strict to accept that level"
        )
    if checks:
        dets = check_conformance(dets, timeout)
    evaluators = resolve_evaluators(suite, timeout, checks)
    evaluators += budget_rows(suite, evaluators, timeout, checks)
    if compiled := compile_seconds():  # said when it began (sandbox)
        print(f"fdi-bench: the contestants' kernels compiled in {compiled:.0f} s (cached now)",
              file=sys.stderr, flush=True)  # fmt: skip
    return dets, evaluators, level


def _sandbox_meta(level: tuple[str, str], limits) -> dict:
    """How the contestants were contained: the worst level any of their processes reached
    (``level`` when they loaded, and every report since), and their limits."""
    reached = containment.worst(sandbox_reports("sandbox") | {level[0]})
    files = containment.worst_files(sandbox_reports("files") | {level[1]})
    return {
        "sandbox": reached,
        "sandbox_files": files,
        "sandbox_description": containment.level_name(reached, files),
        "limits": dict((limits or containment.Limits()).__dict__),
    }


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
    run = _Execution(ex, suite, store, timeout, salt, jobs=jobs, dask=dask, progress=progress)
    cal, fit, thresholds, thr_rows, scored = run.calibrate([*dets, *REFERENCES], evaluators)
    fit, shown = run.fit(scored, evaluators, cal, fit)
    ev = run.evaluate(scored, thresholds, cal, fit, shown)
    results = assemble(Results(suite.id, _meta(suite, dets), thresholds=thr_rows), ev, store)
    run.clock.phase("assemble")
    results.meta.update(run.meta(cal))
    if log:
        c = run.counts
        log(
            f"{run.units} runs: {c['computed']} records computed, {c['cached']} cached, "
            f"{c['failed']} failed, in {run.clock.wall:.1f} s"
        )
    return results


class _Execution:
    """One run's phases on an open executor: calibrate the thresholds (and, where the
    calibration is the suite's own runs, fit the evaluators with them), fit the
    evaluators (and show the held-out healthy flights), then simulate and score; each
    stores what its tasks computed, counts the records and closes its phase."""

    def __init__(self, ex, suite, store, timeout, salt, *, jobs, dask, progress):
        self.ex, self.suite, self.store = ex, suite, store
        self.timeout, self.salt, self.jobs, self.dask = timeout, salt, jobs, dask
        self.clock = RunClock()
        self.counts = {"computed": 0, "cached": 0, "shared": 0, "failed": 0}
        self.units = len(suite.cases) * len(suite.evaluation_seeds)  # evaluation runs
        self.bar = Progress(
            self.units, (sys.stderr.isatty() or None) if progress is None else progress
        )

    def _results(self, tasks):
        """(task, result) as the executor finishes them, the result's timing taken."""
        for i, res in self.ex.map(tasks):
            yield tasks[i], self.clock.task_done(res)

    def _store_calibration(self, task, res) -> None:
        for key, stats in zip(task.keys, res["stats"], strict=True):
            self.store.put_arrays("cal", key, {**stats, "diverged": np.array(res["diverged"])})
            self.counts["computed"] += 1

    def _store_fit(self, task, res) -> None:
        for keys, states in zip(task.keys, res["fits"], strict=True):
            for key, state in zip(keys, states, strict=True):
                self.store.put_arrays("fit", key, state)
                self.counts["computed"] += 1

    @property
    def joint(self) -> bool:
        """Fits on the calibration runs themselves, planned with them, so that each run is
        simulated and scored once; a long calibration's own runs come after the
        thresholds."""
        return self.suite.calibration_duration is None

    def calibrate(self, entrants: list, evaluators: list):
        """The calibration runs (with the joint fits): the plans, the thresholds and the
        entrants to score (one whose thresholds could not be set, as Unusable)."""
        suite, store = self.suite, self.store
        cal = plan_calibration(suite, entrants, store, self.timeout, self.salt)
        self.counts["cached"] += cal.cached
        fit = None
        tasks = cal.tasks
        if self.joint:
            fit = plan_fits(suite, entrants, evaluators, cal, store, self.timeout, self.salt)
            self.counts["cached"] += fit.cached
            tasks = joint_calibration_tasks(suite, cal, fit)
        tasks = balanced(tasks, 1 if self.dask else self.jobs)  # a cluster's size is its own
        self.bar.total += len(tasks)
        for task, res in self._results(tasks):
            if isinstance(task, CalibrationRunsTask):
                for ctask, cres in zip(task.calibrations, res["calibrations"], strict=True):
                    self._store_calibration(ctask, cres)
                self._store_fit(task.fit, res)
                self.bar.step(f"calibrate and fit on {task.fit.scenario.id}")
            else:
                self._store_calibration(task, res)
                self.bar.step(f"calibrate {task.scenario.id} seed {task.seed}")
        thresholds, thr_rows, broken = thresholds_from(suite, entrants, cal, store)
        self.clock.phase(
            "calibrate and fit" if self.joint and fit.rows else "calibrate thresholds"
        )
        scored = [broken.get(d.display_name, d) for d in entrants]
        return cal, fit, thresholds, thr_rows, scored

    def fit(self, scored: list, evaluators: list, cal, fit):
        """The evaluators' fits (unless planned with the calibration) and, held out, the
        healthy flights among the calibration flights shown in a secret order: the fit
        plan and the digests of what each entrant was shown."""
        shown: dict = {}
        if self.joint:
            return fit, shown
        suite, timeout, salt = self.suite, self.timeout, self.salt
        fit = plan_fits(suite, scored, evaluators, cal, self.store, timeout, salt)
        self.counts["cached"] += fit.cached
        showings = plan_showings(suite, scored, timeout, salt)
        tasks = [*fit.tasks, *showings]
        if showings:
            order = generator([0x5E0], salt).permutation(len(tasks))
            tasks = [tasks[i] for i in order]
        self.bar.total += len(tasks)
        for task, res in self._results(tasks):
            if isinstance(task, ShowingTask):
                names = [d.display_name for d in task.entrants]
                for seed, digests in zip(task.seeds, res["shown"], strict=True):
                    key = showing_key(task.scenario, task.duration, seed)
                    shown[key] = dict(zip(names, digests, strict=True))
            else:
                self._store_fit(task, res)
            self.bar.step(f"fit evaluators on {task.scenario.id}")
        self.clock.phase("fit evaluators")
        return fit, shown

    def evaluate(self, scored: list, thresholds, cal, fit, shown):
        """The evaluation runs, simulated and scored (or read from the store): their plan."""
        fits = (fit, fits_from(fit, self.store)) if fit.rows else None
        ev = plan_evaluation(self.suite, scored, thresholds, cal, self.store, self.timeout,
                             self.salt, fits, shown)  # fmt: skip
        self.counts["cached"] += ev.cached
        self.counts["shared"] += ev.shared
        for what in ev.cached_units:
            self.bar.step(what)
        for i, res in self.ex.map(ev.tasks):
            computed, failed = store_result(self.store, self.clock.task_done(res), ev.task_keys[i])
            self.counts["computed"] += computed
            self.counts["failed"] += failed
            self.bar.step(f"{ev.tasks[i].case.label} seed {ev.tasks[i].seed}")
        self.bar.close()
        self.clock.phase("simulate and score")
        return ev

    def meta(self, cal) -> dict:
        """What the run's ``meta`` says of its execution."""
        suite, c = self.suite, self.counts
        return {
            "wall_time_s": self.clock.wall,
            "runs": self.units,
            "calibration_runs": len(cal.scenarios) * len(suite.calibration_seed_list),
            "records_computed": c["computed"],
            "records_cached": c["cached"],
            "records_shared": c["shared"],
            "records_failed": c["failed"],
            "jobs": 0 if self.dask else self.jobs,
            "draw": "public" if self.salt is None else "held-out",
            "held_out_salt": None,  # set by run_suite once the run has ended
            "ranged_scenarios": sorted({c.scenario.id for c in suite.cases if c.scenario.ranges}),
            "records_corrupt": len(self.store.corrupt),
            **self.clock.meta(),
        }
