"""Argument types of the ``fdi-bench`` command line: each refuses a bad value in one line;
the user's mistakes (:class:`UsageError`) and the checks of the paths it names."""

from __future__ import annotations

import argparse
import math

from fdi_bench.validation import cut

__all__ = [
    "UsageError",
    "check_named",
    "check_out",
    "check_out_dir",
    "Parser",
    "seed",
    "csv_list",
    "positive",
    "seconds",
    "settling",
    "timeout",
    "seed_count",
    "job_count",
]

MAX_SECONDS = 1e6  # --timeout: about 11.6 days


def seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be a non-negative integer, got {text[:80]!r}"
        ) from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {value}")
    return value


def _top_level_split(text: str) -> list[str]:
    """Split at commas outside brackets and quotes: ``a[x=[1,2]],b`` is two items."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[({":
            depth += 1
        elif ch in "])}":
            depth = max(depth - 1, 0)
        elif ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return parts


def csv_list(text: str) -> list[str]:
    items = [x.strip() for x in _top_level_split(text) if x.strip()]
    if not items:
        raise argparse.ArgumentTypeError("must be a comma-separated list, e.g. A,B")
    return items


def positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be a whole number >= 1, got {text[:80]!r}"
        ) from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {value}")
    return value


def seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be a number of seconds > 0, got {text!r}"
        ) from None
    if not (value > 0 and value <= MAX_SECONDS):
        raise argparse.ArgumentTypeError(
            f"must be a number of seconds in (0, {MAX_SECONDS:g}], got {text[:80]!r}"
        )
    return value


def settling(text: str) -> float:
    """Seconds from a log's start to skip (a transient): a number in [0, MAX_SECONDS]."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (0 <= value <= MAX_SECONDS):
        raise argparse.ArgumentTypeError(
            f"must be a number of seconds in [0, {MAX_SECONDS:g}], got {text[:80]!r}"
        )
    return value


def timeout(text: str) -> float | str | None:
    """``--timeout``: seconds, ``none`` (no limit) or ``real-time`` (the default)."""
    word = text.strip().lower()
    if word == "none":
        return None
    if word == "real-time":
        return "real-time"
    try:
        float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be seconds > 0, 'none' or 'real-time', got {text[:80]!r}"
        ) from None
    return seconds(text)


def seed_count(text: str) -> int:
    from fdi_bench.bench.suite import MAX_SEEDS

    value = positive(text)
    if value > MAX_SEEDS:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_SEEDS}, got {value}")
    return value


def job_count(text: str) -> int:
    from fdi_bench.scale.executors import default_jobs

    value = positive(text)
    cores = default_jobs()
    if value > 4 * cores:
        raise argparse.ArgumentTypeError(
            f"must be at most {4 * cores} (4 x the {cores} cores here), got {value}"
        )
    return value


def limit(unit: str, scale: float, largest: float):
    """A resource limit in ``unit`` (``none`` for no limit), as the integer it counts in
    (bytes, processes, seconds): ``scale`` per unit, at most ``largest`` units."""

    def parse(text: str) -> int | None:
        if text.strip().lower() == "none":
            return None
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be a number of {unit} > 0 or 'none', got {text[:80]!r}"
            ) from None
        if not (0 < value <= largest):
            raise argparse.ArgumentTypeError(
                f"must be a number of {unit} in (0, {largest:g}] or 'none', got {text[:80]!r}"
            )
        return max(1, int(value * scale))

    return parse


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (and the same exit status 2)."""

    _argv: list[str] = []

    def parse_args(self, args=None, namespace=None):
        import sys

        self._argv = list(sys.argv[1:] if args is None else args)
        return super().parse_args(args, namespace)

    def error(self, message: str):
        pairs = zip(self._argv, self._argv[1:], strict=False)
        if message.startswith("argument --held-out: ignored explicit argument") or (
            message.startswith("unrecognized arguments")
            and any(a == "--held-out" and b in message for a, b in pairs)
        ):
            from fdi_bench.bench.held_out import SALT_ON_COMMAND_LINE as message
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


class UsageError(Exception):
    """A mistake in what the user asked for: reported in one line, exit status 2."""


def check_named(path: str, flag: str) -> None:
    """An empty (or blank) path names no file: never the current folder by accident."""
    if not path.strip():
        raise UsageError(f"{flag} {path!r}: an empty path names no file or folder")


def check_out(path: str | None, flag: str) -> None:
    from fdi_bench.storage import check_writable

    if path is None:
        return
    check_named(path, flag)
    why = check_writable(path)
    if why:
        raise UsageError(f"{flag} {cut(str(path))}: cannot write there ({why})")


def check_out_dir(path: str, flag: str = "--out") -> None:
    """Create the folder now, so that a bad one fails before any work."""
    from fdi_bench.storage import check_writable

    check_named(path, flag)
    why = check_writable(path, directory=True)
    if why:
        raise UsageError(f"{flag} {cut(path)}: cannot write there ({why})")
