"""The results page: ``DIR/index.html``, one self-contained page per results folder.

Rendered with Jinja2 from ``templates/index.html.j2`` (every value escaped), tables by
pandas: the run (command, versions, settings), the headline, the notes, the per-group
leaderboard with its legend, the other tables, every figure in the folder with a caption,
and links to the record files. It needs nothing outside the folder (no script, no style
sheet from elsewhere); the figures are the folder's own PNG files, so the page is complete
once they are drawn (``fdi-bench report DIR`` draws what a run skipped).
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from fdi_bench.bench.metrics import METRICS
from fdi_bench.bench.results import Results
from fdi_bench.report.figures import _safe
from fdi_bench.report.headline import (
    COLUMN_NOTES,
    headline,
    headline_frame,
    headline_rule,
    headline_title,
)
from fdi_bench.report.notes import result_notes
from fdi_bench.report.tables import (
    closed_loop_table,
    intermittent_table,
    kf_table,
    leaderboard,
    resolve_level,
    suite_budget,
    targets_table,
)
from fdi_bench.report.text import board_legend, display_frame, run_time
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


def figure_caption(name: str, cases: dict[str, str]) -> str:
    """A caption for a figure file of a results folder."""
    stem = name.removesuffix(".png")
    for prefix, what in (
        ("residuals_", "Residuals of every detector with their thresholds"),
        ("closed_loop_", "Closed-loop angles and voltages"),
    ):
        if stem.startswith(prefix):
            case = cases.get(stem.removeprefix(prefix), stem.removeprefix(prefix))
            return f"{what}, case {case} (faults shaded)"
    return {
        "roc": "ROC curves of |score|, one panel per case",
        "tradeoff": "Mean detection delay against false alarms per hour, each row's level swept",
        "kf_sweep": "Fault-free residual offset and time in alarm against K_f model / K_f true",
        "delay_vs_size": "Median detection delay against the fault size",
        "sampling": "Estimate noise and detection delay against the sample period",
    }.get(stem, stem)


def _order(name: str) -> tuple:
    head = ("roc", "tradeoff", "delay_vs_size", "kf_sweep", "sampling")
    stem = name.removesuffix(".png")
    if stem in head:
        return (0, head.index(stem), "")
    return (1 if stem.startswith("residuals_") else 2, 0, stem)


def _table(df: pd.DataFrame) -> str:
    from markupsafe import Markup

    if df is None or df.empty:
        return Markup("<p>(none)</p>")
    return Markup(df.to_html(index=False, na_rep="-", escape=True, border=0,
                             float_format=lambda v: f"{v:.4g}"))  # fmt: skip


def _facts(meta: dict) -> list[tuple[str, str]]:
    dec = meta.get("decision") or {}
    versions = meta.get("versions") or {}
    facts = [
        ("command", meta.get("command") or "not recorded"),
        ("suite", f"{meta.get('suite')} (version {meta.get('suite_version', 'none')}), "
                  f"from {meta.get('source', '?')}"),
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


def write_html(results: Results, out: str | Path, sort: str = "detection_rate") -> Path:
    """Write ``out/index.html`` from the records and the PNG files already in ``out``."""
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
    figures = [
        {"file": p.name, "caption": figure_caption(p.name, cases)}
        for p in sorted(out.glob("*.png"), key=lambda p: _order(p.name))
    ]
    files = [{"file": f, "what": w} for f, w in RECORD_FILES.items() if (out / f).is_file()]
    version = meta.get("suite_version")
    page = env.get_template("index.html.j2").render(
        suite_label=f"{results.suite}" + (f" v{version}" if version is not None else ""),
        description=meta.get("description", ""),
        incomplete=meta.get("incomplete"),  # the run writing the folder has not finished
        run_facts=_facts(meta),
        headline_title=headline_title(head),
        headline_table=_table(headline_frame(head, sort) if len(head) else head),
        headline_rule=head.attrs.get("rule", headline_rule(sort)),
        headline_notes=list(COLUMN_NOTES.items()),
        not_ranked=head.attrs.get("failed", []),
        notes=result_notes(results, board_records),
        board_table=_table(display_frame(board)),
        board_rule=legend_lines[0] if legend_lines else "",
        board_notes=[(m.label, m.description) for m in METRICS.values() if m.description],
        more_tables=[
            ("K_f uncertainty (fault-free runs)", _table(kf_table(results))),
            ("Faults that end: clearing and toggling", _table(intermittent_table(results))),
            ("Closed-loop quality", _table(closed_loop_table(results))),
            ("False-alarm targets", _table(targets_table(results))),
        ],
        figures=figures,
        files=files,
        folder=str(out),
    )
    path = out / "index.html"
    write_text(path, page)
    return path
