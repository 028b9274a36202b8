"""fdi-bench: a benchmark for fault detection and isolation on a 3-DoF helicopter.

The public API is importable from here; each name is loaded on first use, so that
``import fdi_bench.report`` (say) does not pull in numba and the simulator.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from fdi_bench.resources import builtin_package as _builtin_package
from fdi_bench.resources import refresh_dropins as _refresh_dropins
from fdi_bench.resources import use_numba_cache_dir as _use_numba_cache_dir
from fdi_bench.version import __version__ as __version__

_use_numba_cache_dir()  # before any kernel is compiled or loaded

_API = {
    "Detector": "fdi_bench.detect.detector",
    "DetectorResult": "fdi_bench.detect.detector",
    "StreamInfo": "fdi_bench.detect.detector",
    "Measurements": "fdi_bench.detect.measurements",
    "as_measurements": "fdi_bench.detect.measurements",
    "get_detector": "fdi_bench.detect.registry",
    "list_detectors": "fdi_bench.detect.registry",
    "check_detector": "fdi_bench.detect.checks",
    "Evaluator": "fdi_bench.evaluate.evaluator",
    "get_evaluator": "fdi_bench.evaluate.registry",
    "list_evaluators": "fdi_bench.evaluate.registry",
    "check_evaluator": "fdi_bench.evaluate.checks",
    "Scenario": "fdi_bench.sim.scenario",
    "load_scenario": "fdi_bench.sim.scenario",
    "list_scenarios": "fdi_bench.sim.scenario",
    "ScenarioError": "fdi_bench.tomlfile",
    "Trace": "fdi_bench.sim.trace",
    "simulate": "fdi_bench.sim.simulation",
    "simulate_chunks": "fdi_bench.sim.simulation",
    "Plant": "fdi_bench.sim.plant",
    "get_plant": "fdi_bench.sim.plant",
    "register_plant": "fdi_bench.sim.plant",
    "plant_kinds": "fdi_bench.sim.plant",
    "Suite": "fdi_bench.bench.suite",
    "load_suite": "fdi_bench.bench.suite",
    "suite_from_dict": "fdi_bench.bench.suite",
    "run_suite": "fdi_bench.bench.harness",
    "Results": "fdi_bench.score.results",
}

__all__ = [
    "Detector",
    "DetectorResult",
    "Measurements",
    "Plant",
    "Results",
    "Scenario",
    "ScenarioError",
    "StreamInfo",
    "Suite",
    "Trace",
    "as_measurements",
    "check_detector",
    "get_detector",
    "get_plant",
    "list_detectors",
    "list_scenarios",
    "load_scenario",
    "load_suite",
    "plant_kinds",
    "register_plant",
    "run_suite",
    "simulate",
    "simulate_chunks",
    "suite_from_dict",
]

if TYPE_CHECKING:  # pragma: no cover
    from fdi_bench.bench.harness import run_suite
    from fdi_bench.bench.suite import Suite, load_suite, suite_from_dict
    from fdi_bench.detect.checks import check_detector
    from fdi_bench.detect.detector import Detector, DetectorResult, StreamInfo
    from fdi_bench.detect.measurements import Measurements, as_measurements
    from fdi_bench.detect.registry import get_detector, list_detectors
    from fdi_bench.score.results import Results
    from fdi_bench.sim.plant import Plant, get_plant, plant_kinds, register_plant
    from fdi_bench.sim.scenario import Scenario, list_scenarios, load_scenario
    from fdi_bench.sim.simulation import simulate, simulate_chunks
    from fdi_bench.sim.trace import Trace
    from fdi_bench.tomlfile import ScenarioError


def __getattr__(name: str):
    if name in _API:
        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fdi_bench' has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_API})


# Make ``fdi_bench.detectors`` and ``fdi_bench.evaluators`` importable in a source
# checkout too, so that pickled built-ins load in a fresh process.
_builtin_package("detectors")
_builtin_package("evaluators")
_refresh_dropins()  # so that pickled drop-ins load in any process
