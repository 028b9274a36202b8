"""The leaderboard as text: a printed table, Markdown, CSV and JSON."""

from __future__ import annotations

import json
import math

import pandas as pd

from fdi_bench.report.escape import csv_text, md_code, md_text, plain
from fdi_bench.report.findings import (
    baseline_findings,
    discretization_findings,
    target_findings,
)
from fdi_bench.report.headline import format_headline, headline, wrapped
from fdi_bench.report.notes import format_notes, result_notes
from fdi_bench.report.sections import plant_report
from fdi_bench.report.tables import (
    closed_loop_table,
    intermittent_table,
    leaderboard,
    resolve_level,
    suite_budget,
    targets_table,
    tiebreaks,
)
from fdi_bench.score.metrics import METRICS
from fdi_bench.score.results import Results

__all__ = [
    "board_legend",
    "display_frame",
    "format_table",
    "markdown_report",
]


def _ci(v, lo, hi, fmt="{:.2f}") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    s = fmt.format(v)
    if lo is None or hi is None or (isinstance(lo, float) and math.isnan(lo)):
        return s
    return f"{s} [{fmt.format(lo)}, {fmt.format(hi)}]"


def display_frame(board: pd.DataFrame) -> pd.DataFrame:
    """The leaderboard with intervals folded into readable cells, one column per metric."""
    if board.empty:
        return board
    rows = []
    for _, r in board.iterrows():
        row = {
            "group": r["group"],
            "rank": "ref"
            if r["reference"]
            else "-"
            if pd.isna(r["rank"])
            else str(int(r["rank"])),
            "detector": r["detector"],
        }
        for m in METRICS.values():
            lo, hi = (r[f"{m.name}_lo"], r[f"{m.name}_hi"]) if m.interval else (None, None)
            v = r[m.name]
            row[m.label] = _ci(None if v is None or pd.isna(v) else v, lo, hi, m.fmt)
        if "over_budget" in r:
            row["budget"] = "-" if r["reference"] else ("over" if r["over_budget"] else "ok")
        row["runs"] = str(int(r["runs"])) + (
            f" ({int(r['diverged_runs'])} diverged)" if r["diverged_runs"] else ""
        )
        row["status"] = r.get("status", "ok")
        rows.append(row)
    disp = pd.DataFrame(rows)
    if (disp["status"] == "ok").all():
        disp = disp.drop(columns="status")  # the column appears when something failed
    return disp


def _markdown(df: pd.DataFrame, floatfmt: str = "{:.4g}") -> str:
    if df.empty:
        return "(empty)\n"

    def cell(v):
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return "-"
        if isinstance(v, float):
            return floatfmt.format(v)
        return md_text(v)

    head = "| " + " | ".join(map(str, df.columns)) + " |"
    sep = "|" + "|".join("---" for _ in df.columns) + "|"
    body = ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join([head, sep, *body]) + "\n"


def _text(df: pd.DataFrame) -> str:
    if df.empty:
        return "(empty)\n"
    df = df.map(lambda v: plain(v) if isinstance(v, str) else v)  # nothing a terminal acts on
    return df.to_string(index=False, na_rep="-", float_format=lambda v: f"{v:.4g}") + "\n"


def format_table(
    results: Results, fmt: str = "table", sort: str = "detection_rate", level: str | None = None,
    groups: bool = True,
) -> str:  # fmt: skip
    """The leaderboard as ``table``, ``markdown``, ``csv`` or ``json`` text: at the
    suite's false-alarm budget (``level``; the CSV and JSON hold both levels). A ``table``
    is for a terminal: the headline and its notes first, in lines of at most 120
    characters, then (``groups``) the per-group table, whose rows are wider."""
    level = resolve_level(results, level)
    board = leaderboard(results, sort=sort, level=level)
    both = level != "own"  # records with rows at the budget have the own ones too
    if fmt == "csv":
        parts = [board.assign(level=level)]
        if both:
            parts.append(leaderboard(results, sort=sort, level="own").assign(level="own"))
        parts = [p for p in parts if len(p)]
        return csv_text(pd.concat(parts, ignore_index=True)) if parts else "\n"
    if fmt == "json":
        own = leaderboard(results, sort=sort, level="own") if both else pd.DataFrame()
        payload = {
            "meta": results.meta,
            "leaderboard": json.loads(board.to_json(orient="records")),
            "leaderboard_own_level": json.loads(own.to_json(orient="records")),
            **{  # the plant's own tables
                name: json.loads(section.table(results).to_json(orient="records"))
                for name, section in plant_report(results).sections.items()
            },
            "intermittent": json.loads(intermittent_table(results).to_json(orient="records")),
            "closed_loop": json.loads(closed_loop_table(results).to_json(orient="records")),
            "targets": json.loads(targets_table(results).to_json(orient="records")),
        }
        head = headline(results, sort)
        payload["headline"] = json.loads(head.to_json(orient="records")) if len(head) else []
        payload["headline_rule"] = head.attrs.get("rule", "")
        payload["not_ranked"] = head.attrs.get("failed", [])
        own = headline(results, sort, level="own") if both else pd.DataFrame()
        payload["headline_own_level"] = (
            json.loads(own.to_json(orient="records")) if len(own) else []
        )
        return json.dumps(payload, indent=1, default=str) + "\n"
    disp = display_frame(board)
    budget = suite_budget(results)
    if fmt == "markdown":
        return _markdown(disp) + "\n" + board_legend(sort, True, budget, level)
    if fmt == "table":
        head = format_headline(headline(results, sort), sort, terminal=True)
        notes = format_notes(result_notes(results, _records(board)))
        text = head + ("\n" + wrapped(notes.splitlines()) + "\n" if notes else "")
        if groups:
            return text + "\n" + _text(disp) + board_legend(sort, False, budget, level)
        return text + ("\nThe per-group leaderboard and every column of the headline: "
                       "leaderboard.md in the results folder\n(--groups prints the "
                       "groups here).\n")  # fmt: skip
    raise ValueError(f"format must be table, markdown, csv or json, got {fmt!r}")


def _records(board: pd.DataFrame) -> list[dict]:
    return json.loads(board.to_json(orient="records")) if len(board) else []


def board_legend(
    sort: str = "detection_rate", markdown: bool = False, budget: float | None = None,
    level: str = "budget",
) -> str:  # fmt: skip
    """How the per-group table is ranked (at ``level``), and what each column means."""
    tie = [METRICS[m].label for m in tiebreaks(sort)]
    at = (
        f"every row's level set for the suite's false-alarm budget ({budget:g} alarm onsets "
        "of either motor per hour of settled healthy flight, half of it per motor, on the "
        "fault-free calibration flight)"
        if level == "budget" and budget is not None
        else "each row at its own calibration"
    )
    over = (
        f"rows whose false alarms/h interval lies wholly above the budget ({budget:g}/h) are "
        "over budget and ranked after the others; then "
        if budget is not None
        else ""
    )
    at = "" if budget is None else f"{at}; "  # records from before suites had a budget
    lines = [
        f"Rule: {at}within each group, {over}ranked by {METRICS[sort].label} "
        f"({'higher' if METRICS[sort].higher_is_better else 'lower'} first), ties broken by "
        f"{', '.join(tie)} in that order and then by the row's name; `oracle` (its score is "
        "the truth) and `no-alarm` (never alarms) are references (ref), and a detector with "
        "no usable run is listed (-), not ranked.",
    ]
    if markdown:
        lines.append("")
    bullet = "- " if markdown else "  "
    lines += [f"{bullet}{m.label}: {m.description}" for m in METRICS.values() if m.description]
    if budget is not None:
        lines.append(f"{bullet}budget: over when the whole false alarms/h interval lies above "
                     f"the suite's budget of {budget:g} per hour")  # fmt: skip
    lines.append(f"{bullet}runs: evaluation runs of the group (and how many diverged)")
    return "\n".join(lines) + "\n"


def _version(meta: dict) -> str:
    v = meta.get("suite_version")
    return f" version {v}" if v is not None else " (unversioned)"


def markdown_report(results: Results, sort: str = "detection_rate") -> str:
    m = results.meta
    board = json.loads(leaderboard(results, sort=sort).to_json(orient="records"))
    plant = plant_report(results)
    findings = baseline_findings(board, plant.schemes)
    budget = suite_budget(results)
    allowance = m.get("clearing_allowance")
    at_budget = resolve_level(results, None) == "budget" and budget is not None
    lines = [
        f"# fdi-bench leaderboard: suite {md_code(m.get('suite'))}{_version(m)}",
        "",
        f"{m.get('description', '')}",
        "",
        *(_budget_words(budget, allowance) if at_budget else []),
        f"Seeds {m.get('seeds')}; own thresholds: "
        f"{m.get('decision', {}).get('description', '')}; "
        f"calibration seeds {m.get('calibration_seeds')}; settling {m.get('settling')} s; "
        f"per-sample metrics skip {m.get('transition')} s after each fault change. "
        "Intervals are 95 % (Wilson for rates, bootstrap for medians, a negative binomial for "
        "false alarms per hour). `oracle` (score = truth) and `no-alarm` (never alarms) are "
        "references, not ranked.",
        "",
        "`@1 FA/h` columns: each row's decision statistic is swept from 1/100 to 100 times "
        "its calibrated level (confirm and hold windows are not swept); at the lowest level "
        "from which on the group's healthy time holds at most 1 false alarm per hour, the "
        "detection rate and the mean delay of the detected events (bootstrap intervals over "
        "runs). With less than an hour of healthy time in a group, that is the lowest level "
        "with no false alarm left. The curves are in `tradeoff.csv` and `tradeoff.png`.",
        "",
        format_headline(headline(results, sort), sort, markdown=True),
        *([notes, ""] if (notes := format_notes(result_notes(results, board), True)) else []),
        f"## Leaderboard at the false-alarm budget ({budget:g}/h; recalibrated thresholds)"
        if at_budget
        else "## Leaderboard (recalibrated thresholds)",
        "",
        format_table(results, "markdown", sort),
        *(["## Baselines against the paper's schemes", "", findings] if findings else []),
        *(["## Discretization", "", disc] if (disc := discretization_findings(board)) else []),
        *_targets_section(results, board),
        *_plant_sections(results),
        "## Faults that end: clearing and toggling",
        "",
        "At the false-alarm budget. Clearing delay: from the end of the fault until that "
        "motor's alarm falls. Carried: events whose motor's alarm was already on when they "
        "began. Toggles: alarm rises on the faulty motor during the fault (1 is ideal).",
        "",
        _markdown(intermittent_table(results)),
        "## Closed-loop quality (after the first fault, medians over seeds)",
        "",
        _markdown(closed_loop_table(results)),
        *_own_view(results, sort),
        f"{m.get('runs')} evaluation runs, {m.get('calibration_runs')} calibration runs; "
        f"{_footer_time(m)}.",
        "",
    ]
    return "\n".join(lines)


def _plant_sections(results: Results) -> list[str]:
    """The plant's own sections (:mod:`fdi_bench.report.sections`): title, words, table."""
    lines = []
    for section in plant_report(results).sections.values():
        lines += [f"## {section.title}", ""]
        lines += [section.words, ""] if section.words else []
        lines.append(_markdown(section.table(results)))
    return lines


def _budget_words(budget: float, allowance) -> list[str]:
    """The paragraph that says how every row is set to the budget and scored."""
    clearing = (
        f", excused for {allowance:g} s after the fault ends" if allowance is not None else ""
    )
    return [
        f"**Every row is ranked at one false-alarm budget: {budget:g} alarm onsets of either "
        "motor per hour of settled fault-free flight.** Each row's decision statistic (the "
        "suite's rule on |score| as `far`, or its evaluator's) has its level set for half "
        "the budget per motor on the fault-free calibration flight; the false alarms it "
        "then gives are measured on the evaluation runs' healthy flight, and a row whose "
        "interval lies wholly above the budget is marked over budget and ranked after the "
        "others. Alarms are scored as episodes: an event is detected by a rise of its "
        "motor's alarm after its onset (an alarm carried from an earlier event is no "
        "detection), a false alarm is a rise in settled healthy time, and an alarm carried "
        f"out of a fault is its clearing{clearing}. The rows at their own calibration are "
        "the secondary view at the end.",
        "",
    ]


def _own_view(results: Results, sort: str) -> list[str]:
    """The secondary view: the headline with each row at its own calibration."""
    if resolve_level(results, None) == "own":
        return []  # records from before rows had levels: that is the view above
    m = results.meta
    return [
        "## Secondary view: each row at its own calibration",
        "",
        "The decision rule's rows at its own thresholds "
        f"({m.get('decision', {}).get('description', '')}) and each evaluator at its own "
        "target, as the paper calibrates them: not a common false-alarm level, so a faster "
        "row here may have bought its delay with false alarms. Ranked by the same rule.",
        "",
        format_headline(headline(results, sort, level="own"), sort, markdown=True),
    ]


def run_time(m: dict) -> str:
    """A run's wall time in the words of ``meta.json``: each phase of ``phases_s`` by its
    name, then the whole command (``total_wall_s``, with writing and figures)."""
    phases = m.get("phases_s")
    parts = []
    if isinstance(phases, dict) and phases:
        parts += [f"{name} {sec:.1f} s" for name, sec in phases.items()
                  if isinstance(sec, int | float)]  # fmt: skip
    elif isinstance(m.get("wall_time_s"), int | float):  # records from before the phases
        parts.append(f"calibrate, simulate and score {m['wall_time_s']:.1f} s")
    total = m.get("total_wall_s")
    if isinstance(total, int | float):
        parts.append(f"the whole command {total:.1f} s")
    return ", ".join(parts) if parts else "not recorded"


def _footer_time(m: dict) -> str:
    return f"wall time: {run_time(m)}"


def _targets_section(results: Results, board: list[dict]) -> list[str]:
    t = targets_table(results)
    if t.empty:
        return []
    schemes = plant_report(results).schemes
    words = target_findings(board, json.loads(t.to_json(orient="records")), schemes)
    return [
        "## False-alarm targets",
        "",
        "Rows whose evaluator sets its level for a false-alarm rate, per motor (at its own "
        "target): the level was read off the calibration runs (`empirical`: with a "
        "allowed alarms, between the j-th and (j + 1)-th largest excursion for j <= a < "
        "j + 1, so that fresh flight gives the target on average; the calibration runs "
        "themselves then hold about a - 1) or extrapolated from a generalized Pareto tail "
        "fitted to their 40 largest excursions (`gpd`; `tail_rate_lo`/`tail_rate_hi`: the "
        "rate that level gives under the fit, 95 % bootstrap). `calibration_per_hour`: "
        "alarms per motor-hour at that level on the calibration runs themselves; "
        "`achieved_per_hour`: over every "
        "healthy second of the suite's evaluation runs, with a run-level 95 % interval "
        "(`met`: the target is inside it; `below`/`above`: the whole interval is); "
        "`either_per_hour`: alarms of either motor, counted once, per hour.",
        "",
        _markdown(t),
        *([words] if words else []),
    ]
