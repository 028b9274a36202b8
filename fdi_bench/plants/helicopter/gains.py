"""Gains of the Continuous Twisting controllers (11), (15): the paper's two sets."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np

__all__ = ["CTAGains", "GAIN_SETS", "get_gains"]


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
