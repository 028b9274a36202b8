"""The results page: ``DIR/index.html``, one self-contained page per results folder.

Rendered with Jinja2 from ``templates/index.html.j2`` (every value escaped), tables by
pandas: the run (command, versions, settings), the headline, the notes, the per-group
leaderboard with its legend, the other tables, every figure in the folder with a caption,
and links to the record files. It needs nothing outside the folder (no script, no style
sheet from elsewhere); the figures are the folder's own PNG files, so the page is complete
once they are drawn (``fdi-bench report DIR`` draws what a run skipped).
"""

from __future__ import annotations

import contextlib
import json
import shlex
from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from fdi_bench.report.figure_registry import figure_caption, page_order, per_case_prefix
from fdi_bench.report.figures import _safe  # and, at import, the built-in figures registered
from fdi_bench.report.headline import (
    column_notes,
    headline,
    headline_frame,
    headline_rule,
    headline_title,
)
from fdi_bench.report.notes import result_notes
from fdi_bench.report.paths import PACKAGE, shown_command, shown_path
from fdi_bench.report.sections import plant_report
from fdi_bench.report.tables import (
    closed_loop_table,
    intermittent_table,
    leaderboard,
    resolve_level,
    suite_budget,
    targets_table,
)
from fdi_bench.report.text import board_legend, display_frame, run_time
from fdi_bench.report.thumbnails import thumbnail
from fdi_bench.score.metrics import METRICS
from fdi_bench.score.results import Results
from fdi_bench.storage import write_text

__all__ = ["write_html", "figure_caption", "record_counts", "RECORD_FILES"]

# The files of a results folder the page links to, with what each holds.
RECORD_FILES = {
    "leaderboard.md": "this page's tables as Markdown",
    "leaderboard.csv": "the per-group leaderboard",
    "leaderboard.json": "every table, the headline and the run's metadata",
    "runs.csv": "one record per detector x case x seed x calibration",
    "runs.json": "the same records",
    "events.csv": "one record per fault event: delay, isolation, clearing, toggles",
    "events.json": "the same records",
    "thresholds.csv": "the calibrated thresholds",
    "closed_loop.csv": "closed-loop quality per case and seed",
    "curves.json": "each run's trade-off curve (threshold swept)",
    "tradeoff.csv": "the pooled trade-off curves",
    "meta.json": "the run's settings, versions and timing",
}


# A table of more rows than this is folded (<details>) until the reader opens it.
OPEN_ROWS = 25


def _table(df: pd.DataFrame) -> str:
    from markupsafe import Markup

    if df is None or df.empty:
        return Markup("<p>(none)</p>")
    return Markup(df.to_html(index=False, na_rep="-", escape=True, border=0,
                             float_format=lambda v: f"{v:.4g}"))  # fmt: skip


def _facts(meta: dict, out: Path) -> list[tuple[str, str]]:
    dec = meta.get("decision") or {}
    versions = meta.get("versions") or {}
    command = meta.get("command") or "not recorded"
    with contextlib.suppress(ValueError):  # a folder written before paths were portable
        words = shlex.split(command)
        if words[:1] == ["fdi-bench"]:
            command = shown_command(words[1:], out)
    source = shown_path(str(meta.get("source", "?")), out)
    facts = [
        ("command", command),
        ("suite", f"{meta.get('suite')} (version {meta.get('suite_version', 'none')}), "
                  f"from {source}"),
        ("fdi-bench", str(meta.get("version", "?"))),
        ("versions", ", ".join(f"{k} {v}" for k, v in versions.items()) or "not recorded"),
        ("seeds", f"evaluation {meta.get('seeds')}; calibration {meta.get('calibration_seeds')}"),
        ("decision rule", str(dec.get("description", ""))),
        ("settling, transition", f"{meta.get('settling')} s, {meta.get('transition')} s"),
        ("draw", str(meta.get("draw", "public"))),
        ("contestants' sandbox", str(meta.get("sandbox_description", "not recorded"))),
        ("time limit", _limit(meta)),
        ("records", record_counts(meta)),
        ("time", _time(meta)),
    ]  # fmt: skip
    return facts


def _limit(meta: dict) -> str:
    if "timeout_s" not in meta:
        return "not recorded"
    limit = meta["timeout_s"]
    return "none" if limit is None else f"{limit:g} s per record or streamed piece"


def record_counts(meta: dict) -> str:
    """How a run's records came about: computed, cached, shared, failed."""
    shared = meta.get("records_shared", 0)
    return (
        f"{meta.get('records_computed', '?')} computed, {meta.get('records_cached', '?')} cached, "
        + (f"{shared} shared by cases of the same content, " if shared else "")
        + f"{meta.get('records_failed', '?')} failed"
    )


def _time(meta: dict) -> str:
    jobs = meta.get("jobs")
    return run_time(meta) + (f", on {jobs} job(s)" if jobs else "")


def _figures(
    out: Path, cases: dict[str, str], cache: bool, plant: Mapping[str, str] | None = None
) -> tuple[list, list]:
    """The folder's figures: the summary ones, shown whole, and the per-case ones, a
    thumbnail each (made now), by case; ``plant``: the plant's figures' captions."""
    store = None
    if cache:
        from fdi_bench.resources import cache_dir

        store = cache_dir() / "figures" / "thumbs"
    summary, per_case = [], {}
    own = tuple(plant or {})
    for p in sorted(out.glob("*.png"), key=lambda p: page_order(p.name, own)):
        caption = figure_caption(p.name, cases, plant)
        stem = p.name.removesuffix(".png")
        figure = per_case_prefix(stem) if stem not in own else None
        if figure is None:
            summary.append({"file": p.name, "caption": caption, "anchor": f"figure-{stem}"})
            continue
        key = stem.removeprefix(f"{figure.name}_")
        thumb = thumbnail(out, p.name, store)
        entry = per_case.setdefault(key, {"case": cases.get(key, key), "files": []})
        entry["files"].append({"file": p.name, "caption": caption, "thumb": thumb})
    return summary, list(per_case.values())


def write_html(
    results: Results, out: str | Path, sort: str = "detection_rate", cache: bool = True
) -> Path:
    """Write ``out/index.html`` from the records and the PNG files already in ``out``;
    the per-case figures' thumbnails are made into ``out/thumbs/`` (and kept in the user
    cache's figure store unless ``cache`` is False)."""
    from jinja2 import Environment, PackageLoader, select_autoescape

    out = Path(out)
    env = Environment(
        loader=PackageLoader("fdi_bench.report", "templates"),
        autoescape=select_autoescape(["html", "j2"]),
        keep_trailing_newline=True,
    )
    meta = results.meta
    head = headline(results, sort)
    board = leaderboard(results, sort=sort)
    board_records = json.loads(board.to_json(orient="records")) if len(board) else []
    level = resolve_level(results, None)
    legend_lines = board_legend(sort, False, suite_budget(results), level).splitlines()
    cases = {}
    for r in results.runs:
        cases.setdefault(_safe(r["case"]), r["case"])
    plant = plant_report(results)
    summary, per_case = _figures(out, cases, cache, plant.captions)  # thumbnails made here
    files = [{"file": f, "what": w} for f, w in RECORD_FILES.items() if (out / f).is_file()]
    version = meta.get("suite_version")
    more = [
        {"anchor": anchor, "title": title, "table": _table(frame), "rows": len(frame)}
        for anchor, title, frame in (
            *((s.name, s.title, s.table(results)) for s in plant.sections.values()),
            ("intermittent", "Faults that end: clearing and toggling",
             intermittent_table(results)),
            ("closed-loop", "Closed-loop quality", closed_loop_table(results)),
            ("targets", "False-alarm targets", targets_table(results)),
        )
    ]  # fmt: skip
    notes = result_notes(results, board_records)
    contents = [("run", "The run"), ("headline", "Headline")]
    contents += [("notes", "Notes on the results")] if notes else []
    contents += [("leaderboard", "Leaderboard per group")]
    contents += [(t["anchor"], t["title"]) for t in more]
    contents += [(f["anchor"], f["caption"].split(",")[0]) for f in summary]
    contents += [("cases", "Per case: residuals and closed loop")] if per_case else []
    contents += [("files", "Files")]
    page = env.get_template("index.html.j2").render(
        suite_label=f"{results.suite}" + (f" v{version}" if version is not None else ""),
        description=meta.get("description", ""),
        incomplete=meta.get("incomplete"),  # the run writing the folder has not finished
        contents=contents,
        run_facts=_facts(meta, out),
        package=PACKAGE,
        headline_title=headline_title(head),
        headline_table=_table(headline_frame(head, sort) if len(head) else head),
        headline_rule=head.attrs.get("rule", headline_rule(sort)),
        headline_notes=list(column_notes(sort).items()),
        not_ranked=head.attrs.get("failed", []),
        notes=notes,
        board_table=_table(display_frame(board)),
        board_rows=len(board),
        open_rows=OPEN_ROWS,
        board_rule=legend_lines[0] if legend_lines else "",
        board_notes=[(m.label, m.description) for m in METRICS.values() if m.description],
        more_tables=more,
        summary_figures=summary,
        case_figures=per_case,
        files=files,
        folder=out.name,
    )
    path = out / "index.html"
    write_text(path, page)
    return path
