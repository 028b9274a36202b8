"""fdi-bench: a benchmark for fault detection and isolation on a 3-DoF helicopter."""

from fdi_bench.scenario import Scenario, ScenarioError, list_scenarios, load_scenario
from fdi_bench.simulation import Trace, simulate

__version__ = "0.1.0"

__all__ = ["Scenario", "ScenarioError", "Trace", "list_scenarios", "load_scenario", "simulate"]
