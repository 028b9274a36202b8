"""The ``fdi-bench`` command line."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import time
from collections.abc import Sequence
from datetime import UTC

from fdi_bench.cli_args import (
    Parser,
    csv_list,
    job_count,
    limit,
    seed,
    seed_count,
    timeout,
)
from fdi_bench.validation import cut, did_you_mean

__all__ = ["main"]


class UsageError(Exception):
    """A mistake in what the user asked for: reported in one line, exit status 2."""


def _check_named(path: str, flag: str) -> None:
    """An empty (or blank) path names no file: never the current folder by accident."""
    if not path.strip():
        raise UsageError(f"{flag} {path!r}: an empty path names no file or folder")


def _check_out(path: str | None, flag: str) -> None:
    from fdi_bench.storage import check_writable

    if path is None:
        return
    _check_named(path, flag)
    why = check_writable(path)
    if why:
        raise UsageError(f"{flag} {cut(str(path))}: cannot write there ({why})")


def _cmd_list(args) -> int:
    from fdi_bench.detect.registry import list_detectors
    from fdi_bench.sim.scenario import ScenarioError, list_scenarios, load_scenario

    print("scenarios:")
    for sid in list_scenarios():
        try:
            desc = load_scenario(sid).description
        except ScenarioError as exc:
            desc = f"INVALID: {exc}"
        print(f"  {sid:22s} {desc}")
    from fdi_bench.bench.suite import list_suites, load_suite

    print("suites:")
    for sid in list_suites():
        try:
            s = load_suite(sid)
            version = f"v{s.version}" if s.version is not None else "unversioned"
            desc = f"{version}, {len(s.cases)} cases x {s.seeds} seeds: {s.description}"
        except ScenarioError as exc:
            desc = f"INVALID: {exc}"
        print(f"  {sid:22s} {desc}")
    _print_entries("detectors", list_detectors())
    from fdi_bench.evaluate.registry import list_evaluators

    _print_entries("evaluators", list_evaluators())
    return 0


def _print_entries(title: str, entries) -> None:
    """A registry listing: name, origin, the docstring's first sentence or what went
    wrong."""
    print(f"{title}:")
    for e in entries:
        if e.status == "ok":
            from fdi_bench.detect.registry import summary

            print(f"  {e.name:22s} {e.origin:28s} {summary(e.cls.__doc__)}")
        elif e.status == "duplicate":
            print(
                f"  {e.name:22s} {e.origin:28s} DUPLICATE: ignored, {e.duplicate_of} has this name"
            )
        else:
            print(f"  {e.name:22s} {e.origin:28s} FAILED: {e.error}")


MAX_LOG_BYTES = 4 << 30  # a measurement CSV for ``detect``


def _cmd_detect(args) -> int:
    import io

    import numpy as np
    import pandas as pd

    from fdi_bench.detect.detector import as_measurements
    from fdi_bench.detect.registry import get_detector
    from fdi_bench.evaluate.episodes import alarm_episodes, episodes_path
    from fdi_bench.sim.plant import get_plant
    from fdi_bench.tomlfile import read_text_safely

    _check_out(args.out, "--out")
    _check_out(args.plot, "--plot")
    try:
        get_plant(args.plant)
    except ValueError as exc:
        raise UsageError(f"--plant: {exc}") from None
    healthy = args.calibrate_on or []
    spec = args.evaluator or ("threshold" if healthy else None)  # the suites' [decision]
    if spec and not healthy:
        raise UsageError(
            f"--evaluator {cut(spec)}: give it fault-free logs to calibrate on "
            "(--calibrate-on HEALTHY.csv, of the same sample period)"
        )
    alarms_out = episodes_path(args.out) if spec and args.out else None
    _check_out(alarms_out, "--out")
    det = get_detector(args.detector)
    ev = None
    if spec:
        from fdi_bench.evaluate.registry import get_evaluator

        ev = get_evaluator(spec)

    def read(path: str):
        try:  # a regular, readable file of bounded size: never a FIFO, folder or device
            data = read_text_safely(path, MAX_LOG_BYTES)
        except ValueError as exc:
            raise UsageError(f"{path}: {exc}") from None
        try:
            frame = pd.read_csv(io.BytesIO(data))
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
            raise UsageError(f"{path}: cannot read it as CSV ({str(exc)[:120]})") from None
        frame.attrs["source"] = path
        return as_measurements(frame, plant=args.plant)

    def scored(meas, path: str):
        try:
            res = det.run(meas)
        except ValueError as exc:  # the detector's own parameter checks
            raise UsageError(f"{args.detector}: {exc}") from None
        out = res.to_frame()
        bad = ~np.isfinite(out.to_numpy(dtype=np.float64))
        if bad.any():  # never statistics of NaN with exit 0
            k = int(np.flatnonzero(bad.any(axis=1))[0])
            raise UsageError(
                f"{res.detector} on {path}: NaN or inf in its output from t = "
                f"{out['t'].iloc[k]:g} s; check the log's units and values"
            )
        return res, out

    def settled(meas, path: str) -> int:
        """The first sample ``--settling`` seconds after the log's start."""
        k = int(np.searchsorted(meas.t, meas.t[0] + args.settling - 0.5 * meas.dt))
        if k >= len(meas):
            raise UsageError(
                f"{path}: nothing left after --settling {args.settling:g} s (it lasts "
                f"{len(meas) * meas.dt:g} s); give a shorter --settling"
            )
        return k

    meas = read(args.log)
    k = settled(meas, args.log) if ev is not None else 0
    start = time.perf_counter()
    res, out = scored(meas, args.log)
    wall = time.perf_counter() - start
    print(
        f"{res.detector} on {args.log}: {len(meas)} samples, dt = {meas.dt:g} s, "
        f"{wall:.3f} s ({wall / max(len(meas), 1) * 1e6:.3f} us/sample)"
    )
    for col in out.columns[1:]:
        v = out[col].to_numpy()
        print(f"  {col:10s} mean {v.mean():+9.4f}  min {v.min():+9.4f}  max {v.max():+9.4f}")
    episodes = None
    if ev is not None:
        records = []
        for path in healthy:
            cal = read(path)
            if not math.isclose(cal.dt, meas.dt, rel_tol=1e-6):
                raise UsageError(
                    f"--calibrate-on {path}: its sample period ({cal.dt:g} s) is not the "
                    f"log's ({meas.dt:g} s)"
                )
            records.append(scored(cal, path)[0].scores[settled(cal, path) :])
        try:
            ev.calibrate(records, meas.dt)
            evaluation = ev.run(res.scores[k:])
        except ValueError as exc:  # the evaluator's own checks (they name it)
            named = str(exc).startswith(ev.display_name)
            raise UsageError(str(exc) if named else f"{ev.display_name}: {exc}") from None
        episodes = alarm_episodes(meas.t[k:], evaluation.alarms, meas.plant)
        levels = ", ".join(f"{x:.4g}" for x in ev.thresholds_)
        method = ev.calibration_.get("method")
        print(
            f"{ev.display_name}: calibrated on {len(records)} fault-free "
            f"log{'s' if len(records) != 1 else ''} ({ev.calibration_['hours'] * 3600:.4g} s "
            f"after --settling {args.settling:g} s), levels {levels}"
            + (f" ({method})" if method else "")
        )
        print(f"alarm episodes from t = {meas.t[k]:g} s on: {len(episodes)}")
        if len(episodes):
            print(f"  {'onset [s]':>12s}  {'end [s]':>12s}  motor")
        shown = 20
        for e in episodes.head(shown).itertuples():
            end = "(still on)" if math.isnan(e.end) else f"{e.end:.4f}"
            print(f"  {e.onset:12.4f}  {end:>12s}  {e.motor}")
        if len(episodes) > shown:
            where = f"in {alarms_out}" if alarms_out else "with --out"
            print(f"  ... and {len(episodes) - shown} more (all of them {where})")
    if args.out:
        from fdi_bench.storage import write_frame_csv

        write_frame_csv(args.out, out)
        print(f"wrote {args.out}")
        if episodes is not None:
            write_frame_csv(alarms_out, episodes)
            print(f"wrote {alarms_out}")
    if args.plot:
        from fdi_bench.report.figures import plot_residuals

        plot_residuals(
            out, args.plot, title=f"{res.detector}: {args.log}", spec=get_plant(args.plant).spec
        )
        print(f"wrote {args.plot}")
    return 0


def _cmd_check(args) -> int:
    from fdi_bench.detect.checks import run_checks
    from fdi_bench.detect.registry import DetectorSpecError, get_detector

    try:
        det = get_detector(args.detector)
    except DetectorSpecError as not_detector:
        from fdi_bench.evaluate.checks import run_checks as run_evaluator_checks
        from fdi_bench.evaluate.registry import get_evaluator

        try:
            det = get_evaluator(args.detector)  # an evaluator, then
        except DetectorSpecError:
            raise not_detector from None
        results = run_evaluator_checks(det)
    else:
        results = run_checks(det, gyros=args.gyros)
    for r in results:
        mark = "PASS" if r.passed else ("SKIP" if r.skipped else "FAIL")
        print(f"  {mark}  {r.name}" + (f": {r.message}" if r.message else ""))
    failed = sum(r.failed for r in results)
    skipped = sum(r.skipped for r in results)
    passed = len(results) - failed - skipped
    try:
        name = det.display_name
    except Exception:  # its parameters are broken: the checks above say how
        name = det.name or type(det).__name__
    print(
        f"{name}: {passed} passed, {failed} failed" + (f", {skipped} skipped" if skipped else "")
    )
    return 1 if failed else 0


def _phase_label(flags, motors: Sequence[str]) -> str:
    names = [m for m, on in zip(motors, flags, strict=True) if on]
    return "+".join(names) if names else "no fault"


BIG_TRACE_MB = 100.0  # a written trace above this gets a hint on making it smaller


def _cmd_simulate(args) -> int:
    import numpy as np

    from fdi_bench.sim.scenario import load_scenario
    from fdi_bench.sim.simulation import simulate

    _check_out(args.out, "--out")
    _check_out(args.plot, "--plot")
    if args.out:
        from fdi_bench.storage import frame_format

        why = frame_format(args.out)[1]
        if why:
            raise UsageError(f"--out {cut(args.out)}: {why}")
    sc = load_scenario(args.scenario)
    start = time.perf_counter()
    trace = simulate(sc, seed=args.seed)
    wall = time.perf_counter() - start
    span = len(trace) * trace.dt
    print(
        f"scenario {sc.id} (seed {trace.seed}): {sc.duration:g} s, dt = {sc.dt:g} s, "
        f"sample period = {sc.sample_period:g} s, {len(trace)} samples"
    )
    if trace.diverged:
        print(f"DIVERGED at t = {trace.diverged_at:.4f} s: {trace.divergence}")
    spec = trace.spec
    names = [o.name for o in spec.outputs]
    tail = trace.time >= max(0.0, trace.time[-1] - 10.0) if len(trace) else slice(0)
    ang = np.degrees(trace.states[tail, : len(names)])
    print(
        "settled angles, last 10 s [deg]:  "
        + "   ".join(
            f"{n} mean {ang[:, i].mean():+.3f} max|.| {np.abs(ang[:, i]).max():.3f}"
            for i, n in enumerate(names)
        )
    )
    means = "".join(f" {'mean ' + c:>9s}" for c in spec.input_columns)
    print(f"{'phase':>20s} {'fault':>12s}{means}")
    for t0, t1, flags in trace.phases():
        w = trace.window(t0, t1)
        v = trace.inputs[w]
        print(
            f"{t0:9.2f} - {t1:7.2f} s {_phase_label(flags, spec.motors):>12s} "
            + " ".join(f"{v[:, i].mean():+9.3f}" for i in range(len(spec.input_columns)))
        )
    rtf = span / wall if wall > 0 else math.inf
    print(
        f"wall time {wall:.3f} s (closed-loop kernel {trace.wall_time:.3f} s), "
        f"real-time factor {rtf:.0f}x"
    )
    if args.out:
        from fdi_bench.storage import write_frame

        frame = trace.to_frame().iloc[:: args.every]
        write_frame(args.out, frame)
        size = os.path.getsize(args.out) / 2**20
        print(f"wrote {args.out}: {len(frame)} rows x {frame.shape[1]} columns, {size:.1f} MB")
        if size > BIG_TRACE_MB and args.every == 1:
            print(
                "hint: --every 10 keeps every 10th sample; FILE.csv.gz or FILE.npz is "
                "compressed", file=sys.stderr,
            )  # fmt: skip
    if args.plot:
        from fdi_bench.report.figures import plot_trace

        plot_trace(trace, args.plot)
        print(f"wrote {args.plot}")
    return 1 if trace.diverged and args.strict else 0


def _check_out_dir(path: str, flag: str = "--out") -> None:
    """Create the folder now, so that a bad one fails before any work."""
    from fdi_bench.storage import check_writable

    _check_named(path, flag)
    why = check_writable(path, directory=True)
    if why:
        raise UsageError(f"{flag} {cut(path)}: cannot write there ({why})")


def _emit(text: str) -> None:
    sys.stdout.write(text)
    sys.stdout.flush()


def _cmd_run(args) -> int:
    from fdi_bench.bench.harness import run_suite
    from fdi_bench.bench.suite import load_suite
    from fdi_bench.processes import keep_freed_memory, start_fork_server
    from fdi_bench.sandbox.containment import Limits

    if args.out is not None:
        _check_named(args.out, "--out")  # never the current folder by accident
    _check_sort(args.sort)
    held_out = _held_out(args)  # before any child process: none inherits an env salt
    from fdi_bench.sandbox.containment import harden_harness

    harden_harness()  # before the fork server starts: no contestant reads its memory
    start_fork_server()  # it boots while the suite and the contestants are looked up
    keep_freed_memory()  # this process scores the traces itself with --jobs 1
    suite = load_suite(args.suite)
    suite = suite.select(
        scenarios=args.scenarios,
        seeds=args.seeds,
        detectors=_detector_list(args.detectors, args.without, suite.detectors),
        evaluators=args.evaluators,
    )
    if held_out is not False:
        ranged = sorted({c.scenario.id for c in suite.cases if c.scenario.ranges})
        what = (f"secret noise and secret draws of the ranges of {', '.join(ranged)}"
                if ranged else f"secret noise only: no scenario of {suite.id} has a range "
                "to draw (paper-held-out has)")  # fmt: skip
        given = "the given salt" if isinstance(held_out, str) else "a new random salt"
        print(f"fdi-bench: held out, from {given}: {what}", file=sys.stderr)
    cache_dir = _cache_dir(args.cache_dir)
    if args.jobs is not None and args.dask:
        raise UsageError("--jobs and --dask exclude each other: the cluster has its workers")
    from fdi_bench.scale.executors import default_jobs

    jobs = args.jobs or default_jobs()
    from fdi_bench.interrupts import deferred

    folder = None
    try:
        with deferred():  # a signal meanwhile: raised once the folder is known, to close
            folder = _results_folder(args, suite.id)  # locked: no other run writes it
        work = folder.begin()  # a temporary folder, or the existing one marked incomplete
        start = time.perf_counter()
        results = run_suite(
            suite,
            jobs=jobs,
            dask=args.dask,
            out=str(work),
            cache=not args.no_cache,
            cache_dir=cache_dir,
            progress=args.progress,
            timeout=args.timeout,
            held_out=held_out,
            sandbox=args.sandbox,
            limits=Limits(
                args.memory_limit, args.process_limit, args.file_size_limit, args.cpu_limit
            ),  # fmt: skip
        )
        return _write_run(args, results, folder, work, jobs, start, suite.label)
    finally:
        if folder is not None:
            folder.close()  # what was not published removed, the lock released


def _results_folder(args, suite_id: str):
    """The results folder of ``run``, locked for it: ``--out``, the latest one of the
    suite (``--resume``), or a new one named by the time (one of its own if another run
    took that name in the same second)."""
    from datetime import datetime
    from pathlib import Path

    from fdi_bench.report.folder import FolderBusy, FolderLocked, ResultsFolder

    out = args.out
    if out is None and args.resume:
        previous = sorted(p for p in Path("results").glob(f"{suite_id}-*") if p.is_dir())
        if not previous:
            raise UsageError(f"--resume: no earlier results/{suite_id}-*/ folder to resume")
        out = str(previous[-1])
    flag = "--out" if args.out is not None else "--resume" if args.resume else "--out"
    try:
        if out is not None:
            return ResultsFolder(out)
        stamp = f"results/{suite_id}-{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}"
        for n in range(1, 100):
            name = stamp if n == 1 else f"{stamp}-{n}"
            if os.path.lexists(name):
                continue
            try:
                folder = ResultsFolder(name)
            except FolderLocked:
                continue
            if not os.path.lexists(name):  # not published meanwhile by the lock's holder
                return folder
            folder.close()
        raise FolderBusy(f"{stamp}: 99 runs took this name; give --out")
    except FolderBusy as exc:
        raise UsageError(f"{flag} {exc}") from None


def _write_run(args, results, folder, work, jobs: int, start: float, label: str) -> int:
    """Write the results of ``run`` into ``work`` and publish them (``folder``): the
    records, tables and page first, then the figures, drawn meanwhile, join them."""
    from fdi_bench.bench.harness import own_cpu
    from fdi_bench.report import format_table, render, save_results
    from fdi_bench.report.folder import INCOMPLETE
    from fdi_bench.report.html import record_counts
    from fdi_bench.report.paths import shown_command, shown_path
    from fdi_bench.report.render import finish_page

    out = folder.target
    began = time.time()  # a file older than this in the folder is linked from the cache
    phases = dict(results.meta.get("phases_s", {}))
    cpus = dict(results.meta.get("phases_cpu_s", {}))
    t0, c0 = time.perf_counter(), own_cpu()
    m = results.meta
    # Recorded as the folder's files hold paths: none of this machine's (report.paths).
    m["command"] = shown_command(args.argv, out)
    if isinstance(m.get("source"), str):
        m["source"] = shown_path(m["source"], out)
    salt_file = None
    figures = None
    if not args.no_figures:  # drawn by worker processes while this one writes the tables
        from fdi_bench.report.figures import remove_stale, start_figures

        figures = start_figures(results, folder.scratch(), jobs=1 if args.dask else jobs,
                                cache=not args.no_cache)  # fmt: skip
    try:
        m["incomplete"] = INCOMPLETE  # on the page and in meta.json until the figures join
        save_results(results, work)
        render(results, work, sort=args.sort, figures=False)
        if m.get("held_out_salt") is not None:
            from fdi_bench.bench.held_out import SALT_FILE
            from fdi_bench.storage import atomic_path

            salt_file = os.path.join(out, SALT_FILE)
            with atomic_path(work / SALT_FILE) as tmp:  # for its owner only, like a key
                os.chmod(tmp, 0o600)
                tmp.write_text(m["held_out_salt"] + "\n")
        final = folder.publish()  # the records, tables and page appear at once
        _emit(format_table(results, args.format, args.sort, groups=args.groups))  # before figures
        phases["write records and tables"] = time.perf_counter() - t0
        cpus["write records and tables"] = own_cpu() - c0
        if figures is not None:
            t0, c0, drawing = time.perf_counter(), own_cpu(), {}
            remove_stale(final, folder.bring(figures.result(drawing)))  # into --out DIR
            # The wall time the figures add after the tables (they began beside them).
            phases["draw figures"] = time.perf_counter() - t0
            cpus["draw figures"] = own_cpu() - c0 + drawing["cpu_s"]
    except BaseException:
        if figures is not None:
            figures.cancel()
        raise
    del m["incomplete"]
    wall = time.perf_counter() - start
    m["total_wall_s"] = round(wall, 1)
    # The figures on the page, the time in the footer.
    finish_page(results, final, args.sort, cache=not args.no_cache)
    kept = ""
    if not args.no_cache:  # unchanged records and reused figures cost no space on disk
        from fdi_bench.report.shared_files import SharedFiles, shared_files_dir

        shared = SharedFiles(shared_files_dir()).share_folder(final, since=began)
        kept = f" ({shared.describe()})"
    if args.profile:
        _print_phases(phases, cpus, wall)
        parts = dict(m.get("parts_s", {}))
        if figures is not None:
            parts["draw figures (CPU)"] = cpus.get("draw figures", 0.0)
        _print_parts(parts)
    where = f"Dask at {args.dask}" if args.dask else f"{jobs} job{'s' * (jobs > 1)}"
    print(
        f"fdi-bench run {label}: {m['runs']} runs (+{m['calibration_runs']} calibration) "
        f"x {len(m['detectors'])} detectors; records: {record_counts(m)}; "
        f"{m['total_wall_s']:.1f} s on "
        f"{where}; sandbox: {m.get('sandbox_description', 'unknown')}; wrote {out}{kept}",
        file=sys.stderr,
    )
    if salt_file is not None:
        print(
            f"fdi-bench: held out with salt {m['held_out_salt']}, now in {salt_file}; "
            f"reproduce with --held-out-salt-file {salt_file}",
            file=sys.stderr,
        )
    for f in m.get("failures", []):
        print(f"fdi-bench: detector {f['detector']} {f['status']}: {f['reason']}", file=sys.stderr)
    return 1 if args.strict and m.get("failures") else 0


def _detector_list(given, without, listed) -> list[str] | None:
    """``--detectors`` (a list, or ``+NAME`` items added to the suite's) less ``--without``
    (None: the suite's own, unchanged)."""
    if not given and not without:
        return None
    given = given or []
    adds = [g.startswith("+") for g in given]
    if any(adds) and not all(adds):
        raise UsageError("--detectors: a list, or +NAME items added to the suite's list, "
                         "not both (drop the + signs, or give only + items)")  # fmt: skip
    if given and not any(adds):
        base = list(given)
    else:
        if listed is None:  # every registered detector: the built-ins among them (no
            from fdi_bench.detect.registry import builtin_entries  # plug-in code runs here)

            listed = [e.name for e in builtin_entries() if e.ok]
        base = [*listed, *(g[1:].strip() for g in given)]
    for name in without or []:
        if name not in base:
            hint = did_you_mean(name, base)
            raise UsageError(f"--without: {name!r} is not among the detectors "
                             f"({', '.join(base)}){hint}")  # fmt: skip
        base = [b for b in base if b != name]
    if not base:
        raise UsageError("--without: no detector would be left")
    return base


def _held_out(args) -> bool | str:
    """What ``run`` draws from: the public seeds (False), a new random salt (True) or the
    salt given in a file or the environment (taken out of it here)."""
    from fdi_bench.bench.held_out import SALT_ENV, SaltError, take_salt

    if not args.held_out and args.held_out_salt_file is None:
        if SALT_ENV in os.environ:
            raise UsageError(f"{SALT_ENV} is set, but not --held-out: add it, or unset it")
        return False
    if _looks_like_salt(args.suite):
        from fdi_bench.bench.held_out import SALT_ON_COMMAND_LINE

        raise UsageError(SALT_ON_COMMAND_LINE)
    try:
        salt = take_salt(args.held_out_salt_file)
    except SaltError as exc:
        raise UsageError(str(exc)) from None
    return True if salt is None else salt


def _looks_like_salt(suite: str) -> bool:
    """A number where the suite goes: ``run --held-out 4242`` (the old way to give a salt)."""
    import re

    from fdi_bench.bench.suite import list_suites

    text = suite.lower().removeprefix("0x")
    return (
        bool(re.fullmatch(r"[0-9a-f]+", text))
        and suite not in list_suites()
        and not (os.path.exists(suite))
    )


def _cache_dir(given: str | None) -> str:
    """The record store of a run: ``--cache-dir``, else the shared one in the user cache."""
    from fdi_bench.resources import records_dir

    path = given if given is not None else str(records_dir())
    _check_out_dir(path, "--cache-dir" if given is not None else "the record store")
    return path


def _cmd_cache(args) -> int:
    from pathlib import Path

    from fdi_bench.report.shared_files import shared_files_dir
    from fdi_bench.resources import CACHE_ENV, cache_dir, numba_cache_dir, records_dir
    from fdi_bench.scale.store import clear_folder, folder_usage

    # Ours only: every version's kernels (numba_cache_dir is one of them); a
    # NUMBA_CACHE_DIR the user chose may hold other projects' kernels and is left alone.
    parts = {
        "records": records_dir(),
        "figures": cache_dir() / "figures",
        "result files": shared_files_dir(),
        "compiled kernels": numba_cache_dir().parent,
        "plug-ins' kernels": cache_dir() / "plugin-kernels",
    }
    if args.action == "info":
        print(f"cache folder: {cache_dir()} (${CACHE_ENV} moves it)")
        for what, path in parts.items():
            files, size = folder_usage(path)
            print(f"  {what:17s} {files:7d} files {size / 2**20:9.1f} MB  {path}")
        from fdi_bench.scale.store import KINDS

        counts = [f"{k} {folder_usage(records_dir() / k)[0]}" for k in KINDS]
        print(f"  records by kind: {', '.join(counts)}")
        numba = os.environ.get("NUMBA_CACHE_DIR", "")
        if numba and Path(numba) != numba_cache_dir():
            print(f"  numba compiles into NUMBA_CACHE_DIR={numba} (not cleared by 'cache clear')")
        return 0
    for what, path in parts.items():
        files, size = clear_folder(path)
        print(f"removed {what}: {files} files, {size / 2**20:.1f} MB ({path})")
    numba = os.environ.get("NUMBA_CACHE_DIR", "")
    if numba and Path(numba) != numba_cache_dir():
        print(f"left NUMBA_CACHE_DIR={numba}: a folder you chose (it may hold other "
              "projects' kernels); remove it yourself if no run is using it")  # fmt: skip
    return 0


def _check_sort(sort: str) -> None:
    """A ``--sort`` the headline cannot rank by (not pooled over the suite, or no
    registered metric) is a usage error, in one line with the allowed values."""
    from fdi_bench.report.headline import check_sort  # here: pandas, for the commands that rank

    try:
        check_sort(sort)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _print_phases(phases: dict[str, float], cpus: dict[str, float], wall: float) -> None:
    """The run's wall and CPU time per phase, on stderr (``--profile``). CPU counts this
    process, the workers (each task reports its own, on a Dask cluster too) and the
    contestant processes, so on several cores it can exceed the wall time."""
    width = max(len(k) for k in [*phases, "total"])
    lines = [f"{'phase':{width}s}  wall [s]  share   CPU [s]"]
    for name, sec in phases.items():
        cpu = cpus.get(name)
        c = f"{cpu:9.1f}" if cpu is not None else f"{'-':>9s}"
        lines.append(f"{name:{width}s}  {sec:8.1f}  {sec / wall:5.0%} {c}")
    lines.append(f"{'total':{width}s}  {wall:8.1f}        {sum(cpus.values()):9.1f}")
    print("\n".join(lines), file=sys.stderr)


def _print_parts(parts: dict[str, float]) -> None:
    """Where the work went (``--profile``): seconds per part, summed over the workers:
    the closed loop, each detector's runs (with the transfer of its record and scores),
    each evaluator, the harness's scoring and records, and the figures (CPU)."""
    if not parts:
        return
    width = max(len(k) for k in [*parts, "part"])
    total = sum(parts.values()) or 1.0
    lines = [f"{'part':{width}s}  time [s]  share"]
    lines += [f"{k:{width}s}  {v:8.1f}  {v / total:5.0%}" for k, v in parts.items()]
    print("\n".join(lines), file=sys.stderr)


def _cmd_report(args) -> int:
    from fdi_bench.report import format_table, load_results, render

    _check_sort(args.sort)
    results = load_results(args.dir)
    render(results, args.dir, sort=args.sort, figures=False)
    _emit(format_table(results, args.format, args.sort, groups=args.groups))
    if not args.no_figures:
        from fdi_bench.report.figures import make_figures, remove_stale
        from fdi_bench.report.html import write_html
        from fdi_bench.scale.executors import default_jobs

        remove_stale(args.dir, make_figures(results, args.dir, jobs=default_jobs()))
        write_html(results, args.dir, args.sort)  # the page, with the figures drawn
    return 0


def _add_run(sub, formats) -> None:
    p = sub.add_parser("run", help="run a benchmark suite and print the leaderboard")
    p.add_argument("suite", nargs="?", default="paper", help="suite id or TOML path (paper)")
    p.add_argument(
        "--detectors",
        type=csv_list,
        help="comma-separated detector specs instead of the suite's; or +NAME items "
        "added to the suite's (--detectors +my-detector; to the built-ins for a suite "
        "that lists none)",
    )
    p.add_argument(
        "--without",
        type=csv_list,
        metavar="NAMES",
        help="comma-separated detector specs left out of the list (the suite's, or --detectors')",
    )
    p.add_argument(
        "--evaluators",
        type=csv_list,
        help="comma-separated evaluator specs crossed with every detector: built-ins, e.g. "
        "threshold,cusum[k=0.5] (bare threshold: the suite's [decision]), the names of "
        "drop-ins (--evaluator-path DIR), package.module:Class, or installed entry points "
        "(group fdi_bench.evaluators)",
    )
    p.add_argument("--scenarios", type=csv_list, help="comma-separated scenario ids or groups")
    p.add_argument("--seeds", type=seed_count, help="number of evaluation seeds")
    p.add_argument("--out", help="results folder (default results/SUITE-TIMESTAMP)")
    p.add_argument("--format", choices=formats, default="table")
    p.add_argument("--sort", default="detection_rate", help="metric to rank by")
    p.add_argument(
        "--groups",
        action="store_true",
        help="print the per-group leaderboard under the headline (--format table; it is "
        "in leaderboard.md either way)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument(
        "--profile", action="store_true", help="print each phase's wall and CPU time on stderr"
    )
    p.add_argument("--jobs", type=job_count, help="worker processes (default: all cores)")
    p.add_argument(
        "--timeout",
        type=timeout,
        default="real-time",
        metavar="SECONDS",
        help="time limit for one detector on one record, or one streamed piece of one: "
        "seconds, or none (no limit); default real-time: as long as the suite's longest "
        "record lasts in flight time (a 100 s flight: 100 s), at least 60 s",
    )
    p.add_argument(
        "--held-out",
        action="store_true",
        help="draw the noise and the scenarios' ranges from a secret salt: a random one, "
        "or, to reproduce a run, the one in --held-out-salt-file or in "
        "FDI_BENCH_HELD_OUT_SALT (never on the command line: every process can read it)",
    )
    p.add_argument(
        "--held-out-salt-file",
        metavar="FILE",
        help="the held-out salt (at least 32 hex digits; implies --held-out), e.g. the "
        "held-out-salt file a held-out run writes into its results when it ends",
    )
    p.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 if any detector failed (load, checks, errors, timeouts)",
    )
    from fdi_bench.sandbox.containment import CHOICES, Limits

    d = Limits()
    p.add_argument(
        "--sandbox",
        choices=CHOICES,
        default="best",
        help="how contestants are contained: the best level this machine gives (best, the "
        "default: user/pid/mount/net namespaces where it allows them, else seccomp; and "
        "Landlock for the files where the kernel has it), that or refuse to run (strict), "
        "or a lower level (seccomp, process)",
    )
    p.add_argument(
        "--memory-limit",
        type=limit("GiB", 2**30, 1 << 20),
        metavar="GIB",
        default=d.memory,
        help=f"address space (and memory, where a cgroup can be "
        f"made) of each contestant process (default {d.memory / 2**30:g}; none)",
    )
    p.add_argument(
        "--process-limit",
        type=limit("processes", 1, 1 << 22),
        metavar="N",
        default=d.processes,
        help="processes and threads each contestant process may have at once (a pids "
        f"cgroup as root, RLIMIT_NPROC for a normal user; default {d.processes})",
    )
    p.add_argument(
        "--file-size-limit",
        type=limit("GiB", 2**30, 1 << 20),
        metavar="GIB",
        default=d.file_size,
        help=f"largest file a contestant may write (default {d.file_size / 2**30:g}; none)",
    )
    p.add_argument("--cpu-limit", type=limit("seconds", 1, 1e9), metavar="SECONDS",
                   default=d.cpu_seconds, help="CPU seconds over a contestant process's life "
                   f"(default {d.cpu_seconds}; none)")  # fmt: skip
    p.add_argument(
        "--dask", metavar="ADDRESS", help="send the work to a Dask scheduler, e.g. tcp://host:8786"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="write into the latest results/SUITE-* folder (same as --out on it)",
    )
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="recompute every record, in a store of this run's own: the shared one is "
        "neither read nor written",
    )
    p.add_argument(
        "--cache-dir",
        metavar="DIR",
        help="keep the records in DIR (default: the shared store, see 'fdi-bench cache info')",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when it is a terminal)",
    )
    _add_plugin_paths(p)
    p.set_defaults(func=_cmd_run)


def build_parser() -> argparse.ArgumentParser:
    from fdi_bench.sim.plant import get_plant

    default = get_plant()  # the plant of scenarios and logs that name none
    parser = Parser(
        prog="fdi-bench",
        description="Fault detection and isolation benchmark on simulated plants; the "
        f"default plant: {default.spec.plant}.",
    )
    from fdi_bench.version import __version__

    parser.add_argument("--version", action="version", version=f"fdi-bench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("list", help="list scenarios, suites, detectors and evaluators")
    _add_plugin_paths(p)
    p.set_defaults(func=_cmd_list)

    p = sub.add_parser("simulate", help="simulate one scenario and summarize it")
    p.add_argument("scenario", help="scenario id (see 'fdi-bench list') or path to a TOML file")
    p.add_argument("--seed", type=seed, default=0, help="noise seed (default 0)")
    p.add_argument(
        "--out",
        metavar="FILE",
        help="write the trace: .csv, .csv.gz (or .bz2, .xz), .npz, or .parquet (with pyarrow)",
    )
    p.add_argument(
        "--every", type=seed_count, default=1, metavar="N", help="write every N-th sample only"
    )
    p.add_argument("--plot", metavar="FILE.png", help="plot angles and voltages")
    p.add_argument("--strict", action="store_true", help="exit 1 if the run diverged")
    p.set_defaults(func=_cmd_simulate)

    from fdi_bench.cli_args import settling

    p = sub.add_parser(
        "detect", help="run a detector (and an evaluator) on a recorded measurement table"
    )
    p.add_argument("detector", help="detector name, name[k=v,...] or package.module:Class")
    p.add_argument(
        "log",
        help=f"CSV with the plant's columns (the default plant's: "
        f"{', '.join(default.spec.rig_columns)})",
    )
    p.add_argument(
        "--plant",
        default=default.kind,
        metavar="KIND",
        help=f"the plant that logged it, which names its columns (default {default.kind})",
    )
    p.add_argument(
        "--out",
        metavar="FILE.csv",
        help="write t, the scores r_<channel>, estimates; with an evaluator, its alarm episodes "
        "(onset, end, motor) to FILE-alarms.csv as well",
    )
    p.add_argument("--plot", metavar="FILE.png", help="plot the residuals")
    p.add_argument(
        "--evaluator",
        metavar="SPEC",
        help="turn the scores into alarms and print their episodes (onset, end, motor): a "
        "built-in (threshold, far[per_hour=1], cusum[k=0.5], ...), a drop-in's name "
        "(--evaluator-path DIR), package.module:Class or an installed entry point "
        "(fdi_bench.evaluators); calibrated on the --calibrate-on logs (default with "
        "them: threshold, the suites' [decision] rule)",
    )
    p.add_argument(
        "--calibrate-on",
        action="append",
        metavar="HEALTHY.csv",
        help="a fault-free log of the same sample period to calibrate the evaluator on; "
        "may be given more than once",
    )
    p.add_argument(
        "--settling",
        type=settling,
        default=20.0,
        metavar="SECONDS",
        help="seconds at the start of each log (its transient) that the evaluator neither "
        "calibrates on nor evaluates (default 20, the suites')",
    )
    _add_plugin_paths(p)
    p.set_defaults(func=_cmd_detect)

    formats = ("table", "markdown", "csv", "json")
    _add_run(sub, formats)

    p = sub.add_parser("report", help="re-render a results folder without simulating")
    p.add_argument("dir", help="a folder written by 'fdi-bench run'")
    p.add_argument("--format", choices=formats, default="table")
    p.add_argument("--sort", default="detection_rate", help="metric to rank by")
    p.add_argument(
        "--groups",
        action="store_true",
        help="print the per-group leaderboard under the headline (--format table; it is "
        "in leaderboard.md either way)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("cache", help="show or clear the shared record store and kernels")
    p.add_argument("action", choices=("info", "clear"), help="info: where and how big; clear")
    p.set_defaults(func=_cmd_cache)

    p = sub.add_parser("check", help="run the conformance checks on a detector or evaluator")
    p.add_argument(
        "detector", help="detector or evaluator: name, name[k=v,...] or package.module:Class"
    )
    p.add_argument("--gyros", action="store_true", help="check on data with rate gyros")
    _add_plugin_paths(p)
    p.set_defaults(func=_cmd_check)
    return parser


@contextlib.contextmanager
def _plugin_paths(args):
    """``--detector-path``/``--evaluator-path`` put first in ``$FDI_BENCH_DETECTOR_PATH``
    (``..._EVALUATOR_PATH``) for the command, so that worker and contestant processes,
    which inherit the environment, find the same drop-ins; restored afterwards."""
    from fdi_bench.resources import DETECTOR_PATH_ENV, EVALUATOR_PATH_ENV, refresh_dropins

    given = {
        (DETECTOR_PATH_ENV, "--detector-path"): getattr(args, "detector_path", None) or [],
        (EVALUATOR_PATH_ENV, "--evaluator-path"): getattr(args, "evaluator_path", None) or [],
    }
    saved = {env: os.environ.get(env) for env, _ in given}
    try:
        for (env, flag), paths in given.items():
            for path in paths:
                if not os.path.isdir(path):
                    raise UsageError(f"{flag} {cut(path)}: not a folder")
            if paths:
                old = [saved[env]] if saved[env] else []
                os.environ[env] = os.pathsep.join([*map(os.path.abspath, paths), *old])
        refresh_dropins()
        yield
    finally:
        for env, value in saved.items():
            if value is None:
                os.environ.pop(env, None)
            else:
                os.environ[env] = value
        refresh_dropins()


def _add_plugin_paths(p) -> None:
    p.add_argument(
        "--detector-path",
        action="append",
        metavar="DIR",
        help="a folder of drop-in detector modules (*.py), searched before "
        "$FDI_BENCH_DETECTOR_PATH; may be given more than once",
    )
    p.add_argument(
        "--evaluator-path",
        action="append",
        metavar="DIR",
        help="a folder of drop-in evaluator modules (*.py), searched before "
        "$FDI_BENCH_EVALUATOR_PATH; may be given more than once; their evaluators are then "
        "named as built-ins are",
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fdi-bench``; returns the exit status.

    SIGINT, SIGTERM and SIGHUP end every command at any moment as Ctrl-C does
    (:mod:`fdi_bench.interrupts`): its cleanups run, one line says so, and the status is
    128 + the signal's number, with no traceback. Without ``argv`` this process is the
    command: no process it started (its fork server included) outlives it.
    """
    from fdi_bench.interrupts import describe, ending_on_signals, exit_status

    command = argv is None
    interrupted = False
    try:
        with ending_on_signals(then_exit="fdi-bench" if command else None):
            try:
                if command:
                    from fdi_bench.processes import adopt_orphans

                    adopt_orphans()
                return _main(argv)
            except KeyboardInterrupt:
                interrupted = True
                raise
            finally:
                if command or interrupted:
                    _end_children(command)
    except KeyboardInterrupt as exc:  # at any moment, workers included: no traceback
        print(f"fdi-bench: {describe(exc)}", file=sys.stderr)
        return exit_status(exc)


def _end_children(command: bool) -> None:
    """End the fork server this process started, if any (it would end by itself only
    once every process it forked has, and, booting, only after its imports); as the
    command, every other process it started that is still running too."""
    if command:
        from fdi_bench.processes import end_descendants

        end_descendants()
    elif "multiprocessing.forkserver" in sys.modules:
        from fdi_bench.processes import end_fork_server

        end_fork_server()


def _main(argv: Sequence[str] | None) -> int:
    try:
        from fdi_bench.detect.detector import MeasurementError
        from fdi_bench.detect.registry import DetectorSpecError
        from fdi_bench.report import RecordsError
        from fdi_bench.sandbox.containment import SandboxError
        from fdi_bench.scale.executors import ClusterError
        from fdi_bench.sim.scenario import ScenarioError

        args = build_parser().parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)
        try:
            with _plugin_paths(args):
                return int(args.func(args) or 0)
        except (
            UsageError,
            ScenarioError,
            DetectorSpecError,
            MeasurementError,
            RecordsError,
            ClusterError,
            SandboxError,
        ) as exc:
            print(f"fdi-bench: error: {exc}", file=sys.stderr)
            return 2
    except BrokenPipeError:  # the reader went away (``| head``): stop quietly
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except OSError:
            pass
        return 141
    except OSError as exc:  # a full disk, a read-only folder, a name too long ...
        where = cut(str(exc.filename or ""))
        print(
            f"fdi-bench: error: {exc.strerror or exc}{': ' + where if where else ''}; "
            "what was written before is kept (results are written atomically)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
