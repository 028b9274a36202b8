"""A results folder's report files written from its records: the leaderboard as Markdown,
CSV and JSON, the trade-off table, the figures and the page."""

from __future__ import annotations

from pathlib import Path

from fdi_bench.report.escape import csv_text
from fdi_bench.report.html import write_html
from fdi_bench.report.records import save_meta
from fdi_bench.report.tables import tradeoff_table
from fdi_bench.report.text import format_table, markdown_report
from fdi_bench.score.results import Results
from fdi_bench.storage import write_text

__all__ = ["render", "finish_page"]


def render(
    results: Results, out: str | Path, sort: str = "detection_rate", figures: bool = True
) -> list[Path]:
    """Write leaderboard.{md,csv,json}, tradeoff.csv, the figures (``figures``) and
    index.html into ``out``."""
    out = Path(out)
    written = []
    for ext, text in (
        ("md", markdown_report(results, sort)),
        ("csv", format_table(results, "csv", sort)),
        ("json", format_table(results, "json", sort)),
    ):
        write_text(out / f"leaderboard.{ext}", text)
        written.append(out / f"leaderboard.{ext}")
    trade = tradeoff_table(results)
    if not trade.empty:
        write_text(out / "tradeoff.csv", csv_text(trade))
        written.append(out / "tradeoff.csv")
    if figures:
        from fdi_bench.report.figures import make_figures  # matplotlib only when drawing

        written += make_figures(results, out)
    written.append(write_html(results, out, sort))
    return written


def finish_page(
    results: Results, out: str | Path, sort: str = "detection_rate", cache: bool = True
) -> None:
    """After the figures: ``meta.json``, ``leaderboard.md``/``.json`` and ``index.html``
    again, with the figures on the page and the command's whole time in the footer
    (``cache``: thumbnails kept in the user cache)."""
    out = Path(out)
    save_meta(results, out)
    write_text(out / "leaderboard.md", markdown_report(results, sort))
    write_text(out / "leaderboard.json", format_table(results, "json", sort))
    write_html(results, out, sort, cache)
