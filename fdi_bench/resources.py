"""Where the user-facing folders are: ``scenarios/`` and ``detectors/``.

In a source checkout they sit at the top level of the repository; a wheel maps them into
the package as ``fdi_bench/scenarios`` and ``fdi_bench/detectors`` (see pyproject.toml).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path

__all__ = ["package_folder", "scenario_dirs", "suite_dirs", "builtin_detectors", "builtin_package"]

_PKG = Path(__file__).resolve().parent


def package_folder(name: str) -> Path:
    """The built-in ``scenarios`` or ``detectors`` folder, installed or in a checkout."""
    inside = _PKG / name
    if inside.is_dir():
        return inside
    return _PKG.parent / name


def _extra_dirs(var: str) -> list[Path]:
    raw = os.environ.get(var, "")
    return [Path(p) for p in raw.split(os.pathsep) if p]


def scenario_dirs() -> list[Path]:
    """Folders searched for ``<id>.toml``: ``$FDI_BENCH_SCENARIO_PATH`` first, then built-ins."""
    return [*_extra_dirs("FDI_BENCH_SCENARIO_PATH"), package_folder("scenarios")]


def suite_dirs() -> list[Path]:
    return [d / "suites" for d in scenario_dirs()]


def builtin_package(folder: str = "detectors"):
    """``fdi_bench.<folder>`` (``detectors``, ``evaluators``): a real subpackage when
    installed, mapped in a checkout.

    Called when ``fdi_bench`` is imported, so that pickled built-ins load in a fresh
    process from a source checkout too.
    """
    name = f"fdi_bench.{folder}"
    if name in sys.modules:
        return sys.modules[name]
    path = package_folder(folder)
    if (path / "__init__.py").is_file():
        spec = importlib.util.spec_from_file_location(
            name, path / "__init__.py", submodule_search_locations=[str(path)]
        )
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        return mod
    return importlib.import_module(name)


def builtin_detectors():
    """``fdi_bench.detectors`` (see :func:`builtin_package`)."""
    return builtin_package("detectors")
