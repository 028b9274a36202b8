"""Continuous Twisting controllers (4): elevation (10)-(11) and pitch-travel (13)-(15).

The control laws are numba kernels (the closed loop calls them every sample);
``control_law``, a Python entry point to them, sits in front. The gain sets are in
``gains`` (no numba there: the report reads them through the plant).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fdi_bench.numerics import sign, spow, spow3
from fdi_bench.plants.helicopter.gains import CTAGains
from fdi_bench.plants.helicopter.model import PlantParams

__all__ = ["control_law", "mix", "cta_constants", "elevation_law", "pitch_travel_law"]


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
    m = cta_constants(model.as_array(), float(eps_bar))
    u_s, v1_dot = cta_elevation(float(angles[0]), float(rates[0]), v1, g, m)
    u_d, v2_dot = cta_pitch_travel(
        float(angles[1]), float(angles[2]), float(rates[1]), float(rates[2]), v2, g, m
    )
    return u_s, u_d, v1_dot, v2_dot


def mix(u_s: float, u_d: float) -> tuple[float, float]:
    """Motor voltages from the sum and difference inputs (5): V_f, V_b = (u_s +- u_d) / 2."""
    return 0.5 * (u_s + u_d), 0.5 * (u_s - u_d)


# ---------------------------------------------------------------------------------------
# Kernels. ``gains`` is ``CTAGains.as_array()``; ``model`` is ``PlantParams.as_array()``.


@njit(cache=True)
def cta_constants(model, eps_bar):
    """Model-derived constants of (10) and (14), computed once per run.

    [J_eps/(K_f L_a), tau_g sin(eps_bar)/J_eps, u_seq, a = tau_g cos(eps_bar)/J_theta,
    J_theta J_rho/(tau_g cos(eps_bar) K_f L_h)]
    """
    J_eps, J_rho, J_theta, K_f, L_a, L_h, tau_g = (
        model[0],
        model[1],
        model[2],
        model[3],
        model[4],
        model[5],
        model[6],
    )
    k = np.empty(5)
    k[0] = J_eps / (K_f * L_a)
    k[1] = tau_g * math.sin(eps_bar) / J_eps
    k[2] = -tau_g * math.cos(eps_bar) / (K_f * L_a)  # u_seq, the equilibrium feed-forward
    k[3] = tau_g * math.cos(eps_bar) / J_theta
    k[4] = J_theta * J_rho / (tau_g * math.cos(eps_bar) * K_f * L_h)
    return k


@njit(cache=True, inline="always")
def cta_elevation(eps, eps_dot, v1, gains, k):
    """Elevation CTA: returns u_s (10) and dv1/dt (11b); ``k`` from ``cta_constants``."""
    return elevation_law(eps, eps_dot, v1, gains[0], gains[1], gains[2], gains[3],
                         k[0], k[1], k[2])  # fmt: skip


@njit(cache=True, inline="always")
def elevation_law(eps, eps_dot, v1, k11, k12, k13, k14, k0, k1, k2):
    """:func:`cta_elevation` on plain floats (for the closed loop's inner loop)."""
    u1 = -k11 * spow3(eps, 1) - k12 * spow(eps_dot, 1, 2) + v1  # (11a)
    v1_dot = -k13 * sign(eps) - k14 * sign(eps_dot)  # (11b)
    u_s = k0 * (u1 + k1 * eps) + k2  # (10)
    return u_s, v1_dot


@njit(cache=True, inline="always")
def cta_pitch_travel(rho, theta, rho_dot, theta_dot, v2, gains, k):
    """Pitch-travel CTA on s = theta_dot + c theta: returns u_d (14) and dv2/dt (15b)."""
    return pitch_travel_law(rho, theta, rho_dot, theta_dot, v2, gains[4], gains[5], gains[6],
                            gains[7], gains[8], gains[9], gains[10], k[3], k[4])  # fmt: skip


@njit(cache=True, inline="always")
def pitch_travel_law(rho, theta, rho_dot, theta_dot, v2, k21, k22, k23, k24, k25, k26, c,
                     a, k4):  # fmt: skip
    """:func:`cta_pitch_travel` on plain floats (for the closed loop's inner loop)."""
    s = theta_dot + c * theta
    s1 = c * theta_dot + a * rho  # (13a)
    s2 = c * a * rho + a * rho_dot  # (13b)
    u2 = -k21 * spow(s, 1, 4) - k22 * spow3(s1, 1) - k23 * spow(s2, 1, 2) + v2
    v2_dot = -k24 * sign(s) - k25 * sign(s1) - k26 * sign(s2)  # (15b)
    u_d = k4 * (u2 - c * a * rho_dot)  # (14)
    return u_d, v2_dot
