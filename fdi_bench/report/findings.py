"""The comparison in words: where the baselines beat the paper's schemes.

Generated from the leaderboard records (``leaderboard.json``), so the paragraph in the
results page, and its copies in the README and ``docs/`` (``report.doc_blocks``), cannot
drift from the numbers. The paper's schemes are the plant's: its report module registers
them (:func:`fdi_bench.report.sections.register_schemes`); a plant without them gets no
comparison (``Schemes(())``: none).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from fdi_bench.detect.registry import DetectorSpecError, parse_spec
from fdi_bench.report.escape import md_code, md_text
from fdi_bench.report.sections import Schemes, plant_report

__all__ = ["baseline_findings", "discretization_findings", "target_findings"]


def _schemes(schemes: Schemes | None) -> Schemes | None:
    """``schemes``, or the default plant's (None where its report names none)."""
    return schemes if schemes is not None else plant_report().schemes


def _split(label: str) -> tuple[str, str]:
    """A row label ``detector[ + evaluator]`` as (detector spec, evaluator or "")."""
    det, _, ev = label.partition(" + ")
    return det, ev


def _base(label: str) -> str:
    return _split(label)[0].split("[", 1)[0]


def _models_lag(detector: str) -> bool:
    """A baseline that models the actuators' lag: a ``mu`` parameter > 0."""
    try:
        _, params = parse_spec(_split(detector)[0])
    except DetectorSpecError:
        return False
    mu = params.get("mu", 0)
    return isinstance(mu, int | float) and mu > 0


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


def _key(row: Mapping[str, Any]) -> tuple[float, float, float]:
    """Better first: detection rate, then fewer false alarms, then a shorter delay."""
    rate = _num(row.get("detection_rate"))
    delay = _num(row.get("median_delay_s"))
    fa = _num(row.get("false_alarms_per_min"))
    return (
        -(rate if not math.isnan(rate) else -1.0),
        fa if not math.isnan(fa) else math.inf,
        delay if not math.isnan(delay) else math.inf,
    )


def _beats(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    return _key(a) < _key(b)


def _describe(row: Mapping[str, Any]) -> str:
    return f"{md_code(row['detector'])} ({_parts(row)})"


def _parts(row: Mapping[str, Any]) -> str:
    parts = [f"detection {_num(row['detection_rate']):.2f}"]
    delay = _num(row.get("median_delay_s"))
    if not math.isnan(delay):
        lo, hi = _num(row.get("median_delay_s_lo")), _num(row.get("median_delay_s_hi"))
        ci = "" if math.isnan(lo) or math.isnan(hi) else f" [{lo:.3f}, {hi:.3f}]"
        parts.append(f"median delay {delay:.3f} s{ci}")
    fa = _num(row.get("false_alarms_per_min"))
    if fa > 0:
        parts.append(f"{fa:.2f} false alarms/min")
    return ", ".join(parts)


def baseline_findings(records: Iterable[Mapping[str, Any]], schemes: Schemes | None = None) -> str:
    """A Markdown paragraph: per scenario group, the best baseline against the best of the
    paper's schemes, overall and among baselines that leave the actuators' lag out as the
    paper does. Empty when the records lack either side, or the plant has no schemes.

    Parameters
    ----------
    records : iterable of mapping
        Leaderboard rows (``leaderboard.json``'s ``leaderboard``): ``group``, ``detector``,
        ``reference``, ``status``, ``detection_rate``, ``median_delay_s``,
        ``false_alarms_per_min``.
    schemes : Schemes, optional
        The plant's paper's schemes (``plant_report(meta).schemes``); the default plant's
        if not given.
    """
    schemes = _schemes(schemes)
    if schemes is None or not schemes.names:
        return ""
    paper_schemes = schemes.names
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in records:
        if r.get("reference") or r.get("status", "ok") != "ok":
            continue
        if r.get("detection_rate") is None or math.isnan(_num(r.get("detection_rate"))):
            continue  # a fault-free group: nothing to detect
        groups.setdefault(r["group"], []).append(r)
    lines, wins, wins_no_lag, compared = [], 0, 0, 0
    for group, rows in groups.items():
        paper = [r for r in rows if _base(r["detector"]) in paper_schemes]
        others = [r for r in rows if _base(r["detector"]) not in paper_schemes]
        if not paper or not others:
            continue
        compared += 1
        best_p = min(paper, key=_key)
        best_o = min(others, key=_key)
        no_lag = [r for r in others if not _models_lag(r["detector"])]
        best_n = min(no_lag, key=_key) if no_lag else None
        wins += _beats(best_o, best_p)
        wins_no_lag += best_n is not None and _beats(best_n, best_p)
        verdict = "beats" if _beats(best_o, best_p) else "does not beat"
        line = f"- *{md_text(group)}*: {_describe(best_o)} {verdict} {_describe(best_p)}."
        if best_n is not None and best_n is not best_o:
            verdict_n = "beats it" if _beats(best_n, best_p) else "does not"
            line += f" Without the lag: {_describe(best_n)} {verdict_n}."
        lines.append(line)
    if not compared:
        return ""
    head = (
        f"A baseline beats the best of the paper's schemes ({', '.join(paper_schemes)} and "
        f"their variants) in {wins} of {compared} groups with faults; one that leaves "
        f"{schemes.lag} out, as the paper does, in {wins_no_lag} of {compared}. Better "
        "means a higher detection rate, then fewer false alarms, then a shorter median "
        "delay, on the point estimates (95 % intervals in brackets: where they overlap the "
        "order is not settled). Per group, the best baseline against the best of the "
        "paper's schemes:"
    )
    return "\n".join([head, "", *lines, *_evaluator_lines(groups, paper_schemes)]) + "\n"


def _evaluator_lines(
    groups: dict[str, list[Mapping[str, Any]]], paper_schemes: tuple[str, ...]
) -> list[str]:
    """Per evaluator: the groups where it makes a paper scheme better than the suite's
    decision rule does (same detector, same group)."""
    evaluators = sorted(
        {_split(r["detector"])[1] for rows in groups.values() for r in rows} - {""}
    )
    out = []
    for ev in evaluators:
        better = []
        for group, rows in groups.items():
            by = {r["detector"]: r for r in rows}
            for label, r in by.items():
                det, e = _split(label)
                if e != ev or _base(det) not in paper_schemes or det not in by:
                    continue
                if _beats(r, by[det]):
                    better.append(
                        f"*{md_text(group)}*: {_describe(r)} against {_describe(by[det])}"
                    )
        n = len(groups)
        if better:
            out += [
                "",
                f"With the evaluator {md_code(ev)} a paper scheme does better than with the "
                f"suite's decision rule in {len(better)} cases (a scheme in one of the {n} "
                "groups):",
                "",
                *(f"- {b}." for b in better),
            ]
        else:
            out += ["", f"The evaluator {md_code(ev)} makes no paper scheme better in any group."]
    return out


def target_findings(
    records: Iterable[Mapping[str, Any]],
    targets: Iterable[Mapping[str, Any]],
    schemes: Schemes | None = None,
) -> str:
    """A Markdown paragraph: per group, the detector x evaluator pairs calibrated for a
    false-alarm target that detect every fault while their level gives fewer than one
    false alarm per motor-hour on their own calibration runs; then the paper's schemes.
    Empty when no row has a rate target.

    Parameters
    ----------
    records : iterable of mapping
        Leaderboard rows, as for :func:`baseline_findings`.
    targets : iterable of mapping
        Rows of the targets table (``leaderboard.json``'s ``targets``): ``detector``,
        ``target_per_hour``, ``calibration``, ``calibration_hours``,
        ``calibration_per_hour``.
    schemes : Schemes, optional
        The plant's paper's schemes, listed per group after the pairs; the default
        plant's if not given.
    """
    schemes = _schemes(schemes)
    paper_schemes = schemes.names if schemes is not None else ()
    by_label = {t["detector"]: t for t in targets}
    if not by_label:
        return ""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in records:
        if r.get("reference") or r.get("status", "ok") != "ok" or r["detector"] not in by_label:
            continue
        if r.get("detection_rate") is None or math.isnan(_num(r.get("detection_rate"))):
            continue
        groups.setdefault(r["group"], []).append(r)
    lines = []
    for group, rows in groups.items():
        quiet = [r for r in rows if _num(by_label[r["detector"]].get("calibration_per_hour")) < 1]
        full = sorted((r for r in quiet if _num(r["detection_rate"]) == 1.0), key=_key)
        paper = sorted((r for r in rows if _base(r["detector"]) in paper_schemes), key=_key)
        line = (
            f"- *{md_text(group)}*: {len(full)} of {len(rows)} pairs detect every fault with "
            "fewer than one false alarm per motor-hour on their calibration runs"
        )
        line += ": " + ", ".join(_describe(r) for r in full) + "." if full else "."
        if paper:
            line += " The paper's schemes: " + ", ".join(_describe(r) for r in paper) + "."
        lines.append(line)
    if not lines:
        return ""
    t = list(by_label.values())
    rates = sorted({_num(x.get("target_per_hour")) for x in t})
    hours = max(_num(x.get("calibration_hours")) for x in t)
    methods = sorted({str(x.get("calibration")) for x in t})
    head = (
        f"Levels set for {', '.join(f'{v:g}' for v in rates)} false alarms per motor-hour on "
        f"{hours:.3g} h of fault-free calibration flight ({', '.join(methods)}):"
    )
    return "\n".join([head, "", *lines]) + "\n"


def _variant(label: str) -> tuple[str, str] | None:
    """(the detector spec without ``discretization``, its discretization) for a decision
    rule row; None for evaluator rows and unreadable specs."""
    det, ev = _split(label)
    if ev:
        return None
    try:
        name, params = parse_spec(det)
    except DetectorSpecError:
        return None
    disc = str(params.pop("discretization", "euler"))
    rest = ",".join(f"{k}={v}" for k, v in params.items())
    return (f"{name}[{rest}]" if rest else name), disc


def discretization_findings(records: Iterable[Mapping[str, Any]]) -> str:
    """A Markdown paragraph: per scenario group, which discretization of its own
    differentiator does best for each detector listed with more than one (a higher
    detection rate, then fewer false alarms, then a shorter median delay). Empty when no
    detector is listed with two discretizations."""
    groups: dict[str, dict[str, list[tuple[str, Mapping[str, Any]]]]] = {}
    for r in records:
        if r.get("reference") or r.get("status", "ok") != "ok":
            continue
        v = _variant(r["detector"])
        if v is None:
            continue
        groups.setdefault(r["group"], {}).setdefault(v[0], []).append((v[1], r))
    lines = []
    for group, dets in groups.items():
        picks = []
        for det, rows in dets.items():
            if len(rows) < 2:
                continue
            disc, best = min(rows, key=lambda x: _key(x[1]))
            noise = _num(best.get("estimate_noise_V"))
            extra = "" if math.isnan(noise) else f", dV noise {noise:.3f} V"
            picks.append(f"{md_code(det)}: {md_code(disc)} ({_parts(best)}{extra})")
        if picks:
            lines.append(f"- *{md_text(group)}*: " + "; ".join(picks) + ".")
    if not lines:
        return ""
    head = (
        "Which discretization of its own differentiator each detector should use, per "
        "group: the best detection rate, then the fewest false alarms, then the shortest "
        "median delay, on the point estimates (where the 95 % intervals overlap, the order "
        "is not settled):"
    )
    return "\n".join([head, "", *lines]) + "\n"
