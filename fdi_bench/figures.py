"""Figures in the style of the paper: angles and voltages (Figs. 2-3), residuals (Fig. 4)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fdi_bench.storage import atomic_path

__all__ = ["plot_trace", "plot_residuals", "shade_faults"]

_MOTOR_COLORS = {"front": "tab:red", "back": "tab:blue"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def shade_faults(ax, events, t_end: float) -> None:
    """Shade each fault interval on ``ax``, coloured by motor."""
    seen = set()
    for ev in events:
        end = min(ev.end, t_end) if math.isfinite(ev.end) else t_end
        label = None if ev.motor in seen else f"{ev.motor} fault"
        seen.add(ev.motor)
        ax.axvspan(ev.start, end, color=_MOTOR_COLORS[ev.motor], alpha=0.12, lw=0, label=label)


def _save(fig, path: str | Path) -> None:
    plt = _pyplot()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".") or "png")
    plt.close(fig)


def plot_trace(trace, path: str | Path) -> None:
    """Angles (deg) and motor voltages (V) over time, fault intervals shaded (Figs. 2-3)."""
    plt = _pyplot()
    events = trace.scenario.fault_events()
    t = trace.time
    t_end = float(t[-1]) if len(t) else trace.scenario.duration
    # Plot at most ~20k points per line: a 10^6-sample trace decimated, peaks kept visible.
    step = max(1, len(t) // 20000)
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    names = [(r"$\varepsilon$", 0), (r"$\rho$", 1), (r"$\theta$", 2)]
    for ax, (name, i) in zip(axes[:3], names, strict=True):
        ax.plot(t[::step], np.degrees(trace.states[::step, i]), lw=0.8, color="k")
        ax.set_ylabel(f"{name} [deg]")
        shade_faults(ax, events, t_end)
        ax.grid(alpha=0.3)
    ax = axes[3]
    ax.plot(
        t[::step], trace.inputs[::step, 0], lw=0.7, color=_MOTOR_COLORS["front"], label="$V_f$"
    )
    ax.plot(t[::step], trace.inputs[::step, 1], lw=0.7, color=_MOTOR_COLORS["back"], label="$V_b$")
    shade_faults(ax, events, t_end)
    ax.set_ylabel("voltage [V]")
    ax.set_xlabel("time [s]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.25), fontsize=8, ncol=4)
    title = f"{trace.scenario.id} (seed {trace.seed})"
    if trace.diverged:
        title += f": DIVERGED at {trace.diverged_at:.3f} s"
    axes[0].set_title(title)
    fig.tight_layout()
    _save(fig, path)


def plot_residuals(
    frame,
    path: str | Path,
    *,
    title: str = "",
    events=(),
    thresholds: dict[str, float] | None = None,
) -> None:
    """Residuals r_front and r_back over time (Figs. 4, 8, 16), with thresholds if given."""
    plt = _pyplot()
    t = frame["t"].to_numpy()
    t_end = float(t[-1]) if len(t) else 0.0
    step = max(1, len(t) // 20000)
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    for ax, motor in zip(axes, ("front", "back"), strict=True):
        col = f"r_{motor}"
        ax.plot(t[::step], frame[col].to_numpy()[::step], lw=0.7, color=_MOTOR_COLORS[motor])
        if thresholds and motor in thresholds:
            thr = thresholds[motor]
            ax.axhline(thr, color="k", ls="--", lw=0.8)
            ax.axhline(-thr, color="k", ls="--", lw=0.8)
        shade_faults(ax, events, t_end)
        ax.set_ylabel(f"$R_{motor[0]}$")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    _save(fig, path)
