"""Paths as a results folder records them: never an absolute path of the machine.

A results folder is copied, committed and read on other machines, so the files it holds
name a path relative to the folder that holds it (where the command recorded in it is run
again: ``--out paper`` for the folder ``paper``), and a file of the package's own (a
built-in suite inside site-packages or a checkout) by the package:
``<fdi-bench>/suites/paper.toml``.
"""

from __future__ import annotations

import os
import shlex
from pathlib import Path

from fdi_bench.resources import package_folder

__all__ = ["shown_path", "shown_command", "PACKAGE"]

PACKAGE = "<fdi-bench>"


def shown_path(path: str, folder: str | Path) -> str:
    """``path`` as the results folder ``folder`` records it: relative to ``folder``'s
    parent, or named by the package for the package's own files; a relative path (the
    user's own words) and a name that is no path (``<memory>``) are kept."""
    if not os.path.isabs(path):
        return path
    real = os.path.realpath(path)
    for name in ("scenarios", "detectors", "evaluators"):
        root = os.path.realpath(package_folder(name))
        if os.path.commonpath([real, root]) == root:
            inside = os.path.relpath(real, root)
            return f"{PACKAGE}/{inside}" if name == "scenarios" else f"{PACKAGE}/{name}/{inside}"
    base = os.path.dirname(os.path.abspath(folder))
    return os.path.relpath(os.path.abspath(path), base)


def shown_command(argv: list[str], folder: str | Path) -> str:
    """The command line ``fdi-bench ARGV`` with every absolute path in it (an argument,
    or the value of ``--option=value``) as :func:`shown_path` gives it."""
    words = []
    for word in argv:
        head, eq, value = word.partition("=")
        if eq and head.startswith("--"):
            words.append(f"{head}={shown_path(value, folder)}")
        else:
            words.append(shown_path(word, folder))
    return shlex.join(["fdi-bench", *words])
