"""The results folder's figures: one registry of what draws each, its caption and its
place on the page.

A figure is registered once, with :func:`register_figure`: its name (the file's stem, or
for a figure drawn once per case the stem's prefix), the function that makes its drawing
jobs from a results folder's records, its caption and its order. The drawing
(:mod:`fdi_bench.report.figures`), the page's figures with their captions and order
(:mod:`fdi_bench.report.html`) and the clearing of figures a rerun no longer draws all
read it; every built-in figure is registered so (in :mod:`fdi_bench.report.figures`).
A plant's own figures come with its report sections
(:func:`fdi_bench.report.sections.register_section`), drawn and shown among the summary
figures at :data:`PLANT_ORDER`.

Adding a figure::

    def draw_runs(runs, path):  # plot, then save the PNG at path (False: nothing drawn)
        ...

    def runs_jobs(results, out):  # jobs: (function, its arguments, keywords, the path)
        path = out / "runs_per_case.png"
        return [(draw_runs, (pd.DataFrame(results.runs), path), {}, path)]

    register_figure("runs_per_case", runs_jobs, caption="Runs per case", order=25)
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from fdi_bench.report.sections import FigureJob
from fdi_bench.score.results import Results

__all__ = [
    "Figure",
    "FIGURES",
    "PLANT_ORDER",
    "register_figure",
    "unregister_figure",
    "summary_figures",
    "per_case_figures",
    "figure_caption",
    "page_order",
    "per_case_prefix",
    "is_figure_file",
]

# Where a plant's own figures (its report sections') stand among the summary figures:
# after the delays against the fault size, before the sampling study.
PLANT_ORDER = 35.0


@dataclass(frozen=True)
class Figure:
    """One registered figure of a results folder.

    Parameters
    ----------
    name : str
        The file's stem (``NAME.png``); for a per-case figure, the prefix of its files
        (``NAME_CASE.png``, ``CASE`` the case's file-name part).
    draw : callable
        ``draw(results, out)`` -> iterable of :data:`~fdi_bench.report.sections.FigureJob`
        (function, arguments, keyword arguments, path), the figure's drawing jobs in the
        folder ``out`` (none: nothing to draw for these records); for a per-case figure,
        ``draw(results, out, case)``, called for every case with series.
    caption : str
        Its caption on the page; a per-case figure's may name the case as ``{case}``.
    order : float
        Its place among the summary figures (lower first; equal orders in registration
        order), or among a case's figures in the gallery.
    per_case : bool
        Drawn once per case (a thumbnail each in the page's gallery, by case) rather than
        once per folder (shown whole).
    """

    name: str
    draw: Callable[..., Iterable[FigureJob]]
    caption: str
    order: float = 100.0
    per_case: bool = False


FIGURES: dict[str, Figure] = {}


def register_figure(
    name: str,
    draw: Callable[..., Iterable[FigureJob]],
    caption: str,
    order: float = 100.0,
    *,
    per_case: bool = False,
) -> Figure:
    """Register a figure (see :class:`Figure`); a second one of the same ``name``
    replaces the first. ValueError for a name that is no file-name part."""
    if not name or any(not (ch.isalnum() or ch in "-_") for ch in name):
        raise ValueError(f"a figure's name is a file-name part (letters, digits, - and _), "
                         f"not {name!r}")  # fmt: skip
    figure = Figure(name, draw, caption, float(order), per_case)
    FIGURES.pop(name, None)
    FIGURES[name] = figure
    return figure


def unregister_figure(name: str) -> None:
    FIGURES.pop(name, None)


def _ordered(figures: Iterable[Figure]) -> list[Figure]:
    return sorted(figures, key=lambda f: f.order)  # stable: registration order breaks ties


def summary_figures() -> list[Figure]:
    """The figures drawn once per folder, in their order on the page."""
    return _ordered(f for f in FIGURES.values() if not f.per_case)


def per_case_figures() -> list[Figure]:
    """The figures drawn once per case, in their order within a case."""
    return _ordered(f for f in FIGURES.values() if f.per_case)


def per_case_prefix(stem: str) -> Figure | None:
    """The per-case figure whose files ``stem`` (``NAME_CASE``) is one of, if any (the
    longest name that matches); None for a summary figure's own stem."""
    if stem in FIGURES and not FIGURES[stem].per_case:
        return None
    found = [f for f in per_case_figures() if stem.startswith(f"{f.name}_")]
    return max(found, key=lambda f: len(f.name)) if found else None


def figure_caption(
    name: str, cases: Mapping[str, str], plant: Mapping[str, str] | None = None
) -> str:
    """A caption for a figure file of a results folder.

    Parameters
    ----------
    name : str
        The file's name, ``STEM.png``.
    cases : mapping of str to str
        The folder's cases by the file-name part of their label.
    plant : mapping of str to str, optional
        The captions of the plant's own figures, by stem (``plant_report(...).captions``).
    """
    stem = name.removesuffix(".png")
    figure = FIGURES.get(stem)
    if figure is not None and not figure.per_case:
        return figure.caption
    if plant and stem in plant:
        return plant[stem]
    figure = per_case_prefix(stem)
    if figure is not None:
        part = stem.removeprefix(f"{figure.name}_")
        return figure.caption.format(case=cases.get(part, part))
    return stem


def page_order(name: str, plant: tuple[str, ...] = ()) -> tuple:
    """Where a figure file goes on the page: the summary figures by their order (the
    plant's own, ``plant`` by stem in its order, at :data:`PLANT_ORDER`), then the
    per-case ones by case and their order within it, then any other file by name."""
    stem = name.removesuffix(".png")
    summary = summary_figures()
    figure = FIGURES.get(stem)
    if figure is not None and not figure.per_case:
        return (0, figure.order, summary.index(figure), "")
    if stem in plant:
        return (0, PLANT_ORDER, len(summary), str(plant.index(stem)).zfill(6))
    figure = per_case_prefix(stem)
    if figure is not None:
        part = stem.removeprefix(f"{figure.name}_")
        return (1, 0, part, per_case_figures().index(figure))
    return (1, 0, stem, len(FIGURES))


def is_figure_file(name: str, plant: Iterable[str] = ()) -> bool:
    """Whether the PNG file ``name`` is named as a registered figure's (or one of the
    plant stems ``plant``): the files a rerun that no longer draws them may remove."""
    stem = name.removesuffix(".png")
    if not name.endswith(".png"):
        return False
    if stem in set(plant) or (stem in FIGURES and not FIGURES[stem].per_case):
        return True
    return per_case_prefix(stem) is not None


def figure_jobs(
    results: Results, out: Path, plant_jobs: Iterable[FigureJob] = ()
) -> list[tuple[FigureJob, bool]]:
    """Every registered figure's drawing jobs for the folder ``out``, each with whether it
    is a per-case figure's: the per-case figures case by case, then the summary figures
    in their order, the plant's own (``plant_jobs``) at :data:`PLANT_ORDER`."""
    jobs: list[tuple[FigureJob, bool]] = []
    for case in results.cases_with_series():
        for figure in per_case_figures():
            jobs += [(job, True) for job in figure.draw(results, out, case)]
    plant_done = False
    for figure in summary_figures():
        if not plant_done and figure.order > PLANT_ORDER:
            jobs += [(job, False) for job in plant_jobs]
            plant_done = True
        jobs += [(job, False) for job in figure.draw(results, out)]
    if not plant_done:
        jobs += [(job, False) for job in plant_jobs]
    return jobs
