"""The paper's scheme (Section 4): differentiator residuals (17)-(18), filtered by (31)."""

from __future__ import annotations

import numpy as np

from fdi_bench import _kernels
from fdi_bench.detector import Detector, Measurements, StreamInfo
from fdi_bench.differentiator import LevantDifferentiator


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
    K_f : float, optional
        Force-voltage constant to design with; default: the data's model.
    model : dict, optional
        Other model parameters to override (names of ``PlantParams``).
    """

    name = "diff-residual"
    estimate_names = ("dV_front", "dV_back")

    def __init__(self, *, mu_F=0.2, L=300.0, order=3, K_f=None, model=None):
        self.mu_F = mu_F
        self.L = L
        self.order = order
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
        self._diff = LevantDifferentiator(order=self.order, L=[L, L], h=info.dt)
        self._model = self._design_model(info).as_array()
        self._state = np.zeros(3)
        self._work = np.empty(self.order + 1)
        self._row = np.empty(4)

    def _update(self, t: float, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        d = self._diff
        _kernels.diff_residual_step(
            d.z,
            self._state,
            y[0],
            y[1],
            u[0],
            u[1],
            d.coef,
            d.order,
            d.h,
            self._model,
            float(self.mu_F),
            self._work,
            self._row,
        )
        return self._row.copy()

    def _run(self, meas: Measurements) -> np.ndarray:
        d = self._diff
        return _kernels.diff_residual_run(
            np.ascontiguousarray(meas.angles),
            np.ascontiguousarray(meas.inputs),
            d.z,
            self._state,
            d.coef,
            d.order,
            d.h,
            self._model,
            float(self.mu_F),
        )
