"""Continuous Twisting controllers (4): elevation (10)-(11) and pitch-travel (13)-(15).

The control laws themselves are compiled in ``fdi_bench._kernels`` (the simulator calls
them every sample); this module holds the gain sets and a Python entry point to them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from fdi_bench import _kernels
from fdi_bench.plant import PlantParams

__all__ = ["CTAGains", "GAIN_SETS", "get_gains", "control_law", "mix"]


@dataclass(frozen=True)
class CTAGains:
    """Gains of the elevation CTA (k11..k14) and pitch-travel CTA (k21..k26), and c."""

    k11: float
    k12: float
    k13: float
    k14: float
    k21: float
    k22: float
    k23: float
    k24: float
    k25: float
    k26: float
    c: float = 0.5

    def as_array(self) -> np.ndarray:
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=np.float64)

    def replace(self, **changes: float) -> CTAGains:
        return replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


GAIN_SETS: dict[str, CTAGains] = {
    # Section 5 (simulation)
    "simulation": CTAGains(1.2, 2.2, 0.1, 0.0, 3.0, 5.0, 8.0, 0.3, 0.0, 0.0),
    # Section 7 (experimental rig)
    "experimental": CTAGains(4.0, 14.0, 0.2, 0.0, 10.0, 14.0, 28.0, 0.2, 0.0, 0.0),
}


def get_gains(name: str) -> CTAGains:
    """Look a gain set up by name (``simulation`` or ``experimental``)."""
    try:
        return GAIN_SETS[name]
    except KeyError:
        raise ValueError(
            f"unknown gain set {name!r}; allowed: {', '.join(sorted(GAIN_SETS))}"
        ) from None


def control_law(
    angles,
    rates,
    v1: float,
    v2: float,
    gains: CTAGains,
    model: PlantParams,
    eps_bar: float = 0.0,
) -> tuple[float, float, float, float]:
    """Evaluate both CTA laws once.

    Parameters
    ----------
    angles, rates : sequence of 3 floats
        (eps, rho, theta) and their rates, as fed back to the controller.
    v1, v2 : float
        Integral states of (11b) and (15b).

    Returns
    -------
    u_s, u_d, dv1/dt, dv2/dt
    """
    g = gains.as_array()
    m = _kernels.cta_constants(model.as_array(), float(eps_bar))
    u_s, v1_dot = _kernels.cta_elevation(float(angles[0]), float(rates[0]), v1, g, m)
    u_d, v2_dot = _kernels.cta_pitch_travel(
        float(angles[1]), float(angles[2]), float(rates[1]), float(rates[2]), v2, g, m
    )
    return u_s, u_d, v1_dot, v2_dot


def mix(u_s: float, u_d: float) -> tuple[float, float]:
    """Motor voltages from the sum and difference inputs (5): V_f, V_b = (u_s +- u_d) / 2."""
    return 0.5 * (u_s + u_d), 0.5 * (u_s - u_d)
