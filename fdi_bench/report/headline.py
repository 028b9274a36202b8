"""The headline: one row per entrant over every fault event of the suite, ranked by a
stated rule, with paired differences to the first row and how stable each rank is.

The per-group leaderboard answers "who is best on this kind of fault"; the headline
answers "who is best on this suite", so that a newcomer sees the answer, and how sure it
is, in a dozen lines. Every uncertainty treats the *run* (case and seed) as the unit: the
events of one run share its noise and thresholds and are not independent draws. The
paired differences and the rank stability come from one bootstrap that resamples the
suite's runs with replacement, the same resample for every row, so that two rows are
compared on the same runs.
"""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pandas as pd

from fdi_bench.report.escape import md_code, md_text, plain
from fdi_bench.score.metrics import (
    METRICS,
    auc_pairs,
    cluster_wilson_ci,
    median_ci,
    number_or_none,
    over_budget,
    rate_ci,
    run_clusters,
    weighted_medians,
)
from fdi_bench.score.results import Results

__all__ = [
    "headline",
    "headline_frame",
    "headline_title",
    "format_headline",
    "headline_rule",
    "RANKABLE",
    "COLUMN_NOTES",
]

# Metrics the headline can rank by, with their direction (True: higher is better).
RANKABLE = {
    "detection_rate": True,
    "median_delay_s": False,
    "isolation_accuracy": True,
    "false_alarms_per_hour": False,
    "auc": True,
}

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
    hp = "higher" if RANKABLE[primary] else "lower"
    hs = "higher" if RANKABLE[secondary] else "lower"
    note = "" if sort == primary else f" (--sort {sort} is not pooled over the suite)"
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
        f"values by {s}, {hs} first, then by the row's name{note}; references and failed "
        "detectors are not ranked"
    )


def _keys(sort: str) -> tuple[str, str]:
    primary = sort if sort in RANKABLE else "detection_rate"
    secondary = "median_delay_s" if primary != "median_delay_s" else "detection_rate"
    return primary, secondary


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
    resampled), ``budget`` and ``level``.
    """
    from fdi_bench.report.tables import resolve_level

    level = resolve_level(results, level)
    key = ("headline", sort, calibration, n_boot, seed, level)
    df = results.memoized(key, lambda: _headline(results, sort, calibration, n_boot, seed, level))
    out = df.copy()
    out.attrs = dict(df.attrs)
    return out


def _headline(results, sort, calibration, n_boot, seed, level) -> pd.DataFrame:
    from fdi_bench.report.tables import of_level, suite_budget

    budget = suite_budget(results)
    attrs = {"rule": headline_rule(sort, budget, level), "budget": budget, "level": level}
    runs = of_level(pd.DataFrame(results.runs), level)
    if runs.empty:
        out = pd.DataFrame()
        out.attrs.update(attrs, failed=[], runs=0)
        return out
    if "status" not in runs:
        runs["status"] = "ok"
    runs["status"] = runs["status"].fillna("ok")
    if "reason" not in runs:  # records from before statuses had reasons
        runs["reason"] = ""
    runs = runs[runs["calibration"] == calibration]
    events = of_level(pd.DataFrame(results.events), level)
    if not events.empty:
        events = events[events["calibration"] == calibration]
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
        ev = events[(events["detector"] == det)] if not events.empty else events
        ok_keys = set(zip(ok["case"], ok["seed"], strict=True))
        if not ev.empty:
            ev = ev[[k in ok_keys for k in zip(ev["case"], ev["seed"], strict=True)]]
        row, stat = _entrant(det, ok, ev, lookup, n_cl, weights)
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


def _entrant(det, ok: pd.DataFrame, ev: pd.DataFrame, lookup, n_cl, weights):
    """The row's cells and its per-resample statistics (rows of ``weights``)."""
    cl_runs = ok["_cluster"].to_numpy()

    def per_cluster(values, cl):
        return np.bincount(cl, weights=np.asarray(values, dtype=float), minlength=n_cl)

    fa = np.array([number_or_none(v) or 0.0 for v in ok["false_alarms"]], dtype=float)
    hours = np.array([(number_or_none(v) or 0.0) / 60.0 for v in ok["healthy_minutes"]])
    # AUC: the mean over every (run, motor) pair where it is defined, as the group tables
    # pool it; per run, the sum of its pairs' AUCs and their count.
    pairs = auc_pairs(ok)
    defined = np.isfinite(pairs)
    auc_sum, auc_n = np.where(defined, pairs, 0.0).sum(1), defined.sum(1).astype(float)
    if ev.empty:
        ev_cl = np.zeros(0, dtype=int)
        detected = isolated = carried = np.zeros(0, dtype=bool)
        delay = np.zeros(0)
    else:
        ev_cl = np.array([lookup[k] for k in zip(ev["case"], ev["seed"], strict=True)])
        detected = ev["detected"].astype(bool).to_numpy()
        isolated = ev["isolated"].astype(bool).to_numpy()
        carried = (
            ev["carried"].fillna(False).astype(bool).to_numpy()
            if "carried" in ev
            else np.zeros(len(ev), dtype=bool)
        )
        delay = np.array([number_or_none(v) for v in ev["delay"]], dtype=float)
    hit = detected & np.isfinite(delay)

    with np.errstate(invalid="ignore", divide="ignore"):
        n_ev = weights @ per_cluster(np.ones(len(ev_cl)), ev_cl)
        stat = {
            "detection_rate": (weights @ per_cluster(detected, ev_cl)) / n_ev,
            "isolation_accuracy": (weights @ per_cluster(isolated, ev_cl)) / n_ev,
            "false_alarms_per_hour": (weights @ per_cluster(fa, cl_runs))
            / (weights @ per_cluster(hours, cl_runs)),
            "auc": (weights @ per_cluster(auc_sum, cl_runs))
            / (weights @ per_cluster(auc_n, cl_runs)),
            "median_delay_s": weighted_medians(delay[hit], weights[:, ev_cl[hit]])
            if hit.any()
            else np.full(len(weights), np.nan),
        }
    det_rate = cluster_wilson_ci(detected, ev_cl) if len(ev_cl) else (None,) * 3 + (0,)
    iso_rate = cluster_wilson_ci(isolated, ev_cl) if len(ev_cl) else (None,) * 3 + (0,)
    delays = [float(d) if h else None for d, h in zip(delay, hit, strict=True)]
    med = median_ci(delays, clusters=ev_cl) if len(ev_cl) else (None,) * 3 + (0,)
    far = rate_ci(fa, hours)
    fa_s = np.array([number_or_none(v) or 0.0 for v in ok.get("false_alarm_seconds", [])])
    fa_time = float(fa_s.sum() / (3600.0 * hours.sum())) if hours.sum() > 0 else None
    if fa_s.size != len(ok):
        fa_time = None  # records from before false-alarm time was measured
    us = [number_or_none(v) for v in ok.get("us_per_sample", [])]
    us = [v for v in us if v is not None]
    ev_us = [number_or_none(v) for v in ok.get("evaluator_us_per_sample", [])]
    ev_us = [v for v in ev_us if v is not None]
    row = {
        "detector": det,
        "reference": bool(ok["reference"].iloc[0]) if "reference" in ok else False,
        "detection_rate": det_rate[0],
        "detection_rate_lo": det_rate[1],
        "detection_rate_hi": det_rate[2],
        "median_delay_s": med[0],
        "median_delay_s_lo": med[1],
        "median_delay_s_hi": med[2],
        "isolation_accuracy": iso_rate[0],
        "isolation_accuracy_lo": iso_rate[1],
        "isolation_accuracy_hi": iso_rate[2],
        "false_alarms_per_hour": far[0],
        "false_alarms_per_hour_lo": far[1],
        "false_alarms_per_hour_hi": far[2],
        "false_alarm_time": fa_time,
        "carried": int(carried.sum()),
        "auc": float(auc_sum.sum() / auc_n.sum()) if auc_n.sum() else None,
        "us_per_sample": float(np.median(us)) if us else None,
        "evaluator_us_per_sample": float(np.median(ev_us)) if ev_us else None,
        "events": int(len(ev_cl)),
        "runs": int(len(ok)),
    }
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
        k1, k2 = _order_keys(p, RANKABLE[primary]), _order_keys(s, RANKABLE[secondary])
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
    fmts = {"detection_rate": ".2f", "isolation_accuracy": ".2f", "auc": ".3f",
            "median_delay_s": ".3f", "false_alarms_per_hour": ".3g"}  # fmt: skip
    for name, metric in (("diff", primary), ("diff2", secondary)):
        v = number_or_none(row.get(name))
        lo, hi = number_or_none(row.get(f"{name}_lo")), number_or_none(row.get(f"{name}_hi"))
        if v is None:
            continue
        if name == "diff" and v == 0 and lo == 0 and hi == 0:
            continue  # the ranking metric is the same on every resample: the tie-break decides
        f = fmts[metric]
        short = SHORT[metric]
        if lo is None or hi is None:
            return f"{short} {v:+{f}}"
        return f"{short} {v:+{f}} [{lo:+{f}},{hi:+{f}}]"
    return "-"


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
                "vs #1": _versus(row, primary, secondary) if ranked else "-",
                "rank 95 %": f"{int(row['rank_lo'])}-{int(row['rank_hi'])}" if ranked else "-",
                "P(rank)": f"{row['rank_p']:.2f}" if ranked else "-",
            }
        )
    return pd.DataFrame(table)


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
        frame = frame[list(TERMINAL_COLUMNS)].assign(**{"FA/h": frame["FA/h"] + over})
    title = headline_title(df)
    lines = []
    if markdown:
        lines += [f"## {title}", ""]
        if len(frame):
            head = "| " + " | ".join(frame.columns) + " |"
            lines += [head, "|" + "---|" * len(frame.columns)]
            lines += ["| " + " | ".join(map(md_text, r)) + " |"
                      for r in frame.itertuples(index=False)]  # fmt: skip
        lines.append("")
    else:
        frame = frame.map(plain)  # a terminal acts on no character of a name
        lines += [title, frame.to_string(index=False) if len(frame) else "(no ranked rows)"]
    rule = df.attrs.get("rule", headline_rule(sort))
    lines.append(f"Rule: {rule}.")
    notes = COLUMN_NOTES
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
