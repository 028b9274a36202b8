"""A results folder on disk: the records of a suite run, written atomically.

Layout of ``DIR``::

    meta.json                 suite, seeds, decision rule, detectors, wall time
    runs.csv / runs.json      one record per detector x case x seed x calibration
    events.csv / events.json  one record per fault event of each of those
    closed_loop.csv           closed-loop quality per case x seed
    thresholds.csv            calibrated thresholds per detector and calibration scenario
    curves.json               per run record: false alarms and delays at every level
                              of the trade-off sweep
    series.npz                decimated signals for the figures (seed 0)
    leaderboard.{md,csv,json} and *.png, rendered from the above by fdi_bench.report
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from fdi_bench.report.escape import csv_text
from fdi_bench.score.results import Results, SeriesKey
from fdi_bench.storage import atomic_path, write_text

__all__ = ["save_results", "save_meta", "load_results", "RecordsError"]


class RecordsError(ValueError):
    """A results folder is missing or damaged; the message names the file."""


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, np.generic):
        return _clean(v.item())
    return v


def _json(rows) -> str:
    return json.dumps([{k: _clean(v) for k, v in r.items()} for r in rows], indent=1) + "\n"


def save_meta(results: Results, out: str | Path) -> None:
    """``meta.json`` alone (the run's settings, versions and timing)."""
    write_text(Path(out) / "meta.json", json.dumps(results.meta, indent=1, default=str) + "\n")


def save_results(results: Results, out: str | Path) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    save_meta(results, out)
    for name, rows in (
        ("runs", results.runs),
        ("events", results.events),
        ("closed_loop", results.closed_loop),
        ("thresholds", results.thresholds),
    ):
        write_text(out / f"{name}.csv", csv_text(pd.DataFrame(rows)))
        if name in ("runs", "events"):
            write_text(out / f"{name}.json", _json(rows))
    write_text(out / "curves.json", json.dumps(results.curves, separators=(",", ":")) + "\n")
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k.encode(): v for k, v in results.series.items()})
    with atomic_path(out / "series.npz") as tmp:
        tmp.write_bytes(buf.getvalue())
    return out


def load_results(folder: str | Path) -> Results:
    folder = Path(folder)
    if not folder.is_dir():
        raise RecordsError(f"{folder}: no such results folder")
    try:
        meta = json.loads((folder / "meta.json").read_text())
    except FileNotFoundError:
        raise RecordsError(
            f"{folder / 'meta.json'}: missing; is this an fdi-bench results folder?"
        ) from None
    except json.JSONDecodeError as exc:
        raise RecordsError(f"{folder / 'meta.json'}: not valid JSON ({exc})") from None

    def table(name):
        path = folder / f"{name}.json"
        if path.exists():
            try:
                return json.loads(path.read_text())
            except json.JSONDecodeError as exc:
                raise RecordsError(f"{path}: not valid JSON ({exc})") from None
        path = folder / f"{name}.csv"
        if not path.exists():
            raise RecordsError(f"{path}: missing")
        try:
            # Only empty cells are missing: a name such as "NA" or "null" is text.
            df = pd.read_csv(path, keep_default_na=False, na_values=[""])
        except pd.errors.EmptyDataError:
            return []
        return [
            {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
            for r in df.to_dict("records")
        ]

    curves = []
    if (folder / "curves.json").exists():  # folders written before the sweep have none
        try:
            curves = json.loads((folder / "curves.json").read_text())
        except json.JSONDecodeError as exc:
            raise RecordsError(f"{folder / 'curves.json'}: not valid JSON ({exc})") from None
        if not isinstance(curves, list) or not all(isinstance(c, dict) for c in curves):
            raise RecordsError(f"{folder / 'curves.json'}: not a list of objects")
    series = {}
    if (folder / "series.npz").exists():
        with np.load(folder / "series.npz") as z:
            series = {SeriesKey.decode(k): z[k] for k in z.files}
    return Results(
        suite=meta.get("suite", folder.name),
        meta=meta,
        runs=table("runs"),
        events=table("events"),
        closed_loop=table("closed_loop"),
        thresholds=table("thresholds"),
        curves=curves,
        series=series,
    )
