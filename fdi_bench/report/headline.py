"""The headline: one row per entrant over every fault event of the suite, ranked by a
stated rule, with paired differences to the first row and how stable each rank is.

The per-group leaderboard answers "who is best on this kind of fault"; the headline
answers "who is best on this suite", so that a newcomer sees the answer, and how sure it
is, in a dozen lines. Every uncertainty treats the *run* (case and seed) as the unit: the
events of one run share its noise and thresholds and are not independent draws. The
paired differences and the rank stability come from one bootstrap that resamples the
suite's runs with replacement, the same resample for every row, so that two rows are
compared on the same runs.

Every number of a row comes from the metric registry (:mod:`fdi_bench.score.metrics`):
its cells from :meth:`Metric.summarize` over the row's records of the whole suite, the
resampled statistics that rank it from :meth:`Metric.resampled`. The headline ranks on
any registered metric that can be pooled over the suite (:func:`rankable`), in the
direction the metric states.
"""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pandas as pd

from fdi_bench.report.escape import md_code, md_text, plain
from fdi_bench.score.metrics import (
    METRICS,
    number_or_none,
    over_budget,
    poolable_metrics,
    run_clusters,
)
from fdi_bench.score.results import Results
from fdi_bench.validation import did_you_mean

__all__ = [
    "headline",
    "headline_frame",
    "headline_title",
    "format_headline",
    "headline_rule",
    "rankable",
    "check_sort",
    "COLUMN_NOTES",
    "SHOWN",
]

# The metrics whose cells every headline shows (each through the registry), in its
# columns' order, with their columns; a ``--sort`` metric not among them gets a column of
# its own (headed by its label).
SHOWN = {
    "detection_rate": "detection",
    "median_delay_s": "median delay [s]",
    "isolation_accuracy": "isolation",
    "carried_rate": "carried",
    "false_alarms_per_hour": "FA/h",
    "false_alarm_time": "FA time",
    "auc": "AUC",
    "us_per_sample": "us/sample",
    "evaluator_us_per_sample": "eval us/sample",
}


def rankable() -> list[str]:
    """The metrics the headline can rank by: every registered metric that can be pooled
    over the suite (:attr:`fdi_bench.score.metrics.Metric.poolable`), in registration
    order."""
    return poolable_metrics()


def check_sort(sort: str) -> None:
    """ValueError, in one line naming ``--sort`` and the allowed values, unless the
    headline can rank by ``sort``."""
    allowed = rankable()
    if sort in allowed:
        return
    why = "cannot be pooled over the suite" if sort in METRICS else "is no registered metric"
    raise ValueError(
        f"--sort {sort!r} {why}: it must be one of {', '.join(allowed)}"
        + did_you_mean(sort, allowed)
    )


# One line per column of the headline, printed under it and written in leaderboard.md.
COLUMN_NOTES = {
    "detection": "fault events whose motor's alarm rose after their onset and before they "
    "ended (an alarm already on is no detection), of all fault events of the suite (Wilson "
    "95 % interval on the effective number of events: the events of one run are not "
    "independent)",
    "median delay [s]": "median time from fault onset to that rise of the faulty motor's "
    "alarm, over detected events (bootstrap 95 % interval resampling runs)",
    "isolation": "fault events during which the alarm pattern (which motors alarm) was "
    "exactly the true one at some moment",
    "FA/h": "alarm onsets of either motor per hour of settled fault-free flight, pooled "
    "over every run (95 % interval with the run as the unit: a negative binomial's profile "
    "likelihood, Garwood's for a zero count): a rise in healthy time, not an alarm "
    "carried out of a fault",
    "AUC": "area under the ROC curve of |score| against the fault indicator, per motor "
    "and run, averaged over every run and motor where it is defined (as in the group "
    "tables): 1 separates faulty from healthy samples perfectly, 0.5 is chance",
    "carried": "fault events whose motor's alarm was already on when they began (carried "
    "from an earlier event): they count as missed unless that alarm fell and rose again "
    "before the event ended",
    "FA time": "fraction of settled healthy time with the monitor in false alarm (false-"
    "alarm episodes, and alarms carried out of a fault past the suite's clearing allowance)",
    "budget": "over: the whole FA/h interval lies above the suite's false-alarm budget (such "
    "rows are ranked after all others)",
    "us/sample": "median time the detector took per sample (its scores, for every row of it)",
    "eval us/sample": "median time the evaluator took per settled sample, apart from the "
    "detector's (-: the suite's decision rule at its own thresholds, the harness's)",
    "vs #1": "paired difference to the first row, on the same resampled runs (95 % "
    "bootstrap interval), in the ranking metric or, where that is the same on every "
    "resample, in the tie-break; an interval that holds 0 means the two rows are within "
    "noise",
    "rank 95 %": "range of the row's rank over 1000 resamples of the runs",
    "P(rank)": "how often a resample gives the row the rank it has",
}


def headline_rule(sort: str, budget: float | None = None, level: str = "budget") -> str:
    """The ranking rule in words, for a ``--sort`` metric."""
    primary, secondary = _keys(sort)
    p, s = METRICS[primary].label, METRICS[secondary].label
    hp = "higher" if METRICS[primary].higher_is_better else "lower"
    hs = "higher" if METRICS[secondary].higher_is_better else "lower"
    at = (
        "every row's level set for the suite's false-alarm budget; "
        if level == "budget"
        else "each row at its own calibration (not a common false-alarm level); "
    )
    over = (
        f"rows whose FA/h interval lies wholly above the budget ({budget:g} per hour) are "
        "over budget and ranked after every row that is not; then "
        if budget is not None
        else ""
    )
    if budget is None:
        at = ""  # records from before suites had a budget: one view, no common level
    return (
        f"{at}{over}ranked by {p} over every fault event of the suite, {hp} first; equal "
        f"values by {s}, {hs} first, then by the row's name; references and failed "
        "detectors are not ranked"
    )


def _keys(sort: str) -> tuple[str, str]:
    """The ranking metric and the one that breaks its ties."""
    check_sort(sort)
    secondary = "median_delay_s" if sort != "median_delay_s" else "detection_rate"
    return sort, secondary


def headline(
    results: Results,
    sort: str = "detection_rate",
    calibration: str = "recalibrated",
    n_boot: int = 1000,
    seed: int = 0,
    level: str | None = None,
) -> pd.DataFrame:
    """One row per entrant with ok runs at ``level`` (``budget``: every row set to the
    suite's false-alarm budget; ``own``: each row's own calibration; None: the budget
    where the records have it), ranked (references last, unranked).

    ``attrs`` holds ``rule`` (the ranking rule in words), ``failed`` (entrants with no
    usable run, each with its status and reason), ``runs`` (the number of runs
    resampled), ``budget`` and ``level``. ValueError for a ``sort`` the headline cannot
    rank by (:func:`check_sort`).
    """
    from fdi_bench.report.tables import resolve_level

    check_sort(sort)
    level = resolve_level(results, level)
    # the registered metrics themselves: one registered again (another direction, say)
    key = ("headline", sort, calibration, n_boot, seed, level, tuple(METRICS.values()))
    df = results.memoized(key, lambda: _headline(results, sort, calibration, n_boot, seed, level))
    out = df.copy()
    out.attrs = dict(df.attrs)
    return out


def _headline(results, sort, calibration, n_boot, seed, level) -> pd.DataFrame:
    from fdi_bench.report.tables import of_level, suite_budget, with_status

    budget = suite_budget(results)
    attrs = {"rule": headline_rule(sort, budget, level), "budget": budget, "level": level}
    runs = of_level(pd.DataFrame(results.runs), level)
    if runs.empty:
        out = pd.DataFrame()
        out.attrs.update(attrs, failed=[], runs=0)
        return out
    runs = with_status(runs)  # every column a metric reads, None where a record lacks it
    runs = runs[runs["calibration"] == calibration]
    events = of_level(pd.DataFrame(results.events), level)
    if not events.empty:
        events = events[events["calibration"] == calibration]
    curves = pd.DataFrame(results.curves)
    if not curves.empty:
        curves = curves[curves["calibration"] == calibration]
    clusters = run_clusters(runs)
    runs = runs.assign(_cluster=clusters)
    lookup = dict(zip(zip(runs["case"], runs["seed"], strict=True), clusters, strict=True))
    n_cl = int(clusters.max()) + 1 if len(clusters) else 0
    rng = np.random.default_rng(seed)
    weights = np.vstack(
        [np.ones((1, n_cl)), rng.multinomial(n_cl, np.full(n_cl, 1.0 / n_cl), size=n_boot)]
    )
    rows, stats, failed = [], [], []
    for det in dict.fromkeys(runs["detector"]):
        r_all = runs[runs["detector"] == det]
        ok = r_all[r_all["status"] == "ok"]
        bad = r_all[r_all["status"] != "ok"]
        if len(bad):
            failed.append(
                {
                    "detector": det,
                    "status": str(bad["status"].iloc[0]),
                    "reason": str(bad["reason"].iloc[0] or ""),
                    "failed_runs": len(bad),
                    "runs": len(r_all),
                }
            )
        if ok.empty:
            continue
        ok_keys = set(zip(ok["case"], ok["seed"], strict=True))
        ev, cu = (_of_runs(t, det, ok_keys, lookup) for t in (events, curves))
        row, stat = _entrant(det, ok, {"runs": ok, "events": ev, "curves": cu}, sort, weights)
        row["over_budget"] = over_budget(row["false_alarms_per_hour_lo"], budget)
        rows.append(row)
        stats.append(stat)
    if not rows:
        out = pd.DataFrame()
        out.attrs.update(attrs, failed=failed, runs=n_cl)
        return out
    df = _rank(pd.DataFrame(rows), stats, sort)
    df.attrs.update(attrs, failed=failed, runs=n_cl)
    return df


def _of_runs(rows: pd.DataFrame, det, ok_keys: set, lookup: dict) -> pd.DataFrame:
    """The records of ``rows`` (events or curves) of the entrant ``det`` on its ok runs,
    each with its run's index in the resampling (``_run``)."""
    if rows.empty:
        return rows.assign(_run=np.zeros(0, dtype=int))
    rows = rows[rows["detector"] == det]
    keys = list(zip(rows["case"], rows["seed"], strict=True))
    rows = rows[np.array([k in ok_keys for k in keys], dtype=bool)]
    runs = [lookup[k] for k in keys if k in ok_keys]
    return rows.assign(_run=np.asarray(runs, dtype=int))


def _interval(cell, name: str) -> dict:
    return {name: cell[0], f"{name}_lo": cell[1], f"{name}_hi": cell[2]}


def _entrant(det, ok: pd.DataFrame, rows: dict[str, pd.DataFrame], sort: str, weights):
    """The row's cells, each the registered metric's over the row's records of the
    suite, and the resampled statistics (rows of ``weights``) of the metrics it is
    ranked by."""

    def cell(name: str):
        m = METRICS[name]
        return m.summarize(rows["runs"], rows["events"], rows["curves"])

    def resampled(name: str):
        m = METRICS[name]
        records = rows[m.source]
        return m.resampled(records, records["_cluster" if m.source == "runs" else "_run"],
                           weights)  # fmt: skip

    carried = cell("carried_rate")
    events = len(rows["events"])
    row = {
        "detector": det,
        "reference": bool(ok["reference"].iloc[0]) if "reference" in ok else False,
        **_interval(cell("detection_rate"), "detection_rate"),
        **_interval(cell("median_delay_s"), "median_delay_s"),
        **_interval(cell("isolation_accuracy"), "isolation_accuracy"),
        **_interval(cell("false_alarms_per_hour"), "false_alarms_per_hour"),
        "false_alarm_time": cell("false_alarm_time")[0],
        # the carried events' count: their rate of the events, times the events
        "carried": int(round(carried[0] * carried[3])) if carried[0] is not None else 0,
        "auc": cell("auc")[0],
        "us_per_sample": cell("us_per_sample")[0],
        "evaluator_us_per_sample": cell("evaluator_us_per_sample")[0],
    }
    if sort not in SHOWN:  # the ranking metric's own column
        value = cell(sort)
        row.update(_interval(value, sort) if METRICS[sort].interval else {sort: value[0]})
    row.update(events=int(events), runs=int(len(ok)))
    primary, secondary = _keys(sort)
    with np.errstate(invalid="ignore", divide="ignore"):
        stat = {name: resampled(name) for name in (primary, secondary)}
    return row, stat


def _order_keys(values: np.ndarray, higher_is_better: bool) -> np.ndarray:
    k = -values if higher_is_better else values.copy()
    k[~np.isfinite(k)] = np.inf  # missing last
    return k


def _rank(df: pd.DataFrame, stats: list[dict], sort: str) -> pd.DataFrame:
    """``df`` with ranks, rank stability and paired differences to the first row, ranked
    rows first in rank order, references after them."""
    primary, secondary = _keys(sort)
    extra = {c: [None] * len(df) for c in ("rank", "rank_lo", "rank_hi", "rank_p")}
    for name in ("diff", "diff2"):
        for suffix in ("", "_lo", "_hi"):
            extra[name + suffix] = [None] * len(df)
    idx = np.flatnonzero(~df["reference"].to_numpy(dtype=bool))
    if idx.size:
        p = np.column_stack([stats[i][primary] for i in idx])  # (1 + resamples, rows)
        s = np.column_stack([stats[i][secondary] for i in idx])
        k1 = _order_keys(p, METRICS[primary].higher_is_better)
        k2 = _order_keys(s, METRICS[secondary].higher_is_better)
        # Over budget first in the key (after the others), the name last: no tie is left
        # to the order the rows came in.
        over = df["over_budget"].to_numpy(dtype=bool)[idx] if "over_budget" in df else (
            np.zeros(idx.size, dtype=bool))  # fmt: skip
        names = np.unique(df["detector"].to_numpy(dtype=str)[idx], return_inverse=True)[1]
        ranks = np.empty(p.shape, dtype=int)
        for b in range(p.shape[0]):
            ranks[b, np.lexsort((names, k2[b], k1[b], over))] = np.arange(1, idx.size + 1)
        observed, boot = ranks[0], ranks[1:]
        best = int(np.argmin(observed))
        for j, i in enumerate(idx):
            extra["rank"][i] = int(observed[j])
            extra["rank_lo"][i] = int(np.quantile(boot[:, j], 0.025, method="lower"))
            extra["rank_hi"][i] = int(np.quantile(boot[:, j], 0.975, method="higher"))
            extra["rank_p"][i] = float(np.mean(boot[:, j] == observed[j]))
            for name, m in (("diff", p), ("diff2", s)):
                d = m[:, j] - m[:, best]
                rest = d[1:][np.isfinite(d[1:])]
                extra[name][i] = float(d[0]) if math.isfinite(d[0]) else None
                if rest.size:
                    extra[name + "_lo"][i] = float(np.quantile(rest, 0.025))
                    extra[name + "_hi"][i] = float(np.quantile(rest, 0.975))
    out = df.assign(**extra)
    order = sorted(range(len(out)), key=lambda i: (out["rank"].iloc[i] is None,
                                                   out["rank"].iloc[i] or 0))  # fmt: skip
    return out.iloc[order].reset_index(drop=True)


def _num(v, fmt: str) -> str:
    v = number_or_none(v)
    return "-" if v is None else fmt.format(v)


def _cell(row, name: str, fmt: str) -> str:
    v = number_or_none(row.get(name))
    if v is None:
        return "-"
    lo, hi = number_or_none(row.get(f"{name}_lo")), number_or_none(row.get(f"{name}_hi"))
    if lo is None or hi is None:
        return fmt.format(v)
    return f"{fmt.format(v)} [{fmt.format(lo)},{fmt.format(hi)}]"


def _versus(row, primary: str, secondary: str) -> str:
    """The paired difference to the first row that decides the order: the ranking
    metric's, or the tie-break's where the ranking metric cannot tell the rows apart."""
    if number_or_none(row.get("rank")) == 1:
        return "(first)"
    for name, metric in (("diff", primary), ("diff2", secondary)):
        v = number_or_none(row.get(name))
        lo, hi = number_or_none(row.get(f"{name}_lo")), number_or_none(row.get(f"{name}_hi"))
        if v is None:
            continue
        if name == "diff" and v == 0 and lo == 0 and hi == 0:
            continue  # the ranking metric is the same on every resample: the tie-break decides
        signed = METRICS[metric].fmt.replace("{:", "{:+", 1)  # the metric's format, signed
        short = SHORT.get(metric, METRICS[metric].label)
        if lo is None or hi is None:
            return f"{short} {signed.format(v)}"
        return f"{short} {signed.format(v)} [{signed.format(lo)},{signed.format(hi)}]"
    return "-"


# How the "vs #1" cell names a metric (else by its label).
SHORT = {
    "detection_rate": "detection",
    "median_delay_s": "delay",
    "isolation_accuracy": "isolation",
    "false_alarms_per_hour": "FA/h",
    "auc": "AUC",
}


def headline_frame(df: pd.DataFrame, sort: str = "detection_rate") -> pd.DataFrame:
    """The headline as printed: one text cell per column, intervals folded in."""
    primary, secondary = _keys(sort)
    table = []
    for _, row in df.iterrows():
        ranked = number_or_none(row["rank"]) is not None
        table.append(
            {
                "rank": str(int(row["rank"])) if ranked else "ref",
                "detector": row["detector"],
                "detection": _cell(row, "detection_rate", "{:.2f}"),
                "median delay [s]": _cell(row, "median_delay_s", "{:.3f}"),
                "isolation": _num(row["isolation_accuracy"], "{:.2f}"),
                "carried": str(int(row.get("carried", 0) or 0)),
                "FA/h": _cell(row, "false_alarms_per_hour", "{:.3g}"),
                "FA time": _num(row.get("false_alarm_time"), "{:.3f}"),
                "budget": ("over" if row.get("over_budget") else "ok") if ranked else "-",
                "AUC": _num(row["auc"], "{:.3f}"),
                "us/sample": _num(row["us_per_sample"], "{:.3f}"),
                "eval us/sample": _num(row.get("evaluator_us_per_sample"), "{:.3f}"),
                **_sort_cell(row, sort),
                "vs #1": _versus(row, primary, secondary) if ranked else "-",
                "rank 95 %": f"{int(row['rank_lo'])}-{int(row['rank_hi'])}" if ranked else "-",
                "P(rank)": f"{row['rank_p']:.2f}" if ranked else "-",
            }
        )
    return pd.DataFrame(table)


def _sort_cell(row, sort: str) -> dict[str, str]:
    """The cell of a ranking metric that has no column of its own in :data:`SHOWN`."""
    if sort in SHOWN:
        return {}
    m = METRICS[sort]
    return {m.label: _cell(row, sort, m.fmt) if m.interval else _num(row.get(sort), m.fmt)}


def column_notes(sort: str = "detection_rate") -> dict[str, str]:
    """One line per column of the headline ranked by ``sort``: :data:`COLUMN_NOTES`, and
    the ranking metric's description where it has a column of its own."""
    if sort in SHOWN:
        return dict(COLUMN_NOTES)
    m = METRICS[sort]
    notes = {k: v for k, v in COLUMN_NOTES.items() if k not in ("vs #1", "rank 95 %", "P(rank)")}
    notes[m.label] = m.description or f"the registered metric {sort}, over the whole suite"
    return notes | {k: COLUMN_NOTES[k] for k in ("vs #1", "rank 95 %", "P(rank)")}


def headline_title(df: pd.DataFrame) -> str:
    """What the headline pools, at which level: how many fault events of how many runs."""
    events = int(df["events"].max()) if "events" in df and len(df) else 0
    runs = df.attrs.get("runs", 0)
    budget = df.attrs.get("budget")
    at = ""
    if budget is not None:
        at = (
            f" at the false-alarm budget of {budget:g} per hour"
            if df.attrs.get("level", "budget") == "budget"
            else " at each row's own calibration (secondary view)"
        )
    return f"Headline{at}: every fault event of the suite ({events} events, {runs} runs)"


# The headline's columns on a terminal (lines of at most TERMINAL_WIDTH characters: the
# default suite's fit), an over-budget row's FA/h followed by "over"; the others are in
# leaderboard.md.
TERMINAL_COLUMNS = ("rank", "detector", "detection", "median delay [s]", "isolation", "FA/h")
TERMINAL_WIDTH = 120


def format_headline(df: pd.DataFrame, sort: str = "detection_rate", markdown: bool = False,
                    terminal: bool = False) -> str:  # fmt: skip
    """The headline as a text table (or markdown), with its rule, column notes and the
    failed detectors under it. ``terminal``: the columns of :data:`TERMINAL_COLUMNS`,
    the text wrapped at :data:`TERMINAL_WIDTH` (the rest is in leaderboard.md)."""
    if df.empty and not df.attrs.get("failed"):
        return ""
    frame = headline_frame(df, sort)
    if terminal and len(frame):
        over = frame["budget"].eq("over").map({True: " over", False: ""})
        own = SHOWN.get(sort, METRICS[sort].label)  # the ranking metric's column
        shown = [*TERMINAL_COLUMNS, *([own] if own not in TERMINAL_COLUMNS else [])]
        frame = frame[shown].assign(**{"FA/h": frame["FA/h"] + over})
    title = headline_title(df)
    lines = []
    if markdown:
        lines += [f"## {title}", ""]
        if len(frame):
            head = "| " + " | ".join(map(md_text, frame.columns)) + " |"  # a label's |
            lines += [head, "|" + "---|" * len(frame.columns)]
            lines += ["| " + " | ".join(map(md_text, r)) + " |"
                      for r in frame.itertuples(index=False)]  # fmt: skip
        lines.append("")
    else:
        frame = frame.map(plain)  # a terminal acts on no character of a name
        lines += [title, frame.to_string(index=False) if len(frame) else "(no ranked rows)"]
    rule = df.attrs.get("rule", headline_rule(sort))
    lines.append(f"Rule: {rule}.")
    notes = column_notes(sort)
    if terminal:
        shown = {*frame.columns, "budget"} if len(frame) else set()
        notes = {k: v for k, v in notes.items() if k in shown}
    bullet = "- " if markdown else "  "
    if markdown:
        lines.append("")
    lines += [f"{bullet}{k}: {v}" for k, v in notes.items()]
    failed = df.attrs.get("failed", [])
    if failed:
        if markdown:
            lines.append("")
        lines.append("Not ranked:" if any(f["failed_runs"] == f["runs"] for f in failed)
                     else "Failed runs:")  # fmt: skip
        for f in failed:
            part = (
                ""
                if f["failed_runs"] == f["runs"]
                else f" ({f['failed_runs']} of {f['runs']} runs; the rest ranked)"
            )
            who, why = f["detector"], f"{f['status']}{part}: {f['reason']}"
            lines.append(f"{bullet}{md_code(who)}: {md_text(why)}" if markdown
                         else f"{bullet}{plain(who)}: {plain(why)}")  # fmt: skip
    if terminal:
        return wrapped(lines) + "\n"
    return "\n".join(lines) + "\n"


def wrapped(lines: list[str], width: int = TERMINAL_WIDTH) -> str:
    """``lines`` for a terminal: a text line longer than ``width`` wrapped, continued
    under its indent and four spaces; a table's line (of many columns) left whole."""
    out = []
    for line in lines:
        if len(line) <= width or "  " in line.strip():
            out.append(line)
            continue
        indent = line[: len(line) - len(line.lstrip())]
        out.append(textwrap.fill(line, width, subsequent_indent=indent + "    ",
                                 break_on_hyphens=False))  # fmt: skip
    return "\n".join(out)
