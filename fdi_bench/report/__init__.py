"""Results on disk and on screen: records, tables, text and figures.

Reads only what a suite run wrote (:class:`fdi_bench.score.results.Results`); imports
neither numba nor the harness, so re-rendering a folder is quick. A plant's own tables
live in its report module (:mod:`fdi_bench.report.sections`); the default plant's public
names are also found here, as before plants had their own (``fdi_bench.report.kf_table``).
"""

from typing import Any

from fdi_bench.report.records import RecordsError, load_results, save_results
from fdi_bench.report.render import render
from fdi_bench.report.tables import closed_loop_table, intermittent_table, leaderboard
from fdi_bench.report.text import display_frame, format_table, markdown_report

__all__ = [
    "RecordsError",
    "closed_loop_table",
    "display_frame",
    "format_table",
    "intermittent_table",
    "leaderboard",
    "load_results",
    "markdown_report",
    "render",
    "save_results",
]


def __getattr__(name: str) -> Any:
    """A public name of the default plant's report module (loaded on first use)."""
    import importlib

    from fdi_bench.sim.plant import get_plant

    module = get_plant().report
    if module and not name.startswith("_"):
        found = importlib.import_module(module)
        if name in getattr(found, "__all__", ()):
            return getattr(found, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
