"""The ``fdi-bench`` commands on one detector, scenario or log: ``list`` (what there is),
``check`` (a contestant's conformance checks), ``simulate`` (one trace) and ``detect`` (a
detector on a measurement log). Heavy modules load inside each command, so that the
command line starts fast."""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Sequence

from fdi_bench.cli_args import UsageError, check_out
from fdi_bench.validation import cut

__all__ = ["cmd_list", "cmd_check", "cmd_simulate", "cmd_detect"]


def cmd_list(args) -> int:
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


def cmd_detect(args) -> int:
    from fdi_bench.evaluate.episodes import episodes_path
    from fdi_bench.sim.plant import get_plant

    check_out(args.out, "--out")
    check_out(args.plot, "--plot")
    try:
        plant = get_plant(args.plant)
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
    check_out(alarms_out, "--out")
    logs = _Logs(args, plant.spec)
    ev = None
    if spec:
        from fdi_bench.evaluate.registry import get_evaluator

        ev = get_evaluator(spec)
    meas = logs.read(args.log)
    k = logs.settled(meas, args.log) if ev is not None else 0
    start = time.perf_counter()
    res, out = logs.scored(meas, args.log)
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
        episodes = _alarm_episodes(logs, ev, healthy, meas, res.scores, k)
        _print_episodes(episodes, alarms_out)
    if args.out:
        from fdi_bench.storage import write_frame_csv

        write_frame_csv(args.out, out)
        print(f"wrote {args.out}")
        if episodes is not None:
            write_frame_csv(alarms_out, episodes)
            print(f"wrote {alarms_out}")
    if args.plot:
        from fdi_bench.report.figures import plot_residuals

        plot_residuals(out, args.plot, title=f"{res.detector}: {args.log}", spec=logs.spec)
        print(f"wrote {args.plot}")
    return 0


class _Logs:
    """``detect``'s logs: each read as the plant's measurements, scored by the detector,
    and where its settled part begins; every mistake a one-line UsageError."""

    def __init__(self, args, spec):
        from fdi_bench.detect.registry import get_detector

        self.args, self.spec = args, spec
        self.det = get_detector(args.detector)

    def read(self, path: str):
        import io

        import pandas as pd

        from fdi_bench.detect.detector import as_measurements
        from fdi_bench.tomlfile import read_text_safely

        try:  # a regular, readable file of bounded size: never a FIFO, folder or device
            data = read_text_safely(path, MAX_LOG_BYTES)
        except ValueError as exc:
            raise UsageError(f"{path}: {exc}") from None
        try:
            frame = pd.read_csv(io.BytesIO(data))
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
            raise UsageError(f"{path}: cannot read it as CSV ({str(exc)[:120]})") from None
        frame.attrs["source"] = path
        return as_measurements(frame, plant=self.args.plant)

    def scored(self, meas, path: str):
        """The detector's result on ``meas`` and its table; NaN or inf is refused."""
        import numpy as np

        try:
            res = self.det.run(meas)
        except ValueError as exc:  # the detector's own parameter checks
            raise UsageError(f"{self.args.detector}: {exc}") from None
        out = res.to_frame()
        bad = ~np.isfinite(out.to_numpy(dtype=np.float64))
        if bad.any():  # never statistics of NaN with exit 0
            k = int(np.flatnonzero(bad.any(axis=1))[0])
            raise UsageError(
                f"{res.detector} on {path}: NaN or inf in its output from t = "
                f"{out['t'].iloc[k]:g} s; check the log's units and values"
            )
        return res, out

    def settled(self, meas, path: str) -> int:
        """The first sample ``--settling`` seconds after the log's start."""
        import numpy as np

        settling = self.args.settling
        k = int(np.searchsorted(meas.t, meas.t[0] + settling - 0.5 * meas.dt))
        if k >= len(meas):
            raise UsageError(
                f"{path}: nothing left after --settling {settling:g} s (it lasts "
                f"{len(meas) * meas.dt:g} s); give a shorter --settling"
            )
        return k


def _alarm_episodes(logs: _Logs, ev, healthy: list[str], meas, scores, k: int):
    """The evaluator calibrated on the settled scores of the ``healthy`` logs, run on the
    log's from sample ``k``: its alarm episodes (and its levels, printed)."""
    from fdi_bench.evaluate.episodes import alarm_episodes

    records = []
    for path in healthy:
        cal = logs.read(path)
        if not math.isclose(cal.dt, meas.dt, rel_tol=1e-6):
            raise UsageError(
                f"--calibrate-on {path}: its sample period ({cal.dt:g} s) is not the "
                f"log's ({meas.dt:g} s)"
            )
        records.append(logs.scored(cal, path)[0].scores[logs.settled(cal, path) :])
    try:
        ev.calibrate(records, meas.dt)
        evaluation = ev.run(scores[k:])
    except ValueError as exc:  # the evaluator's own checks (they name it)
        named = str(exc).startswith(ev.display_name)
        raise UsageError(str(exc) if named else f"{ev.display_name}: {exc}") from None
    episodes = alarm_episodes(meas.t[k:], evaluation.alarms, meas.plant)
    levels = ", ".join(f"{x:.4g}" for x in ev.thresholds_)
    method = ev.calibration_.get("method")
    settling = logs.args.settling
    print(
        f"{ev.display_name}: calibrated on {len(records)} fault-free "
        f"log{'s' if len(records) != 1 else ''} ({ev.calibration_['hours'] * 3600:.4g} s "
        f"after --settling {settling:g} s), levels {levels}" + (f" ({method})" if method else "")
    )
    print(f"alarm episodes from t = {meas.t[k]:g} s on: {len(episodes)}")
    return episodes


def _print_episodes(episodes, alarms_out: str | None, shown: int = 20) -> None:
    """The first ``shown`` alarm episodes, and how many more (and where they all are)."""
    if len(episodes):
        print(f"  {'onset [s]':>12s}  {'end [s]':>12s}  motor")
    for e in episodes.head(shown).itertuples():
        end = "(still on)" if math.isnan(e.end) else f"{e.end:.4f}"
        print(f"  {e.onset:12.4f}  {end:>12s}  {e.motor}")
    if len(episodes) > shown:
        where = f"in {alarms_out}" if alarms_out else "with --out"
        print(f"  ... and {len(episodes) - shown} more (all of them {where})")


def cmd_check(args) -> int:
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


def cmd_simulate(args) -> int:
    import numpy as np

    from fdi_bench.sim.scenario import load_scenario
    from fdi_bench.sim.simulation import simulate

    check_out(args.out, "--out")
    check_out(args.plot, "--plot")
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
