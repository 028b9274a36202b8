"""A plant's own report content: the registry its report module fills.

The report is generic: its tables, words and figures know a plant only by its signal spec
(:attr:`fdi_bench.sim.plant.Plant.spec`). What belongs to one plant alone (the study of
a parameter of its paper, the schemes its paper designed, labels for the scenario keys
its sweeps vary) lives in the module that the plant names in
:attr:`~fdi_bench.sim.plant.Plant.report`. That module registers it here, at import:

- :func:`register_section`: a table with its title and words, shown in the Markdown
  report, the JSON and the page just before the clearing table, with figures of its own
  and their captions;
- :func:`register_schemes`: the detectors the plant's paper designed, which the findings
  compare the baselines against;
- :func:`register_sweep_labels`: axis labels for scenario keys its sweeps vary.

:func:`plant_report` finds a results folder's plant (``meta["plant"]``; folders written
before plants had kinds are the default plant's), imports its report module once by name
(with importlib: the report imports no plant module) and returns what it registered.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from fdi_bench.score.results import Results
from fdi_bench.sim.plant import DEFAULT_PLANT, Plant, get_plant
from fdi_bench.sim.signals import SignalSpec

__all__ = [
    "FigureJob",
    "Section",
    "Schemes",
    "PlantReport",
    "register_section",
    "register_schemes",
    "register_sweep_labels",
    "plant_kind",
    "plant_of",
    "spec_of",
    "plant_report",
    "loaded_reports",
]

# One figure to draw: (function, positional arguments, keyword arguments, its path). The
# function is called with the arguments and the file is written at the path; its inputs
# (the arguments, never the path) key it in the figure store.
FigureJob = tuple[Callable[..., Any], tuple, dict, Path]


@dataclass(frozen=True)
class Section:
    """One plant-specific section of the report.

    Parameters
    ----------
    name : str
        Its key in ``leaderboard.json`` and its anchor on the page.
    title : str
        Its heading (Markdown and page) and its entry in the page's contents.
    table : callable
        ``table(results) -> DataFrame``: the section's table, from the records.
    words : str
        A Markdown paragraph between the heading and the table in ``leaderboard.md``
        (``""``: none).
    figures : callable, optional
        ``figures(results, out) -> iterable of FigureJob``: the section's figures of a
        results folder ``out``, drawn with the others (and kept in the figure store).
    captions : mapping of str to str
        The caption of each of its figures, by file stem.
    """

    name: str
    title: str
    table: Callable[[Results], pd.DataFrame]
    words: str = ""
    figures: Callable[[Results, Path], Iterable[FigureJob]] | None = None
    captions: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Schemes:
    """The detectors a plant's paper designed, against which the findings set the
    baselines.

    Parameters
    ----------
    names : tuple of str
        The detectors' base names (their variants count as the same scheme).
    lag : str
        How the findings' words name the actuators' lag, which the paper's schemes leave
        out (a baseline with a ``mu`` > 0 models it).
    """

    names: tuple[str, ...]
    lag: str = "the actuator lag"


@dataclass
class PlantReport:
    """What one plant's report module registered."""

    kind: str
    sections: dict[str, Section] = field(default_factory=dict)
    schemes: Schemes | None = None
    sweep_labels: dict[str, str] = field(default_factory=dict)
    module: str = ""  # the module that registered it ("" for a plant without one)

    @property
    def captions(self) -> dict[str, str]:
        """The captions of every section's figures, by file stem."""
        return {k: v for s in self.sections.values() for k, v in s.captions.items()}

    def figure_jobs(self, results: Results, out: Path) -> list[FigureJob]:
        """Every section's figures of the folder ``out``, in the sections' order."""
        jobs: list[FigureJob] = []
        for s in self.sections.values():
            jobs += list(s.figures(results, out)) if s.figures else []
        return jobs


_REPORTS: dict[str, PlantReport] = {}
# The generic report's own keys in leaderboard.json and anchors on the page.
RESERVED = frozenset({"meta", "leaderboard", "leaderboard_own_level", "intermittent",
                      "closed_loop", "closed-loop", "targets", "headline", "headline_rule",
                      "not_ranked", "headline_own_level", "run", "notes", "cases",
                      "files"})  # fmt: skip


def _entry(plant: str) -> PlantReport:
    return _REPORTS.setdefault(plant, PlantReport(plant))


def register_section(
    plant: str,
    name: str,
    title: str,
    table: Callable[[Results], pd.DataFrame],
    *,
    words: str = "",
    figures: Callable[[Results, Path], Iterable[FigureJob]] | None = None,
    captions: Mapping[str, str] | None = None,
) -> Section:
    """Add a section to the report of the plant of kind ``plant`` (see :class:`Section`);
    a second one of the same ``name`` replaces the first, in its place. ValueError for a
    name the generic report uses itself (:data:`RESERVED`)."""
    if not name or name in RESERVED or name.startswith("figure-"):
        raise ValueError(f"a section cannot be named {name!r}: the report's own name")
    section = Section(name, title, table, words, figures, dict(captions or {}))
    _entry(plant).sections[name] = section
    return section


def register_schemes(plant: str, names: Iterable[str], lag: str = "the actuator lag") -> Schemes:
    """Name the detectors the paper of the plant ``plant`` designed (see :class:`Schemes`)."""
    schemes = Schemes(tuple(names), lag)
    _entry(plant).schemes = schemes
    return schemes


def register_sweep_labels(plant: str, labels: Mapping[str, str]) -> None:
    """Axis labels for the scenario keys (``model.X``, ``faults[0].gamma``'s last part)
    that the plant ``plant``'s sweeps vary; they take precedence over the generic ones."""
    _entry(plant).sweep_labels.update(labels)


def plant_kind(source: Results | Mapping[str, Any] | str | None) -> str:
    """The plant kind of a :class:`Results`, of its ``meta`` mapping, or given as is;
    the default plant for records written before plants had kinds."""
    if isinstance(source, str):
        return source
    meta = source.meta if isinstance(source, Results) else (source or {})
    kind = meta.get("plant", DEFAULT_PLANT)
    return kind if isinstance(kind, str) and kind else DEFAULT_PLANT


def plant_of(source: Results | Mapping[str, Any] | str | None = None) -> Plant:
    """The plant of a results folder's records (see :func:`plant_kind`)."""
    return get_plant(plant_kind(source))


def spec_of(source: Results | Mapping[str, Any] | str | None = None) -> SignalSpec:
    """The signal spec of a results folder's plant (see :func:`plant_kind`)."""
    return plant_of(source).spec


def plant_report(source: Results | Mapping[str, Any] | str | None = None) -> PlantReport:
    """What the plant of ``source`` (see :func:`plant_kind`) registers with the report:
    its report module, imported by name on first use, fills the entry."""
    plant = plant_of(source)
    if plant.report:
        importlib.import_module(plant.report)
    entry = _entry(plant.kind)
    entry.module = plant.report
    return entry


def loaded_reports() -> tuple[PlantReport, ...]:
    """Every plant report loaded in this process so far."""
    return tuple(_REPORTS.values())
