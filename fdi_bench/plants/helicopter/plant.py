"""The helicopter as a :class:`~fdi_bench.sim.plant.Plant`: :data:`PLANT`."""

from __future__ import annotations

import math

from fdi_bench.plants.helicopter.gains import GAIN_SETS
from fdi_bench.plants.helicopter.model import WORKSPACE, PlantParams, equilibrium_voltage
from fdi_bench.plants.helicopter.spec import HELICOPTER
from fdi_bench.sim.plant import Actuator, Plant

__all__ = ["Helicopter", "PLANT"]


class Helicopter(Plant):
    """The Quanser 3-DoF helicopter of Perez-Ventura et al. (2020) under CTA control."""

    kind = "helicopter"
    spec = HELICOPTER
    params = PlantParams  # Table 2
    gain_sets = GAIN_SETS  # Sections 5 and 7
    initial_state_deg = (3.0, 5.0, -2.0, 0.0, 0.0, 0.0)
    workspace = WORKSPACE  # Table 1
    actuator = Actuator(mu=0.2, V_max=12.0)  # (20), Table 1
    pulses = (4096, 4096, 8192)  # Section 7, per revolution
    report = "fdi_bench.plants.helicopter.report"
    kernels = ("fdi_bench.plants.helicopter.closed_loop",)
    # The detector conformance checks' short record: a back-motor fault half-way.
    check_scenario = {
        "id": "conformance",
        "description": "short record with a back-motor fault, for the conformance checks",
        "duration": 3.0,
        "dt": 1e-4,
        "sample_period": 1e-3,
        "faults": [{"motor": "back", "kind": "persistent", "gamma": 0.7, "start": 1.5}],
    }

    def check_params(self, params: PlantParams) -> str | None:
        if params.tau_g == 0:
            return (
                "masses and lengths give zero gravitational torque tau_g: the "
                "controller and residuals divide by it"
            )
        return None

    def check_gains(self, gains) -> tuple[str, str] | None:
        if gains.c <= 0:
            return "c", f"must be > 0, got {gains.c!r}"
        return None

    def check_initial_state(self, x0_deg) -> str | None:
        if abs(x0_deg[0]) > math.degrees(WORKSPACE["eps"]) or abs(x0_deg[1]) > math.degrees(
            WORKSPACE["rho"]
        ):
            return (
                "elevation must be within +-25 deg and pitch within "
                f"+-90 deg (Table 1), got {list(x0_deg)}"
            )
        return None

    def start(self, scenario, seed: int, salt: int | None = None):
        from fdi_bench.plants.helicopter.closed_loop import HelicopterRun

        return HelicopterRun(scenario, seed, salt)

    def linear_channels(self, model: PlantParams):
        """The elevation (8) and pitch-travel (12) channels
        (:func:`fdi_bench.plants.helicopter.linear.linear_channels`)."""
        from fdi_bench.plants.helicopter.linear import linear_channels

        return linear_channels(model)

    def study(self, scenario) -> dict[str, float]:
        """The K_f study (Section 5.1): a fault-free run's design and true K_f, and the
        model's tau_g / L_a, which turn the residual offset into the implied K_f."""
        return {
            "model_K_f": scenario.model.K_f,
            "plant_K_f": scenario.plant.K_f,
            "model_tau_g_over_L_a": scenario.model.tau_g / scenario.model.L_a,
        }

    def trim_input(self, params: PlantParams) -> float:
        """V_eq (32): each motor's voltage at the operating point of the true plant."""
        return equilibrium_voltage(params)


PLANT = Helicopter()
