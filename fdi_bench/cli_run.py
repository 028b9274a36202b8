"""The ``fdi-bench`` commands on a suite's run and its results folder: ``run`` (the
leaderboard, its folder and figures), ``report`` (a folder's report again) and ``cache``
(the stores a run reuses). Heavy modules load inside each command, so that the command
line starts fast."""

from __future__ import annotations

import os
import sys
import time
from datetime import UTC

from fdi_bench.cli_args import (
    UsageError,
    check_named,
    check_out_dir,
)
from fdi_bench.validation import did_you_mean

__all__ = ["cmd_run", "cmd_report", "cmd_cache"]


def _emit(text: str) -> None:
    sys.stdout.write(text)
    sys.stdout.flush()


def cmd_run(args) -> int:
    from fdi_bench.bench.harness import run_suite
    from fdi_bench.bench.suite import load_suite
    from fdi_bench.processes import keep_freed_memory, start_fork_server
    from fdi_bench.sandbox.containment import Limits

    if args.out is not None:
        check_named(args.out, "--out")  # never the current folder by accident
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
    from fdi_bench.bench.progress import own_cpu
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
    check_out_dir(path, "--cache-dir" if given is not None else "the record store")
    return path


def cmd_cache(args) -> int:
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


def cmd_report(args) -> int:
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
