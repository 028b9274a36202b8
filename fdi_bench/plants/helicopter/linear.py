"""The helicopter's linear design model as decoupled channels (Section 3).

The linearization (6) splits into the elevation subsystem (8), input
u_s = V_f + V_b - u_seq (5), output eps, and the pitch-travel subsystem (12), input
u_d = V_f - V_b, outputs rho and theta. The unknown inputs f_s and f_d that an observer
estimates on them (the paper's sliding-mode UIOs, (24), (28)) are isolated by (29):
R_f = f_s + f_d and R_b = f_s - f_d, twice the volts lost per motor (Table 3), so that
dV = R / 2.
"""

from __future__ import annotations

import control

from fdi_bench.plants.helicopter.model import (
    PlantParams,
    elevation_subsystem,
    equilibrium_input,
    pitch_travel_subsystem,
)
from fdi_bench.sim.plant import LinearChannel

__all__ = ["linear_channels"]


def linear_channels(model: PlantParams) -> tuple[LinearChannel, LinearChannel]:
    """The elevation (8) and pitch-travel (12) channels of ``model``, about the operating
    point eps_bar = 0."""
    elev = elevation_subsystem(model)
    elev = control.ss(elev.A, elev.B, elev.C, elev.D, states=["eps", "eps_dot"], name="elevation")
    pitch = pitch_travel_subsystem(model)
    pitch = control.ss(
        pitch.A, pitch.B, pitch.C, pitch.D,
        states=["rho", "theta", "rho_dot", "theta_dot"], name="pitch-travel",
    )  # fmt: skip
    return (
        LinearChannel(
            name="elevation",
            system=elev,
            outputs=(0,),  # eps
            mixing=(1.0, 1.0),  # u_s = V_f + V_b - u_seq (5)
            offset=equilibrium_input(model),
            scores=(1.0, 1.0),  # f_s in R_f and R_b (29)
            estimates=(0.5, 0.5),  # dV = R / 2 (Table 3)
        ),
        LinearChannel(
            name="pitch-travel",
            system=pitch,
            outputs=(1, 2),  # rho, theta
            mixing=(1.0, -1.0),  # u_d = V_f - V_b (5)
            offset=0.0,
            scores=(1.0, -1.0),  # f_d in R_f and R_b (29)
            estimates=(0.5, -0.5),
        ),
    )
