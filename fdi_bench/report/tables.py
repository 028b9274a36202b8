"""Leaderboards and figures, rendered from the records of a suite run (never from traces).

Rows are detector x scenario group. Rates carry a Wilson 95 % interval, medians a
bootstrap 95 % interval over runs (or events), with the number of runs. ``oracle`` and
``null`` bound every group and are marked as references, not ranked.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from fdi_bench.bench import metrics
from fdi_bench.bench.harness import Results
from fdi_bench.storage import write_text

__all__ = [
    "SORT_KEYS",
    "leaderboard",
    "kf_table",
    "closed_loop_table",
    "intermittent_table",
    "markdown_report",
    "display_frame",
    "format_table",
    "render",
    "make_figures",
]

# metric -> True if larger is better
SORT_KEYS = {
    "detection_rate": True,
    "median_delay_s": False,
    "isolation_accuracy": True,
    "false_alarms_per_min": False,
    "auc": True,
    "us_per_sample": False,
}


def _num(v):
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else v


def _motor_means(runs: pd.DataFrame, prefix: str) -> list:
    """Per run, the mean of ``<prefix>_front`` and ``<prefix>_back`` where defined."""
    out = []
    for a, b in zip(runs[f"{prefix}_front"], runs[f"{prefix}_back"], strict=True):
        vals = [x for x in (_num(a), _num(b)) if x is not None]
        out.append(float(np.mean(vals)) if vals else None)
    return out


def _with_status(runs: pd.DataFrame) -> pd.DataFrame:
    """Records written before statuses existed count as ok; failed ones lack metrics."""
    runs = runs.copy()
    if "status" not in runs:
        runs["status"] = "ok"
    runs["status"] = runs["status"].fillna("ok")
    if "reason" not in runs:
        runs["reason"] = ""
    runs["reason"] = runs["reason"].fillna("")
    for col in (
        "false_alarms_per_min",
        "auc_front",
        "auc_back",
        "us_per_sample",
        "estimate_rmse_front",
        "estimate_rmse_back",
        "diverged",
        "reference",
        "events",
        "model_K_f",
        "plant_K_f",
        "model_tau_g_over_L_a",
        "offset_front",
        "offset_back",
        "false_alarm_fraction",
    ):
        if col not in runs:
            runs[col] = None
    runs["reference"] = runs["reference"].fillna(False).astype(bool)
    runs["diverged"] = runs["diverged"].fillna(False).astype(bool)
    return runs


def leaderboard(
    results: Results, calibration: str = "recalibrated", sort: str = "detection_rate"
) -> pd.DataFrame:
    """One row per group x detector, references last in each group."""
    if sort not in SORT_KEYS:
        raise ValueError(f"--sort must be one of {', '.join(SORT_KEYS)}, got {sort!r}")
    runs = pd.DataFrame(results.runs)
    if runs.empty:
        return pd.DataFrame()
    runs = _with_status(runs)
    runs = runs[runs["calibration"] == calibration]
    events = pd.DataFrame(results.events)
    if not events.empty:
        events = events[events["calibration"] == calibration]
    rows = []
    group_order = list(dict.fromkeys(runs["group"]))
    for group in group_order:
        g_runs = runs[runs["group"] == group]
        for det in dict.fromkeys(g_runs["detector"]):
            r_all = g_runs[g_runs["detector"] == det]
            r = r_all[r_all["status"] == "ok"]
            bad = r_all[r_all["status"] != "ok"]
            status = "ok"
            if len(bad):
                status = f"{bad['status'].iloc[0]}: {bad['reason'].iloc[0]}"
                if len(r):
                    status += f" ({len(bad)} of {len(r_all)} runs)"
            e = (
                events[(events["group"] == group) & (events["detector"] == det)]
                if not events.empty
                else pd.DataFrame()
            )
            n_ev = len(e)
            det_n = int(e["detected"].sum()) if n_ev else 0
            iso_n = int(e["isolated"].sum()) if n_ev else 0
            dr = metrics.wilson_ci(det_n, n_ev)
            iso = metrics.wilson_ci(iso_n, n_ev)
            delays = e.loc[e["detected"].astype(bool), "delay"].tolist() if n_ev else []
            dl = metrics.median_ci(delays)
            fa = metrics.median_ci([_num(v) for v in r["false_alarms_per_min"]])
            auc = metrics.median_ci(_motor_means(r, "auc"))
            us = metrics.median_ci([_num(v) for v in r["us_per_sample"]])
            est = metrics.median_ci(_motor_means(r, "estimate_rmse"))
            rows.append(
                {
                    "group": group,
                    "detector": det,
                    "reference": bool(r_all["reference"].iloc[0]),
                    "detection_rate": dr[0],
                    "detection_rate_lo": dr[1],
                    "detection_rate_hi": dr[2],
                    "events": n_ev,
                    "median_delay_s": dl[0],
                    "median_delay_lo": dl[1],
                    "median_delay_hi": dl[2],
                    "isolation_accuracy": iso[0],
                    "isolation_lo": iso[1],
                    "isolation_hi": iso[2],
                    "false_alarms_per_min": fa[0],
                    "false_alarms_lo": fa[1],
                    "false_alarms_hi": fa[2],
                    "auc": auc[0],
                    "auc_lo": auc[1],
                    "auc_hi": auc[2],
                    "us_per_sample": us[0],
                    "estimate_rmse_V": est[0],
                    "runs": len(r_all),
                    "diverged_runs": int(r_all["diverged"].astype(bool).sum()),
                    "status": status,
                }
            )
    df = pd.DataFrame(rows)
    out = []
    for group in group_order:
        g = df[df["group"] == group]
        ranked = g[~g["reference"]].copy()
        # Ties on the chosen metric are broken by the others, in SORT_KEYS order.
        keys = [sort, *[k for k in SORT_KEYS if k != sort]]
        cols = [f"_k{i}" for i in range(len(keys))]
        for c, k in zip(cols, keys, strict=True):
            v = ranked[k].astype(float)
            ranked[c] = -v if SORT_KEYS[k] else v
        ranked = ranked.sort_values(cols, na_position="last", kind="stable")
        ranked = ranked.drop(columns=cols)
        ranked.insert(0, "rank", range(1, len(ranked) + 1))
        refs = g[g["reference"]].copy()
        refs.insert(0, "rank", None)
        out += [ranked, refs]
    return pd.concat(out, ignore_index=True)


def kf_table(results: Results) -> pd.DataFrame:
    """Fault-free cases: false alarms by calibration, residual offset and implied K_f.

    The offset of R_eps = (r_front + r_back) / 2 implies the true K_f through
    offset = (tau_g / L_a)(1/K_f - 1/K_f_model) (Section 5.1: the scheme identifies K_f).
    """
    runs = pd.DataFrame(results.runs)
    if runs.empty:
        return pd.DataFrame()
    runs = _with_status(runs)
    ff = runs[(runs["status"] == "ok") & (runs["events"] == 0) & (~runs["reference"])]
    rows = []
    for (case, det, cal), r in ff.groupby(["case", "detector", "calibration"], sort=False):
        off = [
            (_num(a) + _num(b)) / 2
            for a, b in zip(r["offset_front"], r["offset_back"], strict=True)
            if _num(a) is not None and _num(b) is not None
        ]
        off_med = metrics.median_ci(off)[0]
        k_model = float(r["model_K_f"].iloc[0])
        ratio = float(r["model_tau_g_over_L_a"].iloc[0])
        implied = None
        if off_med is not None:
            inv = off_med / ratio + 1.0 / k_model
            implied = 1.0 / inv if inv > 0 else None
        fa = metrics.median_ci([_num(v) for v in r["false_alarms_per_min"]])
        frac = metrics.median_ci([_num(v) for v in r["false_alarm_fraction"]])
        rows.append(
            {
                "case": case,
                "detector": det,
                "calibration": cal,
                "model_K_f": k_model,
                "true_K_f": float(r["plant_K_f"].iloc[0]),
                "offset_V": off_med,
                "implied_K_f": implied,
                "tau_g_over_L_a": ratio,
                "false_alarms_per_min": fa[0],
                "false_alarm_fraction": frac[0],
                "runs": len(r),
            }
        )
    return pd.DataFrame(rows)


def intermittent_table(results: Results, calibration: str = "recalibrated") -> pd.DataFrame:
    """Events that end during the run: clearing delay after the fault ends, alarm toggles."""
    ev = pd.DataFrame(results.events)
    if ev.empty:
        return ev
    ev = ev[(ev["calibration"] == calibration) & ev["end"].notna()]
    rows = []
    for (group, det), g in ev.groupby(["group", "detector"], sort=False):
        clear = metrics.median_ci([_num(v) for v in g["clearing_delay"]])
        rows.append(
            {
                "group": group,
                "detector": det,
                "events": len(g),
                "median_clearing_delay_s": clear[0],
                "cleared": int(g["clearing_delay"].notna().sum()),
                "mean_toggles": float(g["toggles"].mean()),
            }
        )
    return pd.DataFrame(rows)


def closed_loop_table(results: Results) -> pd.DataFrame:
    cl = pd.DataFrame(results.closed_loop)
    if cl.empty:
        return cl
    cols = [
        c
        for c in (
            "rms_eps_deg",
            "rms_rho_deg",
            "rms_theta_deg",
            "peak_eps_deg",
            "peak_rho_deg",
            "peak_theta_deg",
            "effort_rms_V",
            "chattering_V",
        )
        if c in cl.columns
    ]
    out = cl.groupby("case", sort=False)[cols].median().reset_index()
    out.insert(1, "runs", cl.groupby("case", sort=False).size().to_numpy())
    return out


# ---------------------------------------------------------------------------------------
# Text


def _ci(v, lo, hi, fmt="{:.2f}") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    s = fmt.format(v)
    if lo is None or hi is None or (isinstance(lo, float) and math.isnan(lo)):
        return s
    return f"{s} [{fmt.format(lo)}, {fmt.format(hi)}]"


def display_frame(board: pd.DataFrame) -> pd.DataFrame:
    """The leaderboard with intervals folded into readable cells."""
    if board.empty:
        return board
    rows = []
    for _, r in board.iterrows():
        rows.append(
            {
                "group": r["group"],
                "rank": "ref" if r["reference"] else str(int(r["rank"])),
                "detector": r["detector"],
                "detection rate": _ci(
                    r["detection_rate"], r["detection_rate_lo"], r["detection_rate_hi"]
                ),
                "median delay [s]": _ci(
                    r["median_delay_s"], r["median_delay_lo"], r["median_delay_hi"], "{:.3f}"
                ),
                "isolation": _ci(r["isolation_accuracy"], r["isolation_lo"], r["isolation_hi"]),
                "false alarms/min": _ci(
                    r["false_alarms_per_min"], r["false_alarms_lo"], r["false_alarms_hi"]
                ),
                "AUC": _ci(r["auc"], r["auc_lo"], r["auc_hi"], "{:.3f}"),
                "dV RMSE [V]": "-"
                if r["estimate_rmse_V"] is None or pd.isna(r["estimate_rmse_V"])
                else f"{r['estimate_rmse_V']:.2f}",
                "us/sample": "-"
                if r["us_per_sample"] is None or pd.isna(r["us_per_sample"])
                else f"{r['us_per_sample']:.3f}",
                "runs": str(int(r["runs"]))
                + (f" ({int(r['diverged_runs'])} diverged)" if r["diverged_runs"] else ""),
                "status": r.get("status", "ok"),
            }
        )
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
        return str(v).replace("|", "\\|")

    head = "| " + " | ".join(map(str, df.columns)) + " |"
    sep = "|" + "|".join("---" for _ in df.columns) + "|"
    body = ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join([head, sep, *body]) + "\n"


def _text(df: pd.DataFrame) -> str:
    if df.empty:
        return "(empty)\n"
    return df.to_string(index=False, na_rep="-", float_format=lambda v: f"{v:.4g}") + "\n"


def format_table(results: Results, fmt: str = "table", sort: str = "detection_rate") -> str:
    """The leaderboard as ``table``, ``markdown``, ``csv`` or ``json`` text."""
    board = leaderboard(results, sort=sort)
    if fmt == "csv":
        return board.to_csv(index=False)
    if fmt == "json":
        payload = {
            "meta": results.meta,
            "leaderboard": json.loads(board.to_json(orient="records")),
            "kf": json.loads(kf_table(results).to_json(orient="records")),
            "intermittent": json.loads(intermittent_table(results).to_json(orient="records")),
            "closed_loop": json.loads(closed_loop_table(results).to_json(orient="records")),
        }
        return json.dumps(payload, indent=1, default=str) + "\n"
    disp = display_frame(board)
    if fmt == "markdown":
        return _markdown(disp)
    if fmt == "table":
        return _text(disp)
    raise ValueError(f"format must be table, markdown, csv or json, got {fmt!r}")


def markdown_report(results: Results, sort: str = "detection_rate") -> str:
    m = results.meta
    lines = [
        f"# fdi-bench leaderboard: suite `{m.get('suite')}`",
        "",
        f"{m.get('description', '')}",
        "",
        f"Seeds {m.get('seeds')}; thresholds: {m.get('decision', {}).get('description', '')}; "
        f"calibration seeds {m.get('calibration_seeds')}; settling {m.get('settling')} s; "
        f"per-sample metrics skip {m.get('transition')} s after each fault change. "
        "Intervals are 95 % (Wilson for rates, bootstrap for medians). `oracle` (score = "
        "truth) and `null` (never alarms) are references, not ranked.",
        "",
        "## Leaderboard (recalibrated thresholds)",
        "",
        format_table(results, "markdown", sort),
        "## K_f uncertainty (fault-free runs)",
        "",
        "`nominal`: thresholds calibrated where the plant equals the model; `recalibrated`: "
        "on the mismatched plant's own fault-free run. `implied_K_f` is the K_f that the "
        "residual offset implies.",
        "",
        _markdown(kf_table(results)),
        "## Faults that end: clearing and toggling",
        "",
        "Clearing delay: from the end of the fault until that motor's alarm falls. Toggles: "
        "alarm rises on the faulty motor during the fault (1 is ideal).",
        "",
        _markdown(intermittent_table(results)),
        "## Closed-loop quality (after the first fault, medians over seeds)",
        "",
        _markdown(closed_loop_table(results)),
        f"{m.get('runs')} evaluation runs, {m.get('calibration_runs')} calibration runs, "
        f"{m.get('wall_time_s', float('nan')):.1f} s.",
        "",
    ]
    return "\n".join(lines)


def render(
    results: Results, out: str | Path, sort: str = "detection_rate", figures: bool = True
) -> list[Path]:
    """Write leaderboard.{md,csv,json} (and the figures) into ``out``."""
    out = Path(out)
    written = []
    for ext, text in (
        ("md", markdown_report(results, sort)),
        ("csv", format_table(results, "csv", sort)),
        ("json", format_table(results, "json", sort)),
    ):
        write_text(out / f"leaderboard.{ext}", text)
        written.append(out / f"leaderboard.{ext}")
    if figures:
        written += make_figures(results, out)
    return written


# ---------------------------------------------------------------------------------------
# Figures


def _safe(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in label)


def make_figures(results: Results, out: str | Path) -> list[Path]:
    from fdi_bench.report import figures
    from fdi_bench.sim.faults import FaultEvent

    out = Path(out)
    s = results.series
    written = []
    cases = [k.split("|", 1)[1] for k in s if k.startswith("time|")]
    dets = [d for d in results.meta.get("detectors", [])]
    for case in cases:
        t = s[f"time|{case}"]
        evs = [
            FaultEvent(
                "back" if row[2] else "front", "", row[0], math.inf if row[1] < 0 else row[1]
            )
            for row in s[f"events|{case}"]
        ]
        panels = [
            (d, s[f"scores|{case}|{d}"], s[f"thr|{case}|{d}"])
            for d in dets
            if f"scores|{case}|{d}" in s
        ]
        if panels:
            p = out / f"residuals_{_safe(case)}.png"
            figures.plot_residual_panels(t, panels, evs, p, title=f"{results.suite}: {case}")
            written.append(p)
        p = out / f"closed_loop_{_safe(case)}.png"
        figures.plot_closed_loop(
            t,
            s[f"states|{case}"],
            s[f"inputs|{case}"],
            evs,
            p,
            title=f"{case} (seed {results.meta.get('seeds', [0])[0]})",
        )
        written.append(p)
    rocs = {k: v for k, v in s.items() if k.startswith("roc|")}
    if rocs:
        p = out / "roc.png"
        figures.plot_roc(rocs, p)
        written.append(p)
    kf = kf_table(results)
    if not kf.empty and kf["model_K_f"].nunique() > 1:
        p = out / "kf_sweep.png"
        figures.plot_kf_sweep(kf, p)
        written.append(p)
    ev = pd.DataFrame(results.events)
    if not ev.empty and (ev["sweep"].astype(str) != "").any():
        p = out / "delay_vs_size.png"
        if figures.plot_delay_vs_size(ev[ev["sweep"].astype(str) != ""], p):
            written.append(p)
    return written
