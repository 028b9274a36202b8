"""The helicopter's signals: the three angles, their rates, the front and back motors."""

from __future__ import annotations

from fdi_bench.sim.signals import Channel, Signal, SignalSpec

__all__ = ["HELICOPTER"]

HELICOPTER = SignalSpec(
    plant="Quanser 3-DoF helicopter (Perez-Ventura et al., 2020)",
    outputs=(
        Signal("eps", "rad", r"$\varepsilon$", "deg"),
        Signal("rho", "rad", r"$\rho$", "deg"),
        Signal("theta", "rad", r"$\theta$", "deg"),
    ),
    rates=(
        Signal("eps_dot", "rad/s", r"$\dot\varepsilon$", "deg/s"),
        Signal("rho_dot", "rad/s", r"$\dot\rho$", "deg/s"),
        Signal("theta_dot", "rad/s", r"$\dot\theta$", "deg/s"),
    ),
    channels=(Channel("front", "f", "V_f"), Channel("back", "b", "V_b")),
    classes=("none", "front", "back", "both"),  # the paper's names for the fault cases
)
