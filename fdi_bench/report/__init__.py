"""Results on disk and on screen: records, tables, text and figures.

Reads only what a suite run wrote (:class:`fdi_bench.score.results.Results`); imports
neither numba nor the harness, so re-rendering a folder is quick. A plant's own tables
live in its report module, registered in :mod:`fdi_bench.report.sections`.
"""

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
