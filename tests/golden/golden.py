"""The golden records: alarm times on ``paper`` with seed 0, a regression snapshot.

``python tests/golden/golden.py`` rewrites ``paper_seed0.json``; do that only for an
intended numerical change, and say so in the commit. The test compares a fresh run with
the file to the sample (delays) and to a relative 1e-12 (levels), counts exactly, so that
an unintended change (a reordered sum, a new default) is caught and a newer numpy or numba
changing the last bits is not; a second process must give the fresh run's text exactly.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "paper_seed0.json"

SUITE = {
    "id": "golden",
    "description": "paper, seed 0, for the golden records",
    "seeds": 1,
    "calibration_seeds": 1,
    "settling": 20.0,
    "transition": 1.0,
    "detectors": ["diff-residual", "sm-uio[mu_F=0.2]"],
    "cases": [{"scenario": "paper"}],
}

EVENT_FIELDS = (
    "detector",
    "motor",
    "start",
    "detected",
    "delay",
    "isolation_delay",
    "clearing_delay",
    "toggles",
)
RUN_FIELDS = (
    "detector",
    "threshold_front",
    "threshold_back",
    "false_alarms",
    "detected",
    "isolated",
    "auc_front",
    "auc_back",
    "offset_front",
    "offset_back",
)


def golden_records() -> dict:
    from fdi_bench.bench.harness import run_suite
    from fdi_bench.bench.suite import suite_from_dict

    res = run_suite(suite_from_dict(SUITE, source="<golden>"), jobs=1, progress=False)
    # The rows at the paper's own thresholds (max x 1.2): those the records were written
    # for; the rows at the suite's false-alarm budget are scored by the same code.
    own = [r for r in res.runs if r.get("level", "own") == "own"]
    return {
        "runs": [{k: r[k] for k in RUN_FIELDS} for r in own],
        "events": [{k: e[k] for k in EVENT_FIELDS} for e in res.events
                   if e.get("level", "own") == "own"],
    }  # fmt: skip


def dumps(records: dict) -> str:
    return json.dumps(records, indent=1, sort_keys=True) + "\n"


if __name__ == "__main__":
    if "--print" in sys.argv:
        sys.stdout.write(dumps(golden_records()))
    else:
        GOLDEN.write_text(dumps(golden_records()))
        print(f"wrote {GOLDEN}")
