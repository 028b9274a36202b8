"""The paper's scheme (Section 4): differentiator residuals (17)-(18), filtered by (31)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fdi_bench.detect.detector import Detector, Measurements, StreamInfo
from fdi_bench.numerics import kernel_input, lowpass
from fdi_bench.sim.differentiator import LevantDifferentiator, diff_step, levant3_euler


class DiffResidual(Detector):
    """Residual-based FDI with a Levant differentiator (Perez-Ventura et al., Section 4).

    A differentiator of order ``order`` (19) on eps and rho gives their second derivatives;
    the residuals (17a)-(17b) use the design model; R_f = R_eps + R_rho and
    R_b = R_eps - R_rho (18) are filtered by (31). At steady state each equals twice the
    difference between the voltage reaching that motor and the commanded one (Table 3), so
    the estimates ``dV_front``, ``dV_back`` are R / 2 in volts.

    Parameters
    ----------
    mu_F : float
        Time constant of the filter (31) in seconds; 0 means unfiltered.
    L : float
        Differentiator scaling for both channels (the paper: 300).
    order : int
        Differentiator order, 2 to 5 (the paper: 3).
    discretization : {"euler", "livne-levant", "implicit"}
        How the differentiator is advanced per sample (the paper: explicit Euler; see
        :mod:`fdi_bench.sim.differentiator`).
    K_f : float, optional
        Force-voltage constant to design with; default: the data's model.
    model : dict, optional
        Other model parameters to override (names of ``PlantParams``).
    """

    name = "diff-residual"
    estimate_names = ("dV_front", "dV_back")
    plants = ("helicopter",)  # its model (1a)-(1c), angles and motors
    model_overrides = ("K_f",)

    def __init__(
        self, *, mu_F=0.2, L=300.0, order=3, discretization="euler", K_f=None, model=None
    ):
        self.mu_F = mu_F
        self.L = L
        self.order = order
        self.discretization = discretization
        self.K_f = K_f
        self.model = model

    def _reset(self, info: StreamInfo) -> None:
        if not (
            isinstance(self.order, int)
            and not isinstance(self.order, bool)
            and 2 <= self.order <= 5
        ):
            raise ValueError(f"{self.display_name}: order must be an integer from 2 to 5")
        self._check_number("mu_F")
        L = self._check_number("L", strict=True)
        try:
            diff = LevantDifferentiator(
                order=self.order, L=[L, L], h=info.dt, discretization=self.discretization
            )
        except ValueError as exc:
            raise ValueError(f"{self.display_name}: {exc}") from None
        # Kernel arguments: the state (z, [started, R_f, R_b], work) and the design.
        self._st = (diff.z, np.zeros(3), np.empty(self.order + 1))
        self._design = (diff.coef, self._design_model(info).as_array())
        self._scalars = np.array([diff.h, float(self.mu_F), float(diff.scheme)])
        self._order = diff.order

    def _update(self, t: float, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        return diff_residual_run(
            kernel_input(y[None, :3]),
            kernel_input(u[None, :2]),
            self._st,
            self._design,
            self._order,
            self._scalars,
        )[0]

    def _run(self, meas: Measurements) -> np.ndarray:
        return diff_residual_run(
            kernel_input(meas.angles),
            kernel_input(meas.inputs),
            self._st,
            self._design,
            self._order,
            self._scalars,
        )


# ---------------------------------------------------------------------------------------
# Kernel: ``update`` runs it on one sample, so that the two agree bit for bit. The loop is
# written out (no helper that takes arrays): numba compiles such calls to slower code.


@njit(cache=True, error_model="numpy")
def diff_residual_run(angles, inputs, st, design, order, scalars):
    """Residuals (17a)-(17b), isolation (18a)-(18b) and filter (31) per sample; returns
    (n, 4) = [R_f, R_b, dV_f, dV_b] with dV = R / 2.

    ``st`` = (z: differentiators on eps and rho, 2 x order+1; [started, R_f, R_b]; work),
    updated in place; ``design`` = (Levant gains per channel, model as
    ``PlantParams.as_array``); ``scalars`` = [h, mu_F, discretization code].
    """
    z, state, work = st
    coef, model = design
    h, mu_F = scalars[0], scalars[1]
    scheme = int(scalars[2])
    J_eps, J_rho, K_f, L_a, L_h, tau_g = model[0], model[1], model[3], model[4], model[5], model[6]
    fast = scheme == 0 and order == 3  # the paper's differentiator, on floats
    # The state in floats while the loop runs (the compiler would store and reload arrays
    # beside the outputs at every sample); written back at the end.
    started, rf, rb = state[0], state[1], state[2]  # rf, rb: R_f, R_b filtered by (31)
    a0 = a1 = a2 = a3 = b0 = b1 = b2 = b3 = 0.0  # z rows: eps, rho
    ca0 = ca1 = ca2 = ca3 = cb0 = cb1 = cb2 = cb3 = 0.0  # their gains
    if fast:
        a0, a1, a2, a3 = z[0, 0], z[0, 1], z[0, 2], z[0, 3]
        b0, b1, b2, b3 = z[1, 0], z[1, 1], z[1, 2], z[1, 3]
        ca0, ca1, ca2, ca3 = coef[0, 0], coef[0, 1], coef[0, 2], coef[0, 3]
        cb0, cb1, cb2, cb3 = coef[1, 0], coef[1, 1], coef[1, 2], coef[1, 3]
    n = angles.shape[0]
    out = np.empty((n, 4))
    for k in range(n):
        y_eps, y_rho = angles[k, 0], angles[k, 1]
        if started == 0.0:
            a0, b0 = y_eps, y_rho
            z[0, 0], z[1, 0] = y_eps, y_rho
            started = 1.0
        if fast:
            a0, a1, a2, a3 = levant3_euler(a0, a1, a2, a3, y_eps, ca0, ca1, ca2, ca3, h)
            b0, b1, b2, b3 = levant3_euler(b0, b1, b2, b3, y_rho, cb0, cb1, cb2, cb3, h)
            eps_dd, rho_dd = a2, b2
        else:
            diff_step(z[0], y_eps, coef[0], order, h, work, scheme)
            diff_step(z[1], y_rho, coef[1], order, h, work, scheme)
            eps_dd, rho_dd = z[0, 2], z[1, 2]
        V_f, V_b = inputs[k, 0], inputs[k, 1]
        R_eps = (J_eps * eps_dd - tau_g * math.cos(y_eps)) / (K_f * L_a * math.cos(y_rho)) - (
            V_f + V_b
        )  # (17a)
        R_rho = J_rho * rho_dd / (K_f * L_h) - (V_f - V_b)  # (17b)
        R_f, R_b = R_eps + R_rho, R_eps - R_rho  # (18a), (18b)
        rf = lowpass(rf, R_f, mu_F, h)  # (31)
        rb = lowpass(rb, R_b, mu_F, h)
        out[k, 0] = rf
        out[k, 1] = rb
        out[k, 2] = 0.5 * rf  # dV: applied minus commanded volts (Table 3)
        out[k, 3] = 0.5 * rb
    state[0], state[1], state[2] = started, rf, rb
    if fast:
        z[0, 0], z[0, 1], z[0, 2], z[0, 3] = a0, a1, a2, a3
        z[1, 0], z[1, 1], z[1, 2], z[1, 3] = b0, b1, b2, b3
    return out
