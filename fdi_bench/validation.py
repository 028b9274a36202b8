"""One validation helper for numbers, and the phrases every error message shares.

Scenario and suite files, detector parameters and the decision rule all check numbers
with :func:`check_number`; each caller prefixes the file, key or parameter it names.
"""

from __future__ import annotations

import difflib
import math
import os
from typing import Any

__all__ = ["check_number", "did_you_mean", "typename", "show", "cut", "env_limit"]


def typename(v: Any) -> str:
    """``a number``, ``a string``, ... for messages."""
    return {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "a table",
    }.get(type(v), type(v).__name__)


def cut(text: str, width: int = 80) -> str:
    """``text`` (user input echoed in a message) cut to ``width`` characters."""
    return text if len(text) <= width else text[: width - 3] + "..."


def show(v: Any, width: int = 60) -> str:
    """``repr(v)``, cut to ``width`` characters."""
    return cut(repr(v), width)


def env_limit(name: str, default: int) -> int:
    """A limit from the environment variable ``name`` (a positive integer), else
    ``default``."""
    raw = os.environ.get(name, "")
    return int(raw) if raw.isdigit() and int(raw) > 0 else default


def did_you_mean(key: str, allowed) -> str:
    """`` (did you mean 'x'?)`` for the closest allowed name, or an empty string."""
    close = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_number(
    v: Any,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    integer: bool = False,
) -> float | int:
    """``v`` as a finite float (an int with ``integer``) within the bounds.

    Raises
    ------
    ValueError
        Saying what is allowed and what was given, e.g. ``must be >= 0.0, got -1.0``;
        the caller names the key.
    """
    if isinstance(v, bool) or not isinstance(v, int | float):
        kind = "an integer" if integer else "a number"
        raise ValueError(f"must be {kind}, got {typename(v)} {show(v)}")
    if integer and not isinstance(v, int):
        raise ValueError(f"must be an integer, got {v!r}")
    v = int(v) if integer else float(v)
    if not math.isfinite(v):
        raise ValueError(f"must be a finite number, got {v!r}")
    if low is not None and (v <= low if low_open else v < low):
        raise ValueError(f"must be {'>' if low_open else '>='} {low}, got {v!r}")
    if high is not None and v > high:
        raise ValueError(f"must be <= {high}, got {v!r}")
    return v
