"""The ``fdi-bench`` command line."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Sequence

from fdi_bench.cli_args import (
    Parser,
    UsageError,
    csv_list,
    job_count,
    limit,
    seed,
    seed_count,
    settling,
    timeout,
)
from fdi_bench.cli_detect import cmd_check, cmd_detect, cmd_list, cmd_simulate
from fdi_bench.cli_run import cmd_cache, cmd_report, cmd_run
from fdi_bench.validation import cut

__all__ = ["main"]


def _add_run(sub, formats) -> None:
    p = sub.add_parser("run", help="run a benchmark suite and print the leaderboard")
    _add_run_selection(p)
    _add_run_output(p, formats)
    _add_run_execution(p)
    _add_run_containment(p)
    _add_run_store(p)
    _add_plugin_paths(p)
    p.set_defaults(func=cmd_run)


def _add_run_selection(p) -> None:
    """What ``run`` runs: the suite, its detectors, evaluators, scenarios and seeds."""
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


def _add_run_output(p, formats) -> None:
    """Where ``run`` writes and what it prints."""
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


def _add_run_execution(p) -> None:
    """How ``run`` runs: workers, time limits, held-out draws, failures."""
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


def _add_run_containment(p) -> None:
    """How ``run`` contains its contestants, and their limits."""
    from fdi_bench.sandbox.containment import CHOICES, Limits  # the sandbox loads late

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


def _add_run_store(p) -> None:
    """Where ``run``'s work goes and its records are kept, and its progress bar."""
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
    p.set_defaults(func=cmd_list)

    _add_simulate(sub)
    _add_detect(sub, default)
    formats = ("table", "markdown", "csv", "json")
    _add_run(sub, formats)
    _add_report(sub, formats)

    p = sub.add_parser("cache", help="show or clear the shared record store and kernels")
    p.add_argument("action", choices=("info", "clear"), help="info: where and how big; clear")
    p.set_defaults(func=cmd_cache)

    p = sub.add_parser("check", help="run the conformance checks on a detector or evaluator")
    p.add_argument(
        "detector", help="detector or evaluator: name, name[k=v,...] or package.module:Class"
    )
    p.add_argument("--gyros", action="store_true", help="check on data with rate gyros")
    _add_plugin_paths(p)
    p.set_defaults(func=cmd_check)
    return parser


def _add_simulate(sub) -> None:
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
    p.set_defaults(func=cmd_simulate)


def _add_detect(sub, default) -> None:
    """``detect``, its log's columns those of ``default``, the default plant."""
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
    p.set_defaults(func=cmd_detect)


def _add_report(sub, formats) -> None:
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
    p.set_defaults(func=cmd_report)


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
