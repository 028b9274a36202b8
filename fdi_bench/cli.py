"""The ``fdi-bench`` command line."""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence

import numpy as np

__all__ = ["main"]


class UsageError(Exception):
    """A mistake in what the user asked for: reported in one line, exit status 2."""


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {value}")
    return value


def _check_out(path: str | None, flag: str) -> None:
    from fdi_bench.storage import check_writable

    if path is None:
        return
    why = check_writable(path)
    if why:
        raise UsageError(f"{flag} {path}: cannot write there ({why})")


def _cmd_list(args) -> int:
    from fdi_bench.scenario import ScenarioError, list_scenarios, load_scenario

    print("scenarios:")
    for sid in list_scenarios():
        try:
            desc = load_scenario(sid).description
        except ScenarioError as exc:
            desc = f"INVALID: {exc}"
        print(f"  {sid:22s} {desc}")
    return 0


def _phase_label(flags) -> str:
    names = [m for m, on in zip(("front", "back"), flags, strict=True) if on]
    return "+".join(names) if names else "no fault"


def _cmd_simulate(args) -> int:
    from fdi_bench.scenario import load_scenario
    from fdi_bench.simulation import simulate

    _check_out(args.out, "--out")
    _check_out(args.plot, "--plot")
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
    tail = trace.time >= max(0.0, trace.time[-1] - 10.0) if len(trace) else slice(0)
    ang = np.degrees(trace.states[tail, :3])
    print(
        "settled angles, last 10 s [deg]:  "
        + "   ".join(
            f"{n} mean {ang[:, i].mean():+.3f} max|.| {np.abs(ang[:, i]).max():.3f}"
            for i, n in enumerate(("eps", "rho", "theta"))
        )
    )
    print(f"{'phase':>20s} {'fault':>12s} {'mean V_f':>9s} {'mean V_b':>9s}")
    for t0, t1, flags in trace.phases():
        w = trace.window(t0, t1)
        v = trace.inputs[w]
        print(
            f"{t0:9.2f} - {t1:7.2f} s {_phase_label(flags):>12s} "
            f"{v[:, 0].mean():+9.3f} {v[:, 1].mean():+9.3f}"
        )
    rtf = span / wall if wall > 0 else math.inf
    print(
        f"wall time {wall:.3f} s (closed-loop kernel {trace.wall_time:.3f} s), "
        f"real-time factor {rtf:.0f}x"
    )
    if args.out:
        from fdi_bench.storage import write_frame_csv

        write_frame_csv(args.out, trace.to_frame())
        print(f"wrote {args.out}")
    if args.plot:
        from fdi_bench.figures import plot_trace

        plot_trace(trace, args.plot)
        print(f"wrote {args.plot}")
    return 1 if trace.diverged and args.strict else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fdi-bench",
        description="Fault detection and isolation benchmark on the 3-DoF helicopter "
        "(Perez-Ventura et al., 2020).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("list", help="list scenarios")
    p.set_defaults(func=_cmd_list)

    p = sub.add_parser("simulate", help="simulate one scenario and summarize it")
    p.add_argument("scenario", help="scenario id (see 'fdi-bench list') or path to a TOML file")
    p.add_argument("--seed", type=_seed, default=0, help="noise seed (default 0)")
    p.add_argument("--out", metavar="FILE.csv", help="write the whole trace as CSV")
    p.add_argument("--plot", metavar="FILE.png", help="plot angles and voltages")
    p.add_argument("--strict", action="store_true", help="exit 1 if the run diverged")
    p.set_defaults(func=_cmd_simulate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fdi-bench``; returns the exit status."""
    from fdi_bench.scenario import ScenarioError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UsageError, ScenarioError) as exc:
        print(f"fdi-bench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fdi-bench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
