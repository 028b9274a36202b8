"""The helicopter's own report content: what belongs to Perez-Ventura et al. (2020) alone.

Registered with the generic report (:mod:`fdi_bench.report.sections`) when the report
loads this module by name (:attr:`Helicopter.report
<fdi_bench.plants.helicopter.plant.Helicopter.report>`) to render the records of a
helicopter suite:

- the paper's two schemes (Sections 4 and 6), which the findings set the baselines
  against, and how its words name the motor lag (20) that they leave out;
- the K_f study of Section 5.1 (:func:`kf_table`, the section "K_f uncertainty") and its
  figure (:func:`plot_kf_sweep`, Figs. 5 and 17);
- axis labels for the sweeps over the plant's and the design model's K_f.

Part of the report layer: it imports neither numba nor the harness.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from fdi_bench.plants.helicopter.spec import HELICOPTER
from fdi_bench.report import figures  # its helpers, looked up when drawing
from fdi_bench.report.sections import (
    FigureJob,
    register_schemes,
    register_section,
    register_sweep_labels,
)
from fdi_bench.report.tables import of_level, with_status
from fdi_bench.score.metrics import median_ci
from fdi_bench.score.metrics import number_or_none as _num
from fdi_bench.score.results import Results

__all__ = ["PAPER_SCHEMES", "KF_FIELDS", "kf_table", "kf_figures", "plot_kf_sweep"]

KIND = "helicopter"
PAPER_SCHEMES = ("diff-residual", "sm-uio")  # Sections 4 and 6 of Perez-Ventura et al.

# The record fields of the fault-free K_f study: the design model's and the plant's K_f,
# the model's tau_g / L_a (from the plant's study()) and each motor's residual offset.
KF_FIELDS = (
    "model_K_f",
    "plant_K_f",
    "model_tau_g_over_L_a",
    *(f"offset_{m}" for m in HELICOPTER.motors),
)


def kf_table(results: Results) -> pd.DataFrame:
    """Fault-free cases: false alarms by calibration, residual offset and implied K_f.

    The offset of R_eps, the mean of the two motors' residual offsets, implies the true
    K_f through offset = (tau_g / L_a)(1/K_f - 1/K_f_model) (Section 5.1: the scheme
    identifies K_f).

    Parameters
    ----------
    results : Results
        A helicopter suite's records.

    Returns
    -------
    DataFrame
        One row per fault-free case, detector and calibration: ``model_K_f``,
        ``true_K_f``, ``offset_V`` (median over runs), ``implied_K_f``,
        ``tau_g_over_L_a``, ``false_alarms_per_min``, ``false_alarm_fraction``, ``runs``.
    """
    return results.memoized(("kf",), lambda: _kf_table(results)).copy()


def _kf_table(results: Results) -> pd.DataFrame:
    runs = of_level(pd.DataFrame(results.runs), "own")  # the paper's max x 1.2 thresholds
    if runs.empty:
        return pd.DataFrame()
    runs = with_status(runs, KF_FIELDS)
    ff = runs[(runs["status"] == "ok") & (runs["events"] == 0) & (~runs["reference"])]
    offsets = [f"offset_{m}" for m in HELICOPTER.motors]
    rows = []
    for (case, det, cal), r in ff.groupby(["case", "detector", "calibration"], sort=False):
        per_run = ([_num(v) for v in row] for row in zip(*(r[c] for c in offsets), strict=True))
        off = [sum(vs) / len(vs) for vs in per_run if None not in vs]
        off_med = median_ci(off)[0]
        k_model = float(r["model_K_f"].iloc[0])
        ratio = float(r["model_tau_g_over_L_a"].iloc[0])
        implied = None
        if off_med is not None:
            inv = off_med / ratio + 1.0 / k_model
            implied = 1.0 / inv if inv > 0 else None
        fa = median_ci([_num(v) for v in r["false_alarms_per_min"]])
        frac = median_ci([_num(v) for v in r["false_alarm_fraction"]])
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


def plot_kf_sweep(kf: pd.DataFrame, path: str | Path) -> None:
    """Residual offset and time in alarm against K_f_model / K_f_true (Figs. 5 and 17).

    The offsets of the recalibrated rows, then the time in alarm per calibration, each
    panel with its legend under it. Curves drawn on top of each other (see
    :func:`~fdi_bench.report.figures.coinciding`) are one line, named ``a = b`` in the
    legend.

    Parameters
    ----------
    kf : DataFrame
        The K_f table (:func:`kf_table`).
    path : str or Path
        The PNG file to write.
    """
    plt = figures._pyplot()
    kf = kf.assign(ratio=kf["model_K_f"] / kf["true_K_f"])
    panels = [("fault-free residual offset [V]", "offset_V", "recalibrated",
               "residual offset (fault-free)")]  # fmt: skip
    for cal in dict.fromkeys(kf["calibration"]):
        panels.append(("fraction of fault-free time in alarm", "false_alarm_fraction", cal,
                       f"time in alarm ({cal} thresholds)"))  # fmt: skip
    drawn = []  # per panel: (label, x, y) of each line
    for _, col, cal, _ in panels:
        curves: dict[str, tuple] = {}
        for det, g in kf[kf["calibration"] == cal].groupby("detector", sort=False):
            g = g.sort_values("ratio")
            curves[det] = (g["ratio"].to_numpy(float), g[col].to_numpy(dtype=float))
        same = figures.coinciding({n: y for n, (_, y) in curves.items()})
        first = {g[0]: g for g in same}
        later = {n for g in same for n in g[1:]}
        label = figures._same_label
        drawn.append([(label(first.get(n, [n])), *xy) for n, xy in curves.items()
                      if n not in later])  # fmt: skip
    k_true = float(kf["true_K_f"].iloc[0])
    tau_over_La = float(kf["tau_g_over_L_a"].iloc[0])
    theory = r"$(\tau_g/L_a)\,(1/K_f - 1/K_{f,\mathrm{model}})$"
    labels = [[lab for lab, _, _ in lines] + ([theory] if i == 0 else [])
              for i, lines in enumerate(drawn)]  # fmt: skip
    legend_h = max(figures._legend_inches(lab, 7) for lab in labels)
    fig = plt.figure(figsize=(4.6 * len(panels), 3.6 + legend_h + 0.7), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (ylabel, _, _, title), lines in zip(axes, panels, drawn, strict=True):
        for i, (label, x, y) in enumerate(lines):  # near ones told apart by their marks too
            color, ls = figures._look(i)
            mark = figures.MARKERS[i % len(figures.MARKERS)]
            ax.plot(x, y, ls, marker=mark, ms=4, color=color, lw=1.2, mfc="none", label=label)
        ax.set_xlabel(r"$K_{f,\mathrm{model}}\ /\ K_f$ (design model over plant)")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    r = np.linspace(kf["ratio"].min(), kf["ratio"].max(), 50)
    axes[0].plot(r, tau_over_La * (1 / k_true - 1 / (r * k_true)), "k--", lw=0.8, label=theory)
    for ax in axes[2:]:  # the times in alarm on one scale
        ax.sharey(axes[1])
    for ax in axes:
        figures._legend_under(ax)
    figures._save(fig, path)


def kf_figures(results: Results, out: Path) -> list[FigureJob]:
    """The K_f sweep's figure of a results folder, where its runs vary the model's K_f."""
    kf = kf_table(results)
    if kf.empty or kf["model_K_f"].nunique() < 2:
        return []
    path = Path(out) / "kf_sweep.png"
    return [(plot_kf_sweep, (kf, path), {}, path)]


register_schemes(KIND, PAPER_SCHEMES, lag="the motor lag (20)")
register_section(
    KIND,
    "kf",
    "K_f uncertainty (fault-free runs)",
    kf_table,
    words="`nominal`: thresholds calibrated where the plant equals the model; "
    "`recalibrated`: on the mismatched plant's own fault-free run. `implied_K_f` is the "
    "K_f that the residual offset implies.",
    figures=kf_figures,
    captions={
        "kf_sweep": "Fault-free residual offset and time in alarm against K_f model / K_f true"
    },
)
register_sweep_labels(
    KIND, {"plant.K_f": "plant K_f [N/V]", "model.K_f": "design model K_f [N/V]"}
)
