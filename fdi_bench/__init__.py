"""fdi-bench: a benchmark for fault detection and isolation on a 3-DoF helicopter."""

from fdi_bench.detector import Detector, DetectorResult, Measurements, as_measurements
from fdi_bench.registry import _builtin_package, get_detector, list_detectors
from fdi_bench.scenario import Scenario, ScenarioError, list_scenarios, load_scenario
from fdi_bench.simulation import Trace, simulate

__version__ = "0.1.0"

__all__ = [
    "Detector",
    "DetectorResult",
    "Measurements",
    "Scenario",
    "ScenarioError",
    "Trace",
    "as_measurements",
    "get_detector",
    "list_detectors",
    "list_scenarios",
    "load_scenario",
    "simulate",
]

# Make ``fdi_bench.detectors`` importable in a source checkout too, so that pickled
# built-in detectors load in a fresh process.
_builtin_package()
