"""Finding evaluators: the built-in ``evaluators/`` folder, drop-in folders, entry points,
``module:Class``.

The same discovery as detectors (:mod:`fdi_bench.detect.registry`): every
``evaluators/*.py`` is imported as ``fdi_bench.evaluators.<module>`` and each
``Evaluator`` subclass with a ``name`` is registered, and so is every ``*.py`` of the
folders in ``$FDI_BENCH_EVALUATOR_PATH`` (``--evaluator-path``); installed packages
register classes in the entry-point group ``fdi_bench.evaluators``;
``"package.module:Class"`` works anywhere a name does. A module that fails to load
becomes a failed entry.
"""

from __future__ import annotations

from fdi_bench.detect.registry import Entry, Kind, builtin_entries, get_instance, list_entries
from fdi_bench.evaluate.evaluator import Evaluator
from fdi_bench.resources import EVALUATOR_PATH_ENV

__all__ = ["EVALUATORS", "list_evaluators", "get_evaluator", "builtin_names"]

EVALUATORS = Kind("evaluator", Evaluator, "evaluators", "fdi_bench.evaluators", EVALUATOR_PATH_ENV)


def list_evaluators() -> list[Entry]:
    """Every evaluator found, built-ins first, with failures and duplicates marked."""
    return list_entries(EVALUATORS)


def get_evaluator(name_or_spec: str | type, **params) -> Evaluator:
    """Instantiate an evaluator by name, ``module:Class`` or ``name[k=v,...]``, e.g.
    ``get_evaluator("cusum[k=0.25]")``. Keyword ``params`` override those in the spec."""
    return get_instance(name_or_spec, EVALUATORS, **params)


def builtin_names() -> set[str]:
    """Names of the built-in evaluators (the ``evaluators/`` folder only: no entry point
    is imported)."""
    return {e.name for e in builtin_entries(EVALUATORS) if e.ok}
