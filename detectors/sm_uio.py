"""The paper's comparison scheme (Section 6): Edwards-Spurgeon sliding-mode UIOs."""

from __future__ import annotations

import numpy as np

from fdi_bench import _kernels
from fdi_bench.canonical import canonical_form, observer_gains
from fdi_bench.detector import Detector, Measurements, StreamInfo
from fdi_bench.differentiator import LevantDifferentiator
from fdi_bench.plant import elevation_subsystem, pitch_travel_subsystem

C1 = np.array([[1.0, 1.0]])  # (21): eps + eps_dot
C2 = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0]])  # (25): rho + rho_dot, theta


def design(
    model,
    h,
    *,
    A22s_1=(-10.0,),
    A22s_2=(-10.0, -12.0),
    rho_1=(20.0,),
    rho_2=(20.0, 2.0),
    poles_2=None,
):
    """Observer matrices for the elevation (8) and pitch-travel (12) subsystems.

    Returns the packed Euler steps ``(M1, K1, M2, K2)`` for the kernels (see
    ``fdi_bench._kernels.smo_update``) and the two canonical forms.
    """
    packed = []
    forms = []
    for sys, A22s, rho, poles in (
        (elevation_subsystem(model, C=C1), A22s_1, rho_1, None),
        (pitch_travel_subsystem(model, C=C2), A22s_2, rho_2, poles_2),
    ):
        cf = canonical_form(sys, poles=poles)
        Gl, Gn, P, Bp = observer_gains(cf, np.diag(np.asarray(A22s, dtype=float)))
        A, B, C = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C))
        n, p = A.shape[0], C.shape[0]
        rho = np.asarray(rho, dtype=float)
        if rho.shape != (p,) or np.any(rho <= 0):
            raise ValueError(f"injection gains must be {p} numbers > 0, got {rho}")
        M = np.hstack([np.eye(n) + h * (A - Gl @ C), h * B, h * Gl, h * Gn])
        K = np.hstack([C, P, rho[:, None], Bp.T])
        packed += [np.ascontiguousarray(M), np.ascontiguousarray(K)]
        forms.append(cf)
    return (*packed, forms)


class SlidingModeUIO(Detector):
    """Sliding-mode unknown-input observers on the linearized subsystems (Section 6).

    Observers (22) and (26) with outputs (21) and (25) are built from an Edwards-Spurgeon
    canonical form computed for the design model; their filtered equivalent injections
    (30) give the input faults f_s (24) and f_d (28), isolated by (29). The rates in (21)
    and (25) come from rate gyros when the data has them, else from the detector's own
    differentiator (the paper's "sensors by software").

    Parameters
    ----------
    A22s_1, A22s_2 : sequence of float
        Diagonal of the chosen stable A_bar22^s (the paper: -10; -10, -12).
    rho_1, rho_2 : sequence of float
        Injection gains (23), (27) (the paper: 20; 20, 2).
    mu_f : float
        Filter (30) on the equivalent injection, seconds (the paper: 0.001).
    mu_F : float
        Optional extra first-order filter (31) on R_f, R_b; 0 (default) means none.
    poles_2 : sequence of float, optional
        Free eigenvalues of the pitch-travel A_bar11 (default -1, -2).
    rates : {"auto", "differentiator", "gyros"}
    L : float
        Scaling of the differentiator (third order) for the rates.
    K_f, model
        Design-model overrides, as for ``diff-residual``.
    """

    name = "sm-uio"
    estimate_names = ("dV_front", "dV_back")

    def __init__(
        self,
        *,
        A22s_1=(-10.0,),
        A22s_2=(-10.0, -12.0),
        rho_1=(20.0,),
        rho_2=(20.0, 2.0),
        mu_f=0.001,
        mu_F=0.0,
        poles_2=None,
        rates="auto",
        L=300.0,
        K_f=None,
        model=None,
    ):
        self.A22s_1 = A22s_1
        self.A22s_2 = A22s_2
        self.rho_1 = rho_1
        self.rho_2 = rho_2
        self.mu_f = mu_f
        self.mu_F = mu_F
        self.poles_2 = poles_2
        self.rates = rates
        self.L = L
        self.K_f = K_f
        self.model = model

    def _reset(self, info: StreamInfo) -> None:
        if self.rates not in ("auto", "differentiator", "gyros"):
            raise ValueError(
                f"{self.display_name}: rates must be 'auto', 'differentiator' or 'gyros'"
            )
        if self.rates == "gyros" and not info.has_rates:
            raise ValueError(f"{self.display_name}: rates='gyros' but the data has no gyros")
        self._check_number("mu_f")
        self._check_number("mu_F")
        self._check_number("L", strict=True)
        for name in ("A22s_1", "A22s_2", "rho_1", "rho_2"):
            try:
                np.asarray(getattr(self, name), dtype=float)
            except (TypeError, ValueError):
                raise ValueError(
                    f"{self.display_name}: {name} must be a list of numbers"
                ) from None
        model = self._design_model(info)
        self._M1, self._K1, self._M2, self._K2, self.forms_ = design(
            model,
            info.dt,
            A22s_1=self.A22s_1,
            A22s_2=self.A22s_2,
            rho_1=self.rho_1,
            rho_2=self.rho_2,
            poles_2=self.poles_2,
        )
        self._use_gyros = info.has_rates and self.rates != "differentiator"
        self._u_seq = -model.tau_g / (model.K_f * model.L_a)  # operating point, eps_bar = 0
        self._diff = LevantDifferentiator(order=3, L=[self.L, self.L], h=info.dt)
        self._xh1 = np.zeros(2)
        self._xh2 = np.zeros(4)
        self._state = np.zeros(5)
        self._work = np.empty(4)
        self._S = np.zeros((8, 4))
        self._row = np.empty(4)

    def _update(self, t: float, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        d = self._diff
        _kernels.sm_uio_step(
            d.z,
            self._xh1,
            self._xh2,
            self._state,
            y[0],
            y[1],
            y[2],
            y[3] if self._use_gyros else 0.0,
            y[4] if self._use_gyros else 0.0,
            self._use_gyros,
            u[0],
            u[1],
            d.coef,
            3,
            d.h,
            self._u_seq,
            self._M1,
            self._K1,
            self._M2,
            self._K2,
            float(self.mu_f),
            float(self.mu_F),
            self._work,
            self._S,
            self._row,
        )
        return self._row.copy()

    def _run(self, meas: Measurements) -> np.ndarray:
        d = self._diff
        rates = meas.rates if self._use_gyros else np.zeros((0, 3))
        return _kernels.sm_uio_run(
            np.ascontiguousarray(meas.angles),
            np.ascontiguousarray(rates),
            np.ascontiguousarray(meas.inputs),
            self._use_gyros,
            d.z,
            self._xh1,
            self._xh2,
            self._state,
            d.coef,
            3,
            d.h,
            self._u_seq,
            self._M1,
            self._K1,
            self._M2,
            self._K2,
            float(self.mu_f),
            float(self.mu_F),
        )

    def __getstate__(self):
        state = self.__dict__.copy()
        state.pop("forms_", None)  # python-control objects: rebuilt on reset
        return state
