"""Results that look like bugs, explained in one line each where they appear.

Two sources: the suite's own ``[notes]`` (its authors know why ``sm-uio`` as published
detects nothing), shown when the row or group they name is in the results; and patterns
read off the records: a row that detects no fault of a group although its scores separate
faulty from healthy samples (the threshold lies above the fault residual), one whose
scores do not respond at all, and alarms that chatter during a fault.
"""

from __future__ import annotations

import statistics
from collections import defaultdict

from fdi_bench.report.escape import md_code, md_text
from fdi_bench.score.metrics import number_or_none
from fdi_bench.score.results import Results

__all__ = ["result_notes", "format_notes", "CHATTER_TOGGLES", "SEPARATING_AUC"]

# A median above this many alarm rises per detected fault event is chatter worth a word.
CHATTER_TOGGLES = 5
# With no detection, an AUC from here up means the scores do separate the fault.
SEPARATING_AUC = 0.75


def _groups(names: list[str]) -> str:
    quoted = [f"*{md_text(g)}*" for g in names]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " and " + quoted[-1]


def result_notes(results: Results, board: list[dict]) -> list[str]:
    """The notes for a run: one line each, the suite's first."""
    meta = results.meta
    rows = [r for r in board if not r.get("reference")]
    present = {r["detector"] for r in rows} | {r["group"] for r in rows}
    notes = [f"{md_code(k)}: {text}" for k, text in (meta.get("notes") or {}).items()
             if k in present]  # fmt: skip
    explained = set(meta.get("notes") or {})

    def noted(row_name: str) -> bool:  # a note on "sm-uio" covers "sm-uio + cusum" too
        return row_name in explained or row_name.partition(" + ")[0] in explained

    silent: dict[str, list[tuple[str, float | None]]] = defaultdict(list)
    for r in rows:
        if noted(r["detector"]) or r["group"] in explained:
            continue
        if (r.get("events") or 0) > 0 and (r.get("ok_runs") or r.get("runs") or 0) > 0:
            if number_or_none(r.get("detection_rate")) == 0.0:
                silent[r["detector"]].append((r["group"], number_or_none(r.get("auc"))))
    for det, found in silent.items():
        separating = [(g, a) for g, a in found if a is not None and a >= SEPARATING_AUC]
        flat = [(g, a) for g, a in found if (g, a) not in separating]
        if separating:
            lo, hi = min(a for _, a in separating), max(a for _, a in separating)
            auc = f"{lo:.2f}" if f"{lo:.2f}" == f"{hi:.2f}" else f"{lo:.2f}-{hi:.2f}"
            notes.append(
                f"{md_code(det)} detects no fault in {_groups([g for g, _ in separating])} "
                "although "
                f"its scores separate faulty from healthy samples there (AUC {auc}): its "
                "calibrated threshold lies above its residual during those faults."
            )
        if flat:
            aucs = [a for _, a in flat if a is not None]
            auc = f" (AUC {max(aucs):.2f} at best)" if aucs else ""
            notes.append(
                f"{md_code(det)} detects no fault in {_groups([g for g, _ in flat])}, and its "
                "scores "
                f"barely respond to them{auc}."
            )

    hold = (meta.get("decision") or {}).get("hold")
    toggles: dict[str, list[int]] = defaultdict(list)
    for e in results.events:
        if e.get("calibration", "recalibrated") == "recalibrated" and e.get("detected"):
            t = e.get("toggles")
            if isinstance(t, int | float) and not e.get("reference"):
                toggles[e["detector"]].append(int(t))
    refs = {r["detector"] for r in board if r.get("reference")}
    for det, ts in toggles.items():
        if det in refs or noted(det) or not ts:
            continue
        med = statistics.median(ts)
        if med > CHATTER_TOGGLES:
            why = ""
            if " + " not in det and hold == 0:
                why = (
                    "; the decision rule holds no alarm (`hold = 0`), so a residual near its "
                    "threshold toggles: a hold time or a latched evaluator steadies it"
                )
            notes.append(
                f"{md_code(det)}: its alarm rises a median of {med:g} times per detected fault "
                f"event (up to {max(ts)}) while the fault lasts{why}."
            )
    return notes


def format_notes(notes: list[str], markdown: bool = False) -> str:
    """The notes as a section (markdown) or lines under the headline."""
    if not notes:
        return ""
    if markdown:
        return "## Notes on the results\n\n" + "\n".join(f"- {n}" for n in notes) + "\n"
    return "Notes:\n" + "\n".join(f"  {n}" for n in notes) + "\n"
