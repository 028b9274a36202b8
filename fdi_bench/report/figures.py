"""Figures in the style of the paper: angles and voltages (Figs. 2-3), residuals (Fig. 4).

Every name a figure shows (outputs, inputs, channels, units) comes from the plant's signal
spec (:mod:`fdi_bench.report.sections`: the records' plant); a plant's own figures come
from its report module.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from fdi_bench.report.figure_registry import figure_jobs, is_figure_file, register_figure
from fdi_bench.report.sections import FigureJob, loaded_reports, plant_of, plant_report, spec_of
from fdi_bench.report.tables import tradeoff_table
from fdi_bench.score.results import Results, SeriesKey
from fdi_bench.sim.faults import FaultEvent
from fdi_bench.sim.signals import SignalSpec
from fdi_bench.storage import atomic_path

__all__ = [
    "remove_stale",
    "coinciding",
    "sweep_label",
    "plot_roc",
    "plot_trace",
    "plot_residuals",
    "plot_sampling",
    "plot_tradeoff",
    "shade_faults",
    "make_figures",
    "start_figures",
    "FigureDrawing",
    "CHANNEL_COLORS",
    "channel_colors",
]

# Each fault channel's colour, by its place in the plant's spec (then round again).
CHANNEL_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown")


def channel_colors(spec: SignalSpec | None = None) -> dict[str, str]:
    """The colour of each fault channel of ``spec`` (the default plant's), by name."""
    motors = (spec or spec_of()).motors
    return {m: CHANNEL_COLORS[i % len(CHANNEL_COLORS)] for i, m in enumerate(motors)}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def shade_faults(ax, events, t_end: float, colors: dict[str, str] | None = None) -> None:
    """Shade each fault interval on ``ax``, coloured by motor (``colors``: by channel
    name, :func:`channel_colors` of the default plant's spec if not given)."""
    colors = colors if colors is not None else channel_colors()
    seen = set()
    for ev in events:
        end = min(ev.end, t_end) if math.isfinite(ev.end) else t_end
        label = None if ev.motor in seen else f"{ev.motor} fault"
        seen.add(ev.motor)
        ax.axvspan(ev.start, end, color=colors[ev.motor], alpha=0.12, lw=0, label=label)


def _fixed_layout(fig, *, top: float, bottom: float, left: float = 0.8, right: float = 0.25,
                  hspace: float = 0.3, wspace: float = 0.25) -> None:  # fmt: skip
    """Margins in inches, for the figures drawn once per case (40 of a default run):
    ``tight_layout`` renders every label once more to measure it."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h,
                        hspace=hspace, wspace=wspace)  # fmt: skip


# zlib's fastest level: the same pixels, files about 12 % larger, and a default run's
# 44 PNGs take 6 % less CPU to save than at Pillow's default level (6).
PNG_COMPRESSION = 1


def _save(fig, path: str | Path, close: bool = True) -> None:
    plt = _pyplot()
    fmt = Path(path).suffix.lstrip(".") or "png"
    png = {"pil_kwargs": {"compress_level": PNG_COMPRESSION}} if fmt == "png" else {}
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=fmt, **png)
    if close:
        plt.close(fig)


def plot_trace(trace, path: str | Path) -> None:
    """The outputs (deg) and inputs over time, fault intervals shaded (Figs. 2-3)."""
    step = max(1, len(trace) // 20000)  # decimated to ~20k points a line, peaks visible
    spec = trace.spec
    title = f"{trace.scenario.id} (seed {trace.seed})"
    if trace.diverged:
        title += f": DIVERGED at {trace.diverged_at:.3f} s"
    plot_closed_loop(
        trace.time[::step],
        trace.states[::step, : len(spec.outputs)],
        trace.inputs[::step],
        trace.scenario.fault_events(),
        path,
        title=title,
        spec=spec,
    )


def plot_closed_loop(t, angles, inputs, events, path: str | Path, *, title: str = "",
                     reuse: bool = False, spec: SignalSpec | None = None) -> None:  # fmt: skip
    """The outputs (rad in, deg shown) and the inputs over time, faults shaded: a panel
    per output of ``spec`` (the default plant's), then one of every input. ``reuse``: on
    this process's kept figure of it (see :class:`_KeptFigure`), the same pixels."""
    spec = spec or spec_of()
    n = len(spec.outputs)
    colors = channel_colors(spec)

    def build():
        fig = _unmanaged(figsize=(9, 9))
        axes = fig.subplots(n + 1, 1, sharex=True)
        for ax, sig in zip(axes[:n], spec.outputs, strict=True):
            ax.set_ylabel(sig.axis_label())
            ax.grid(alpha=0.3)
        axes[n].set_ylabel(f"voltage [{spec.input_unit}]")
        axes[n].set_xlabel("time [s]")
        axes[n].grid(alpha=0.3)
        return _KeptFigure(fig, list(axes), {"top": 0.4, "bottom": 1.0, "hspace": 0.12})

    def draw(axes):
        t_end = float(t[-1]) if len(t) else 0.0
        for i, ax in enumerate(axes[:n]):
            ax.plot(t, np.degrees(angles[:, i]), lw=0.8, color="k")  # rad in, deg shown
            shade_faults(ax, events, t_end, colors)
        ax = axes[n]
        for i, c in enumerate(spec.channels):
            ax.plot(t, inputs[:, i], lw=0.7, color=colors[c.name], label=f"${c.input}$")
        shade_faults(ax, events, t_end, colors)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.25), fontsize=8, ncol=4)
        if title:
            axes[0].set_title(title)

    _draw_kept("closed_loop", (bool(title), spec), build, draw, path, reuse)


PANELS_PER_ROW = 3  # detectors side by side before the figure wraps


def plot_residual_panels(t, panels, events, path: str | Path, *, title: str = "",
                         reuse: bool = False, spec: SignalSpec | None = None) -> None:  # fmt: skip
    """One column per detector (wrapping after ``PANELS_PER_ROW``), a row per fault
    channel of ``spec`` (the default plant's): scores, +-thresholds, faults shaded.
    ``reuse``: on this process's kept figure of the same layout (see
    :class:`_KeptFigure`), the same pixels."""
    spec = spec or spec_of()
    m = len(spec.channels)
    colors = channel_colors(spec)
    n = len(panels)
    cols = max(1, min(n, PANELS_PER_ROW))
    blocks = -(-n // cols)

    def build():
        fig = _unmanaged(figsize=(max(9.0, 4.2 * cols + 1), 2.75 * m * blocks))
        grid = fig.subplots(m * blocks, cols, sharex=True, squeeze=False)
        for k in range(n, blocks * cols):  # empty places in the last row
            for i in range(m):
                grid[m * (k // cols) + i, k % cols].set_visible(False)
        cells = [grid[m * (k // cols) + i, k % cols] for k in range(n) for i in range(m)]
        for c, ax in enumerate(cells):  # per panel, a row per channel in the spec's order
            k, i = divmod(c, m)
            channel = spec.channels[i]
            ax.grid(alpha=0.3)
            if k % cols == 0:
                ax.set_ylabel(f"$R_{channel.short}$, {channel.name} score [{spec.score_unit}]")
            if i == m - 1:
                ax.set_xlabel("time [s]")
                ax.xaxis.set_tick_params(labelbottom=True)
        layout = {"top": 0.85 if title else 0.45, "bottom": 1.0, "hspace": 0.45,
                  "wspace": 0.3}  # fmt: skip
        return _KeptFigure(fig, cells, layout)

    def draw(cells):
        t_end = float(t[-1]) if len(t) else 0.0
        # Every panel's scores first, then every threshold line, then the shading: each
        # panel gets its artists in the same order, while the shared time axis is
        # autoscaled once per pass instead of once per panel (axhline reads the view).
        cell = [(ax, *panels[c // m], c % m) for c, ax in enumerate(cells)]
        for ax, _, scores, _, i in cell:
            ax.plot(t, scores[:, i], lw=0.6, color=colors[spec.motors[i]])
        for ax, _, _, thr, i in cell:
            if np.isfinite(thr[i]):
                ax.axhline(thr[i], color="k", ls="--", lw=0.8)
                ax.axhline(-thr[i], color="k", ls="--", lw=0.8)
        for ax, name, _, _, i in cell:
            shade_faults(ax, events, t_end, colors)
            if i == 0:
                ax.set_title(name, fontsize=9)
        fig = cells[0].figure
        if title:
            fig.suptitle(title)
        plt = _pyplot()
        drawn = any(np.isfinite(thr).any() for _, _, thr in panels)  # the legend lists it
        handles = _fault_handles(plt, events, colors) + [_threshold_handle(plt)] * drawn
        _shared_legend(fig, handles)

    _draw_kept("residuals", (n, cols, blocks, bool(title), spec), build, draw, path, reuse)


class _KeptFigure:
    """A figure's skeleton (axes, grid, labels), kept between calls and refilled with the
    calls that draw the data on a new figure of it, in the same order, on axes whose data
    and view limits and whose figure's margins are first put back to a new figure's: the
    limits, and so the pixels, come out as a new figure's (matplotlib's limits depend on
    the view and the axes' place at each artist's addition). The results folder's
    figures, one residual and one closed-loop figure per case, are all alike."""

    def __init__(self, fig, axes: list, layout: dict):
        self.fig, self.axes, self.layout = fig, axes, layout
        sp = fig.subplotpars  # a new figure's margins, which the data are added in
        self.margins = {k: getattr(sp, k) for k in ("left", "right", "bottom", "top",
                                                    "wspace", "hspace")}  # fmt: skip
        self.added: list = []  # the artists of the last fill

    def refill(self, draw) -> None:
        """Empty the axes, then ``draw(axes)`` as on a new figure, then lay it out."""
        from matplotlib.transforms import Bbox

        for a in self.added:
            a.remove()
        self.added = []
        self.fig.subplots_adjust(**self.margins)
        reset: set[int] = set()
        for ax in self.axes:
            ax.dataLim.set_points(Bbox.null().get_points())
            ax.ignore_existing_data_limits = True
            if id(ax) not in reset:  # a new axes' view, autoscaling left on; set once for
                ax.set_xlim(0.0, 1.0, auto=None)  # all that share the time axis
                reset.update(id(a) for a in ax.get_shared_x_axes().get_siblings(ax))
            ax.set_ylim(0.0, 1.0, auto=None)
        draw(self.axes)
        for ax in self.axes:  # the skeleton itself has none of these
            self.added += [*ax.lines, *ax.patches]
            if ax.legend_ is not None:
                self.added.append(ax.legend_)
        self.added += self.fig.legends
        _fixed_layout(self.fig, **self.layout)


_KEPT: dict[str, tuple[tuple, _KeptFigure]] = {}  # this process's kept figure per kind


def _draw_kept(kind: str, key: tuple, build, draw, path, reuse: bool) -> None:
    """Draw a figure of ``kind`` into ``path``: on the kept one when ``reuse`` and it has
    the layout ``key`` and the style of now, else on one ``build()`` makes."""
    _pyplot()  # the backend chosen, as for every figure here
    key = (*key, _rc_key())
    held = _KEPT.pop(kind, None) if reuse else None
    kept = held[1] if held is not None and held[0] == key else build()
    kept.refill(draw)  # a failed fill leaves nothing kept
    _save(kept.fig, path, close=False)
    if reuse:
        _KEPT[kind] = (key, kept)


def _unmanaged(figsize):
    """A figure pyplot does not hold (a kept one must not appear in a notebook's output,
    nor wait for ``plt.close``): the pixels of ``plt.figure``'s."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def _rc_key() -> str:
    """The style a kept figure was built in (rc parameters are read as artists are made)."""
    import matplotlib

    return repr(sorted(matplotlib.rcParams.items()))


def _fault_handles(plt, events, colors: dict[str, str]) -> list:
    """Legend entries for the shaded fault intervals, one per motor that has one."""
    from matplotlib.patches import Patch

    motors = list(dict.fromkeys(ev.motor for ev in events))
    return [Patch(color=colors[m], alpha=0.25, label=f"{m} motor faulty")
            for m in motors]  # fmt: skip


def _threshold_handle(plt):
    from matplotlib.lines import Line2D

    return Line2D([], [], color="k", ls="--", lw=0.8, label="±threshold (calibrated)")


def _shared_legend(fig, handles: list, ncol: int = 4) -> None:
    """One legend for the whole figure, under the panels."""
    if handles:
        fig.legend(handles=handles, loc="lower center", fontsize=8, frameon=False,
                   ncol=min(ncol, len(handles)))  # fmt: skip


# -- lines told apart ----------------------------------------------------------------------

MAX_LINES = 10  # curves in one panel of the ROC and delay figures; more: more panels
LINE_STYLES = ("-", "--", "-.", ":")
MARKERS = ("o", "s", "^", "D", "v")


def _look(i: int) -> tuple[str, str]:
    """The colour and line style of the ``i``-th curve of a figure: tab10's ten
    qualitative colours, then the ten again with the next line style, and so on."""
    import matplotlib
    from matplotlib.colors import to_hex

    colors = matplotlib.colormaps["tab10"].colors
    return to_hex(colors[i % len(colors)]), LINE_STYLES[i // len(colors) % len(LINE_STYLES)]


def _parts(items: list, size: int) -> list[list]:
    """``items`` in consecutive parts of at most ``size``, as even as they come."""
    n = max(1, -(-len(items) // size))
    cuts = [round(k * len(items) / n) for k in range(n + 1)]
    return [items[a:b] for a, b in zip(cuts, cuts[1:], strict=False)]


def _same_label(names: list[str], width: int = 48) -> str:
    """One legend label for curves drawn on top of each other: ``a = b = c``, broken
    into lines of about ``width`` characters between the names, never inside one."""
    lines = [names[0]]
    for n in names[1:]:
        if len(lines[-1]) + 3 + len(n) <= width:
            lines[-1] += f" = {n}"
        else:
            lines[-1] += " ="
            lines.append(n)
    return "\n".join(lines)


def _legend_under(ax, handles=None, *, ncol: int = 1, fontsize: float = 7, gap: float = 0.55):
    """``ax``'s legend under its x axis (its tick labels and label, ``gap`` inches), off
    the data; a constrained layout makes room for it."""
    from matplotlib.transforms import ScaledTranslation

    fig = ax.figure
    where = ax.transAxes + ScaledTranslation(0, -gap, fig.dpi_scale_trans)
    kw = {"handles": handles} if handles is not None else {}
    return ax.legend(**kw, loc="upper center", bbox_to_anchor=(0.5, 0.0), bbox_transform=where,
                     fontsize=fontsize, ncol=ncol, frameon=False)  # fmt: skip


def _legend_inches(labels: list[str], fontsize: float, ncol: int = 1) -> float:
    """About the height of a legend of ``labels`` (of several lines each, maybe)."""
    rows = _parts([lab.count("\n") + 1 for lab in labels], ncol) if ncol > 1 else None
    if rows:  # column-major: the tallest column
        lines = max(sum(c) for c in rows)
        entries = max(len(c) for c in rows)
    else:
        lines, entries = sum(lab.count("\n") + 1 for lab in labels), len(labels)
    return (lines * 1.25 + entries * 0.55 + 1.0) * fontsize / 72


ROC_COLUMNS = 4


def plot_roc(rocs: dict, path: str | Path, cases: list[str] | None = None,
             references: tuple[str, ...] | list[str] = (),
             motors: tuple[str, ...] | None = None) -> None:  # fmt: skip
    """ROC curves: panels per case (every case that has one, in ``cases`` order) and per
    motor it has curves of, one look (colour, line style) per entrant in every panel, and
    at most :data:`MAX_LINES` curves a panel with the chance diagonal: more entrants are
    spread over several panels of the case and motor, always the same ones in each. The
    ``references`` (an oracle's corner, a silent row's diagonal) are named, not drawn;
    the motors' panels in the order of ``motors`` (the default plant's channels)."""
    plt = _pyplot()
    from matplotlib.lines import Line2D

    found = list(dict.fromkeys(k.case for k in rocs))
    order = [c for c in (cases or []) if c in found] + [c for c in found if c not in (cases or [])]
    every = list(dict.fromkeys(k.detector for k in rocs))
    entrants = [d for d in every if d not in references]
    left_out = [d for d in every if d in references]
    look = {d: _look(i) for i, d in enumerate(entrants)}
    parts = _parts(entrants, MAX_LINES - 1)  # the diagonal is one line too
    rank = {m: i for i, m in enumerate(motors if motors is not None else spec_of().motors)}
    panels = []  # (title, keys)
    for case in order:
        motors = list(dict.fromkeys(k.motor for k in rocs if k.case == case))
        for motor in sorted(motors, key=lambda m: rank.get(m, len(rank))):
            for j, part in enumerate(parts):
                keys = [k for d in part for k in rocs
                        if (k.case, k.detector, k.motor) == (case, d, motor)]  # fmt: skip
                if keys:
                    which = f" ({j + 1} of {len(parts)})" if len(parts) > 1 else ""
                    panels.append((f"{case}\n{motor} motor{which}", keys))
    per_row = len(parts) * max(1, ROC_COLUMNS // len(parts))  # a case's parts side by side
    cols = max(1, min(per_row if len(parts) <= ROC_COLUMNS else ROC_COLUMNS, len(panels)))
    rows = -(-len(panels) // cols)
    handles = [Line2D([], [], color=look[d][0], ls=look[d][1], lw=1.2, label=d) for d in entrants]
    handles.append(Line2D([], [], color="0.6", ls=":", lw=0.8, label="chance"))
    ncol = min(4, len(handles))
    legend_h = _legend_inches([h.get_label() for h in handles] + ["title"] * bool(left_out), 7,
                              ncol)  # fmt: skip
    fig = plt.figure(figsize=(3.1 * cols, 3.1 * rows + legend_h + 0.2), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    for ax, (title, keys) in zip(axes.flat, panels, strict=False):
        for k in keys:
            color, ls = look[k.detector]
            ax.plot(rocs[k][0], rocs[k][1], ls, color=color, lw=1.0, label=k.detector)
        ax.plot([0, 1], [0, 1], color="0.6", lw=0.8, ls=":", label="chance")
        ax.set_title(title, fontsize=8)
        ax.set_xlabel("false-positive rate", fontsize=7)
        ax.set_ylabel("true-positive rate", fontsize=7)
        ax.tick_params(labelsize=7)
    title = f"not drawn: {', '.join(left_out)} (references)" if left_out else None
    fig.legend(handles=handles, loc="outside lower center", fontsize=7, frameon=False, ncol=ncol,
               title=title, title_fontsize=7)  # fmt: skip
    _save(fig, path)


def coinciding(curves: dict[str, np.ndarray], rtol: float = 1e-3) -> list[list[str]]:
    """Groups of names whose curves lie on top of each other (same length, equal within
    ``rtol`` of the curves' range), so that a figure can say so."""
    names = list(curves)
    groups: list[list[str]] = []
    for n in names:
        y = curves[n]
        for g in groups:
            ref = curves[g[0]]
            span = float(np.nanmax(np.abs(ref))) if np.isfinite(ref).any() else 0.0
            if ref.shape == y.shape and np.allclose(y, ref, rtol=0, atol=rtol * max(span, 1e-12),
                                                    equal_nan=True):  # fmt: skip
                g.append(n)
                break
        else:
            groups.append([n])
    return [g for g in groups if len(g) > 1]


# Axis labels for the scenario keys a sweep varies (a plant's report module adds those of
# its own parameters); another key is shown as written.
SWEEP_LABELS = {
    "gamma": "fault size: γ, applied over commanded voltage",
    "sample_period": "sample period [s]",
    "differentiator.discretization": "loop differentiator",
    "duration": "duration [s]",
    "start": "fault onset [s]",
}


def sweep_label(key: str, labels: dict[str, str] | None = None) -> str:
    """A human label for a swept scenario key such as ``faults[0].gamma``; ``labels``
    (the plant's, :func:`fdi_bench.report.sections.register_sweep_labels`) first, then
    :data:`SWEEP_LABELS`."""
    import re

    known = {**SWEEP_LABELS, **(labels or {})}
    m = re.fullmatch(r"faults\[(\d+)\]\.(\w+)", key)
    if m:
        base = known.get(m.group(2), m.group(2))
        return f"{base} (fault {int(m.group(1)) + 1})"
    return known.get(key, key)


def _delay_panels(rows: list[str], bases: list[str]):
    """The delay figure's panels (title, rows), each row's look (colour, line style) and
    the names its legend lists: one panel where the rows fit (a colour per detector, a
    style per evaluator), else a panel per evaluator, split to hold at most
    :data:`MAX_LINES`, and a look per detector."""
    evaluators = list(dict.fromkeys(d.partition(" + ")[2] for d in rows))
    if len(rows) <= MAX_LINES:
        look = {d: (_look(bases.index(d.split(" + ")[0]))[0],
                    LINE_STYLES[evaluators.index(d.partition(" + ")[2]) % len(LINE_STYLES)])
                for d in rows}  # fmt: skip
        return [("", rows)], look, rows
    panels = []
    for e in evaluators:
        mine = [d for d in rows if d.partition(" + ")[2] == e]
        parts = _parts(mine, MAX_LINES)
        for j, part in enumerate(parts):
            title = f"detector + {e}" if e else "detector + decision rule"
            which = f" ({j + 1} of {len(parts)})" if len(parts) > 1 else ""
            panels.append((title + which, part))
    base_look = {b: _look(i) for i, b in enumerate(bases)}
    return panels, {d: base_look[d.split(" + ")[0]] for d in rows}, bases


def plot_delay_vs_size(events, path: str | Path, labels: dict[str, str] | None = None) -> bool:
    """Median detection delay against the swept fault parameter, one line per row: a
    panel per evaluator (the rows ``detector + evaluator``; the detectors' own decision
    rule), at most :data:`MAX_LINES` a panel, each detector in one look in every panel;
    ``labels``: the plant's axis labels for its swept keys (see :func:`sweep_label`)."""
    plt = _pyplot()
    cols = [c for c in events.columns if c.startswith("sweep:")]
    if not cols:
        return False
    col = cols[0]
    ev = events[~events["reference"].astype(bool) & (events["calibration"] == "recalibrated")]
    ev = ev[ev[col].notna()]
    if ev.empty:
        return False
    values = list(dict.fromkeys(ev[col]))
    try:
        position = {v: float(v) for v in values}
        categorical = False
        values.sort(key=float)  # numbers in numeric order, never as text
    except (TypeError, ValueError):  # a sweep over text (e.g. feedback): one tick each
        position = {v: float(i) for i, v in enumerate(values)}
        categorical = True
    rows = list(dict.fromkeys(ev["detector"]))
    bases = list(dict.fromkeys(d.split(" + ")[0] for d in rows))
    panels, look, named = _delay_panels(rows, bases)
    ncols = min(2, len(panels))
    nrows = -(-len(panels) // ncols)
    legend_labels = [*bases, "no event detected (top edge)"]
    ncol = min(4 if ncols > 1 else 3, len(legend_labels))
    legend_h = _legend_inches(legend_labels, 7, ncol)
    fig = plt.figure(figsize=(9.5 if ncols == 1 else 12.0, 4.2 * nrows + legend_h + 0.3),
                     layout="constrained")  # fmt: skip
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    missed_any = False
    by_row = dict(list(ev.groupby("detector", sort=False)))
    for ax, (title, part) in zip(axes.flat, panels, strict=False):
        for det in part:
            pts = []
            for v, gg in by_row[det].groupby(col, sort=False):
                d = gg.loc[gg["detected"].astype(bool), "delay"]
                pts.append((position[v], float(d.median()) if len(d) else np.nan))
            pts.sort()
            x, y = (np.array(a, dtype=float) for a in zip(*pts, strict=True))
            color, ls = look[det]
            ax.plot(x, y, ls, marker="o", ms=4, label=det, color=color)
            miss = ~np.isfinite(y)
            if miss.any():  # no event detected at that size: a cross on the top edge
                missed_any = True
                ax.plot(x[miss], np.full(miss.sum(), 1.0), "x", color=color, ms=7,
                        transform=ax.get_xaxis_transform(), clip_on=False)  # fmt: skip
        if categorical:
            ax.set_xticks([position[v] for v in values], [str(v)[:20] for v in values])
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(sweep_label(col.removeprefix("sweep:"), labels))
        ax.set_ylabel("median detection delay [s]")
        ax.grid(alpha=0.3, which="both")
    shown = [ax for ax in axes.flat if ax.get_visible()]
    ys = [np.asarray(ln.get_ydata(), float) for ax in shown for ln in ax.get_lines()]
    if any(np.any(y > 0) for y in ys):
        axes.flat[0].set_yscale("log")  # (all delays 0, from rows that alarm at once: linear)
    from matplotlib.lines import Line2D

    first = {n: next(d for d in rows if n in (d, d.split(" + ")[0])) for n in named}
    handles = [Line2D([], [], color=look[first[n]][0], ls=look[first[n]][1], marker="o", ms=4,
                      label=n) for n in named]  # fmt: skip
    if missed_any:
        handles.append(Line2D([], [], color="k", marker="x", ls="",
                              label="no event detected (top edge)"))  # fmt: skip
    fig.legend(handles=handles, loc="outside lower center", fontsize=7, ncol=ncol,
               frameon=False)  # fmt: skip
    _save(fig, path)
    return True


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the points (rate, delay) that no other point beats on both (lower rate
    and lower delay, one of them strictly), in order of rate."""
    order = np.lexsort((points[:, 1], points[:, 0]))
    front, best = [], np.inf
    for i in order:
        if points[i, 1] < best:
            front.append(i)
            best = points[i, 1]
    return np.asarray(front, dtype=int)


HIGHLIGHT = 8  # rows drawn in colour per panel (the front's); the rest in grey
# The trade-off's x axis ends here (a false alarm every 3.6 s), or at 100 x the budget:
# further right every level alarms most of the time, and delays mean little.
MAX_RATE = 1e3


def plot_tradeoff(
    table: pd.DataFrame, path: str | Path, title: str = "", budget: float | None = None
) -> bool:
    """Mean detection delay (log) against false alarms per hour (log) as each row's level
    is swept, one panel per group with faults; False if there is none.

    The x axis starts at the lowest rate the group's healthy time resolves (one alarm in
    it; the budget's line further left if it lies below) and ends at :data:`MAX_RATE`; a
    level with no false alarm there is drawn at half the resolved rate, marked "0". The
    group's Pareto front (the lowest delay reached at each rate on the axis, over the
    levels at which a row detects every event) is the black step line; the rows it passes
    through are drawn in colour (at most :data:`HIGHLIGHT`), the others in grey.
    """
    plt = _pyplot()
    groups = [g for g, t in table.groupby("group", sort=False) if t["events"].max() > 0]
    if not groups:
        return False
    cols = min(3, len(groups))
    rows = math.ceil(len(groups) / cols)
    legend_h = _legend_inches(["row"] * (HIGHLIGHT + 3), 6.5, 2)  # under each panel
    fig = plt.figure(figsize=(5.4 * cols, (4.3 + legend_h + 0.3) * rows + 0.6),
                     layout="constrained")  # fmt: skip
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax, group in zip(axes.flat, groups, strict=False):
        g = table[table["group"] == group]
        hours = float(g["healthy_hours"].iloc[0])
        resolved = 1.0 / hours if hours > 0 else 1.0
        zero = 0.5 * resolved
        left = min(zero, budget or zero) / 1.5
        right = max(MAX_RATE, 100.0 * (budget or 0.0), 10.0 * resolved)
        g = g.assign(x=np.where(g["false_alarms"] > 0, g["false_alarms_per_hour"], zero))
        seen = g["x"] <= right
        every = g[seen & (g["detection_rate"] >= 1.0) & np.isfinite(g["mean_delay_s"])]
        if every.empty:
            every = g[seen & np.isfinite(g["mean_delay_s"])]
        pts = every[["x", "mean_delay_s"]].to_numpy(dtype=float)
        front = every.iloc[pareto_front(pts)] if len(pts) else every
        # In colour: the rows the front passes through, then those fastest at the
        # lowest rate they reach on the axis (the budget's side).
        lowest = every.sort_values(["x", "mean_delay_s"]).drop_duplicates("detector")
        fastest = lowest.sort_values(["mean_delay_s", "detector"])["detector"]
        on_front = list(dict.fromkeys([*front["detector"], *fastest]))[:HIGHLIGHT]
        for det, c in g.groupby("detector", sort=False):
            if det not in on_front:
                ax.plot(c["x"], c["mean_delay_s"], color="0.75", lw=0.7, zorder=1)
        for i, det in enumerate(on_front):
            c = g[g["detector"] == det]
            color, ls = _look(i)
            ax.plot(c["x"], c["mean_delay_s"], ls, color=color, lw=1.4, label=det, zorder=3)
        if len(front):
            ax.step(front["x"], front["mean_delay_s"], where="post", color="k", lw=1.0,
                    ls=(0, (1, 1)), label="Pareto front", zorder=4)  # fmt: skip
        if budget is not None:
            ax.axvline(budget, color="tab:red", lw=1.0, ls="--", label=f"budget {budget:g}/h")
        ax.axvline(resolved, color="0.4", lw=0.8, ls=":", label="1 alarm in the healthy time")
        ax.set_xscale("log")
        ax.set_xlim(left, right)
        shown = g.loc[seen, "mean_delay_s"].to_numpy(dtype=float)
        shown = shown[np.isfinite(shown) & (shown > 0)]
        if shown.size:  # the delays on the axis, not those of levels off it
            ax.set_yscale("log")
            ax.set_ylim(shown.min() / 1.5, shown.max() * 1.5)
        # else every delay is 0 (rows that alarm from the first sample): a linear axis
        _zero_tick(ax, zero, left, right)
        ax.set_title(f"{group} ({hours * 60:.1f} healthy min)", fontsize=9)
        ax.set_xlabel("false alarms per hour")
        ax.set_ylabel("mean detection delay [s]")
        ax.grid(alpha=0.3, which="both")
        _legend_under(ax, ncol=2, fontsize=6.5)
    for ax in list(axes.flat)[len(groups) :]:
        ax.set_visible(False)
    fig.suptitle(title or "delay against false-alarm rate, level swept")
    _save(fig, path)
    return True


def _zero_tick(ax, zero: float, left: float, right: float) -> None:
    """The log x axis's decades as ticks, and "0" at ``zero`` (where the levels with no
    false alarm are drawn), under the axis like the others; a decade too near it to be
    read beside it goes unlabelled."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    lo, hi = math.floor(math.log10(left)), math.ceil(math.log10(right))
    decades = [10.0**k for k in range(lo, hi + 1) if left <= 10.0**k <= right
               and abs(k - math.log10(zero)) > 0.3]  # fmt: skip
    ax.xaxis.set_major_locator(FixedLocator(sorted([*decades, zero])))
    ax.xaxis.set_major_formatter(
        FuncFormatter(
            lambda x, _: "0" if math.isclose(x, zero) else f"$10^{{{round(math.log10(x))}}}$"
        )
    )
    ax.xaxis.set_minor_formatter(NullFormatter())


SAMPLE_PERIOD = "sweep:sample_period"
DISCRETIZATION = "sweep:differentiator.discretization"


def plot_sampling(runs: pd.DataFrame, events: pd.DataFrame, path: str | Path) -> bool:
    """Estimate noise and median detection delay against the sample period (log-log),
    one line per detector, one column per discretization of the loop's differentiator;
    False if the runs sweep no sample period."""
    plt = _pyplot()
    if SAMPLE_PERIOD not in runs:
        return False
    keep = lambda df: df[  # noqa: E731 - decision-rule rows of the swept cases
        df[SAMPLE_PERIOD].notna()
        & ~df["reference"].astype(bool)
        & (df["calibration"] == "recalibrated")
        & ~df["detector"].str.contains(" + ", regex=False)
    ]
    runs = keep(runs)
    events = keep(events) if not events.empty and SAMPLE_PERIOD in events else events
    if runs.empty:
        return False
    loops = list(dict.fromkeys(runs[DISCRETIZATION])) if DISCRETIZATION in runs else [None]
    fig, axes = plt.subplots(2, len(loops), figsize=(4.6 * len(loops), 7.0), squeeze=False)
    dets = list(dict.fromkeys(runs["detector"]))
    look = {d: _look(i) for i, d in enumerate(dets)}
    for col, loop in enumerate(loops):
        r = runs if loop is None else runs[runs[DISCRETIZATION] == loop]
        e = events if loop is None or events.empty else events[events[DISCRETIZATION] == loop]
        for det, g in r.groupby("detector", sort=False):
            per = sorted(g[SAMPLE_PERIOD].astype(float).unique())
            noise = [g[g[SAMPLE_PERIOD].astype(float) == x]["estimate_noise_V"].median()
                     for x in per]  # fmt: skip
            color, ls = look[det]
            axes[0, col].plot(per, noise, ls, marker="o", color=color, label=det, lw=1.2)
            if not e.empty:
                ge = e[(e["detector"] == det) & e["detected"].astype(bool)]
                delay = [ge[ge[SAMPLE_PERIOD].astype(float) == x]["delay"].median() for x in per]
                axes[1, col].plot(per, delay, ls, marker="o", color=color, label=det, lw=1.2)
        title = "" if loop is None else f"loop differentiator: {loop}"
        for row, ylabel in enumerate(("dV noise, fault-free [V]", "median detection delay [s]")):
            ax = axes[row, col]
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("sample period [s]")
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3, which="both")
            ax.set_title(title, fontsize=9)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", fontsize=7, ncol=3, frameon=False)
    fig.tight_layout(rect=(0, 0.04 + 0.025 * math.ceil(len(labels) / 3), 1, 1))
    _save(fig, path)
    return True


def plot_residuals(
    frame,
    path: str | Path,
    *,
    title: str = "",
    events=(),
    thresholds: dict[str, float] | None = None,
    spec: SignalSpec | None = None,
) -> None:
    """The scores ``r_<channel>`` of one detector (Figs. 4, 8, 16), thresholds if given.

    Parameters
    ----------
    frame : DataFrame
        ``t`` and the scores, named by ``spec`` (the default plant's).
    path : str or Path
        The PNG file to write.
    title : str
        The figure's title.
    events : iterable of FaultEvent
        Fault intervals to shade.
    thresholds : dict of str to float, optional
        A threshold per channel name, drawn as +-lines.
    spec : SignalSpec, optional
        The plant's signal spec.
    """
    spec = spec or spec_of()
    t = frame["t"].to_numpy()
    step = max(1, len(t) // 20000)  # decimated to ~20k points a line
    scores = frame[list(spec.score_names)].to_numpy()[::step]
    thr = np.array([(thresholds or {}).get(m, np.nan) for m in spec.motors])
    plot_residual_panels(t[::step], [("", scores, thr)], events, path, title=title, spec=spec)


# ---------------------------------------------------------------------------------------
# The figures of a results folder


def _safe(label: str, width: int = 100) -> str:
    """A readable file-name part for the case ``label``, at most ``width`` characters.

    A swept case ``back-persistent[faults[0].gamma=0.65]`` gives
    ``back-persistent_gamma-0.65``: each change ``key=value`` as ``key-value`` after an
    underscore, the first fault's path ``faults[0].`` left out and another fault's written
    ``fault2.`` (so that the cases of one suite keep names of their own). Characters other
    than letters, digits, ``-``, ``_`` and ``.`` become ``_``; a longer name is cut and
    told apart by a short hash of the label."""
    import re

    m = re.fullmatch(r"([^\[\]]+)\[(.*)\]", label)
    if m:
        base, changes = m.group(1), m.group(2)
        parts, depth, cur = [], 0, ""
        for ch in changes:  # split at the commas between changes, not inside brackets
            depth += (ch == "[") - (ch == "]")
            if ch == "," and depth == 0:
                parts.append(cur)
                cur = ""
            else:
                cur += ch
        parts.append(cur)

        def change(part: str) -> str:
            key, eq, value = part.partition("=")
            key = re.sub(r"^faults\[0\]\.", "", key.strip())
            key = re.sub(r"faults\[(\d+)\]\.", lambda f: f"fault{int(f.group(1)) + 1}.", key)
            return f"{key}-{value.strip().strip(chr(39) + chr(34))}" if eq else key

        label_parts = [base, *(change(p) for p in parts)]
    else:
        label_parts = [label]

    def clean(part: str) -> str:
        part = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in part)
        return re.sub(r"_+", "_", part).strip("_")

    safe = "_".join(clean(p) for p in label_parts)
    if len(safe) <= width:
        return safe
    import hashlib

    return f"{safe[: width - 9]}-{hashlib.sha256(label.encode()).hexdigest()[:8]}"


def _case_events(rows: np.ndarray, motors: tuple[str, ...]) -> list[FaultEvent]:
    """Fault intervals from a case's ``events`` series: rows of (start, end or -1, motor
    index into ``motors``)."""
    return [FaultEvent(motors[int(m)], "", a, math.inf if b < 0 else b) for a, b, m in rows]


def remove_stale(folder: str | Path, drawn: list[Path]) -> list[str]:
    """Remove the figures of ``folder`` that a run into it did not draw (a case it no
    longer has, a name of an earlier version), and their thumbnails; the names removed.
    Only files named as this module names figures are touched."""
    from fdi_bench.report.thumbnails import FOLDER

    folder, keep = Path(folder), {Path(p).name for p in drawn}
    own = [stem for report in loaded_reports() for stem in report.captions]  # plants' own
    gone = []
    for p in sorted(folder.glob("*.png")):
        if p.name not in keep and is_figure_file(p.name, own) and p.is_file():
            p.unlink()
            gone.append(p.name)
    for p in sorted((folder / FOLDER).glob("*.png")):
        if p.name not in keep and p.is_file():
            p.unlink()
    return gone


def make_figures(
    results: Results,
    out: str | Path,
    jobs: int = 1,
    stats: dict | None = None,
    cache: bool | str | Path = True,
) -> list[Path]:
    """Draw every figure of a results folder from its records and series; the paths.

    With ``jobs`` > 1 the figures are drawn in that many processes at once (each figure
    is one job; the files and their order are the same). A figure already drawn from the
    same inputs is copied from the figure store (``cache``: True for the user cache's
    ``figures/``, a folder, or False to draw everything). ``stats``, if given, receives
    ``cpu_s`` (the CPU seconds the drawing took in the worker processes), ``drawn`` and
    ``reused``."""
    return start_figures(results, out, jobs, cache).result(stats)


def start_figures(
    results: Results, out: str | Path, jobs: int = 1, cache: bool | str | Path = True
) -> FigureDrawing:
    """:func:`make_figures` begun: with ``jobs`` > 1 the worker processes draw while the
    caller goes on (writing the tables, say); :meth:`FigureDrawing.result` waits for them.
    With one job the figures are drawn in :meth:`~FigureDrawing.result`."""
    return FigureDrawing(results, Path(out), jobs, cache)


class FigureDrawing:
    """Figures being drawn (see :func:`start_figures`)."""

    def __init__(self, results: Results, out: Path, jobs: int, cache: bool | str | Path):
        from fdi_bench.report.figure_cache import FigureCache, figure_key

        if cache is True:
            from fdi_bench.resources import cache_dir

            cache = cache_dir() / "figures"
        self._store = FigureCache(cache) if cache else None
        every = _figure_jobs(results, out)
        self._every = [job for job, _ in every]
        per_case = {id(job) for job, case in every if case}
        self._todo, self._reused = [], []
        plant = plant_report(results).module  # its figures' code is in their keys
        modules = (plant,) if plant else ()
        for job in self._every:
            key = figure_key(job[0], job[1], job[2], modules) if self._store else ""
            if self._store and self._store.fetch(key, job[3]):
                self._reused.append(job[3])
            else:
                self._todo.append((job, key))
        self._pool, self._futures = None, None
        if jobs > 1 and len(self._todo) > 1:
            from concurrent.futures import ProcessPoolExecutor

            from fdi_bench.processes import context, without_main
            from fdi_bench.scale.executors import worker_start

            # The workers start (and learn what __main__ is) while the jobs are submitted.
            with without_main():
                self._pool = ProcessPoolExecutor(
                    min(jobs, len(self._todo)), mp_context=context(), initializer=worker_start
                )
                try:
                    # The summary figures first: each takes several per-case figures' time,
                    # and one drawn last would keep a worker busy while the others idle.
                    futures: list = [None] * len(self._todo)
                    for i in sorted(range(len(futures)),
                                    key=lambda i: id(self._todo[i][0]) in per_case):  # fmt: skip
                        futures[i] = self._pool.submit(_draw, self._todo[i][0])
                    self._futures = futures
                except BaseException:
                    self.cancel()
                    raise

    def result(self, stats: dict | None = None) -> list[Path]:
        """Wait for the figures (or draw them, with one job); the paths, in a fixed order."""
        try:
            if self._futures is not None:
                drawn = [f.result() for f in self._futures]
            else:
                drawn = [_draw(job) for job, _ in self._todo]
        except BaseException:
            self.cancel()
            raise
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        if self._store:
            for (_, key), (path, ok, _, _) in zip(self._todo, drawn, strict=True):
                if ok and Path(path).is_file():
                    self._store.store(key, path)
        if stats is not None:  # the workers' CPU (this process's own, the caller measures)
            stats["cpu_s"] = sum(cpu for _, _, cpu, pid in drawn if pid != os.getpid())
            stats["drawn"] = sum(1 for _, ok, _, _ in drawn if ok)
            stats["reused"] = len(self._reused)
        done = set(self._reused) | {path for path, ok, _, _ in drawn if ok}
        return [job[3] for job in self._every if job[3] in done]  # in the jobs' order

    def cancel(self) -> None:
        """Stop drawing now (interrupted runs): the figures not yet drawn are dropped."""
        if self._pool is not None:
            from fdi_bench.processes import stop_pool

            stop_pool(self._pool)
            self._pool = None


def _draw(job) -> tuple[Path, bool, float, int]:
    """One figure job ``(function, args, kwargs, path)``: whether it drew its file, the
    CPU seconds it took and where it ran."""
    import matplotlib

    fn, args, kwargs, path = job
    t0 = time.process_time()
    # Titles at a fixed height: no figure here has labels above its axes to avoid, and
    # placing them automatically measures every axis's labels once more (the same pixels).
    with matplotlib.rc_context({"axes.titley": 1.0}):
        ok = fn(*args, **kwargs) is not False
    return path, ok, time.process_time() - t0, os.getpid()


def _figure_jobs(results: Results, out: Path) -> list[tuple[FigureJob, bool]]:
    """The figures of a results folder as jobs of :func:`_draw`, in a fixed order, each
    with whether it is a per-case figure's: every registered figure's
    (:mod:`fdi_bench.report.figure_registry`), the plant's own among them."""
    return figure_jobs(results, out, plant_report(results).figure_jobs(results, out))


def _suite_label(results: Results) -> str:
    version = results.meta.get("suite_version")
    return results.suite + (f" v{version}" if version is not None else "")


def _case_inputs(results: Results, case: str):
    """A case's time, fault events and spec, from its series."""
    s = results.series
    spec = plant_of(results).spec
    events = _case_events(s[SeriesKey("events", case)], spec.motors)
    return s[SeriesKey("time", case)], events, spec


def _seed(results: Results):
    return (results.meta.get("seeds") or [0])[0]


def _residuals_jobs(results: Results, out: Path, case: str):
    s = results.series
    dets = list(results.meta.get("detectors", []))
    panels = [
        (d, s[SeriesKey("scores", case, d)], s[SeriesKey("thr", case, d)])
        for d in dets
        if SeriesKey("scores", case, d) in s
    ]
    if panels:
        t, evs, spec = _case_inputs(results, case)
        p = out / f"residuals_{_safe(case)}.png"
        title = f"residuals: {case}, seed {_seed(results)} (suite {_suite_label(results)})"
        kwargs = {"title": title, "reuse": True, "spec": spec}
        yield plot_residual_panels, (t, panels, evs, p), kwargs, p


def _closed_loop_jobs(results: Results, out: Path, case: str):
    s = results.series
    t, evs, spec = _case_inputs(results, case)
    p = out / f"closed_loop_{_safe(case)}.png"
    title = f"closed loop: {case}, seed {_seed(results)} (suite {_suite_label(results)})"
    args = (t, s[SeriesKey("states", case)], s[SeriesKey("inputs", case)], evs, p)
    yield plot_closed_loop, args, {"title": title, "reuse": True, "spec": spec}, p


def _roc_jobs(results: Results, out: Path):
    rocs = {k: v for k, v in results.series.items() if k.kind == "roc"}
    if rocs:
        cases = list(dict.fromkeys(r["case"] for r in results.runs))
        refs = list(results.meta.get("references", []))
        kwargs = {"motors": plant_of(results).spec.motors}
        yield plot_roc, (rocs, out / "roc.png", cases, refs), kwargs, out / "roc.png"


def _tradeoff_jobs(results: Results, out: Path):
    trade = tradeoff_table(results)
    if not trade.empty:
        title = f"{results.suite}: delay against false-alarm rate, each row's level swept"
        budget = results.meta.get("false_alarm_budget")
        args = (trade, out / "tradeoff.png", title, budget)
        yield plot_tradeoff, args, {}, out / "tradeoff.png"


def _sampling_jobs(results: Results, out: Path):
    runs = pd.DataFrame(results.runs)
    if SAMPLE_PERIOD in runs:
        ev = pd.DataFrame(results.events)
        yield plot_sampling, (runs, ev, out / "sampling.png"), {}, out / "sampling.png"


def _delay_vs_size_jobs(results: Results, out: Path):
    ev = pd.DataFrame(results.events)
    if not ev.empty and (ev["sweep"].astype(str) != "").any():
        p = out / "delay_vs_size.png"
        plant = plant_report(results)
        labels = {"labels": dict(plant.sweep_labels)} if plant.sweep_labels else {}
        yield plot_delay_vs_size, (ev[ev["sweep"].astype(str) != ""], p), labels, p


# The built-in figures: the per-case ones (a thumbnail each in the page's gallery), then
# the summary ones in their order on the page (a plant's own at PLANT_ORDER, 35).
register_figure("residuals", _residuals_jobs, "Residuals of every detector with their "
                "thresholds, case {case} (faults shaded)", 0, per_case=True)  # fmt: skip
register_figure("closed_loop", _closed_loop_jobs,
                "Closed-loop angles and voltages, case {case} (faults shaded)", 1,
                per_case=True)  # fmt: skip
register_figure("roc", _roc_jobs, "ROC curves of |score|, one panel per case and motor", 10)
register_figure("tradeoff", _tradeoff_jobs, "Mean detection delay against false alarms per "
                "hour, each row's level swept", 20)  # fmt: skip
register_figure(
    "delay_vs_size", _delay_vs_size_jobs, "Median detection delay against the fault size", 30
)
register_figure(
    "sampling", _sampling_jobs, "Estimate noise and detection delay against the sample period", 40
)
