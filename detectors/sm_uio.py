"""The paper's comparison scheme (Section 6): Edwards-Spurgeon sliding-mode UIOs."""

from __future__ import annotations

import numpy as np
from numba import njit

from fdi_bench.detect.canonical import canonical_form, observer_gains
from fdi_bench.detect.detector import Detector, Measurements, StreamInfo
from fdi_bench.numerics import kernel_input, lowpass, sign
from fdi_bench.plants.helicopter.model import (
    elevation_subsystem,
    equilibrium_input,
    pitch_travel_subsystem,
)
from fdi_bench.sim.differentiator import LevantDifferentiator, diff_step, levant3_euler

C1 = np.array([[1.0, 1.0]])  # (21): eps + eps_dot
C2 = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0]])  # (25): rho + rho_dot, theta
# The observers' sizes (outputs, states), constants in the kernel so that its loops unroll.
_P1, _N1 = C1.shape
_P2, _N2 = C2.shape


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

    Returns the packed Euler steps ``(M1, K1, M2, K2)`` for the kernel (see
    ``sm_uio_run``) and the two canonical forms.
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
    discretization : {"euler", "livne-levant", "implicit"}
        How that differentiator is advanced per sample (the paper: explicit Euler).
    K_f, model
        Design-model overrides, as for ``diff-residual``.
    """

    name = "sm-uio"
    estimate_names = ("dV_front", "dV_back")
    plants = ("helicopter",)  # its model (1a)-(1c), angles and motors
    model_overrides = ("K_f",)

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
        discretization="euler",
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
        self.discretization = discretization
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
        M1, K1, M2, K2, self.forms_ = self._kept_design(
            model,
            info,
            lambda: design(
                model,
                info.dt,
                A22s_1=self.A22s_1,
                A22s_2=self.A22s_2,
                rho_1=self.rho_1,
                rho_2=self.rho_2,
                poles_2=self.poles_2,
            ),
        )
        try:
            diff = LevantDifferentiator(
                order=3, L=[self.L, self.L], h=info.dt, discretization=self.discretization
            )
        except ValueError as exc:
            raise ValueError(f"{self.display_name}: {exc}") from None
        # Kernel arguments: the state (z, x_hat1, x_hat2, [started, f_s, f_d, R_f, R_b],
        # work), the design, and [h, u_seq, mu_f, mu_F, use gyros, scheme].
        self._st = (diff.z, np.zeros(2), np.zeros(4), np.zeros(5), np.empty(4))
        self._design = (diff.coef, M1, K1, M2, K2)
        self._use_gyros = info.has_rates and self.rates != "differentiator"
        u_seq = equilibrium_input(model)  # operating point, eps_bar = 0
        self._scalars = np.array(
            [
                info.dt,
                u_seq,
                float(self.mu_f),
                float(self.mu_F),
                float(self._use_gyros),
                float(diff.scheme),
            ]
        )

    def _update(self, t: float, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        rates = y[None, 3:6] if self._use_gyros else np.zeros((0, 3))
        return sm_uio_run(
            kernel_input(y[None, :3]),
            kernel_input(rates),
            kernel_input(u[None, :2]),
            self._st,
            self._design,
            self._scalars,
        )[0]

    def _run(self, meas: Measurements) -> np.ndarray:
        rates = meas.rates if self._use_gyros else np.zeros((0, 3))
        return sm_uio_run(
            kernel_input(meas.angles),
            kernel_input(rates),
            kernel_input(meas.inputs),
            self._st,
            self._design,
            self._scalars,
        )

    def __getstate__(self):
        state = super().__getstate__()
        state.pop("forms_", None)  # python-control objects: rebuilt on reset
        return state


# ---------------------------------------------------------------------------------------
# Kernel: ``update`` runs it on one sample, so that the two agree bit for bit. The loop is
# written out (no helper that takes arrays): numba compiles such calls to slower code.


@njit(cache=True, error_model="numpy")
def sm_uio_run(angles, rates, inputs, st, design, scalars):
    """Both observers, fault estimates (24)/(28) through filter (30), isolation (29), per
    sample; returns (n, 4) = [R_f, R_b, dV_f, dV_b] with dV = R / 2.

    ``st`` = (z, x_hat1, x_hat2, [started, f_s, f_d, R_f, R_b], work), updated in place;
    ``design`` = (Levant gains, M1, K1, M2, K2); ``scalars`` = [h, u_seq, mu_f, mu_F,
    use gyros, discretization code]. Each observer (22)/(26) is one explicit-Euler step
    packed as ``M = [I + h(A - G_l C) | h B | h G_l | h G_n]`` (n rows) and
    ``K = [C | P | rho | B2_pinv^T]`` (p rows): x_hat <- M [x_hat; u; y; nu] with
    nu = -rho sign(P e_y) (23)/(27), e_y = C x_hat - y.
    """
    z, xh1, xh2, state, work = st
    coef, M1, K1, M2, K2 = design
    h, u_seq, mu_f, mu_F = scalars[0], scalars[1], scalars[2], scalars[3]
    gyros = scalars[4] != 0.0
    scheme = int(scalars[5])
    fast = scheme == 0  # the paper's differentiator, on floats
    if (M1.shape[0], K1.shape[0], M2.shape[0], K2.shape[0]) != (_N1, _P1, _N2, _P2):
        raise ValueError("sm_uio_run: the design's sizes are not those of C1 and C2")
    # per observer: output y, e_y, nu, the new x_hat
    y1, e1, nu1, xn1 = np.empty(_P1), np.empty(_P1), np.empty(_P1), np.empty(_N1)
    y2, e2, nu2, xn2 = np.empty(_P2), np.empty(_P2), np.empty(_P2), np.empty(_N2)
    # The scalar state in floats while the loop runs (the compiler would store and reload
    # arrays beside the outputs at every sample); written back at the end.
    started, f_s_filt, f_d_filt, R_f, R_b = state[0], state[1], state[2], state[3], state[4]
    a0, a1, a2, a3 = z[0, 0], z[0, 1], z[0, 2], z[0, 3]  # differentiator rows: eps, rho
    b0, b1, b2, b3 = z[1, 0], z[1, 1], z[1, 2], z[1, 3]
    ca0, ca1, ca2, ca3 = coef[0, 0], coef[0, 1], coef[0, 2], coef[0, 3]
    cb0, cb1, cb2, cb3 = coef[1, 0], coef[1, 1], coef[1, 2], coef[1, 3]
    n = angles.shape[0]
    out = np.empty((n, 4))
    for k in range(n):
        eps, rho, theta = angles[k, 0], angles[k, 1], angles[k, 2]
        if started == 0.0:
            a0, b0 = eps, rho
            z[0, 0], z[1, 0] = eps, rho
            xh1[0] = eps
            xh2[0] = rho
            xh2[1] = theta
            started = 1.0
        if gyros:
            eps_dot, rho_dot = rates[k, 0], rates[k, 1]
        elif fast:
            a0, a1, a2, a3 = levant3_euler(a0, a1, a2, a3, eps, ca0, ca1, ca2, ca3, h)
            b0, b1, b2, b3 = levant3_euler(b0, b1, b2, b3, rho, cb0, cb1, cb2, cb3, h)
            eps_dot, rho_dot = a1, b1
        else:
            diff_step(z[0], eps, coef[0], 3, h, work, scheme)
            diff_step(z[1], rho, coef[1], 3, h, work, scheme)
            eps_dot, rho_dot = z[0, 1], z[1, 1]
        y1[0] = eps + eps_dot  # C1 = [1 1]  (21)
        y2[0] = rho + rho_dot  # C2 = [[1 0 1 0], [0 1 0 0]]  (25)
        y2[1] = theta
        f_s = f_d = 0.0
        for ob in range(2):
            if ob == 0:  # elevation (22), input u_s (5)
                u = inputs[k, 0] + inputs[k, 1] - u_seq
                xh, M, K, yv, e, nu, xn = xh1, M1, K1, y1, e1, nu1, xn1
                m, p = _N1, _P1
            else:  # pitch-travel (26), input u_d (5)
                u = inputs[k, 0] - inputs[k, 1]
                xh, M, K, yv, e, nu, xn = xh2, M2, K2, y2, e2, nu2, xn2
                m, p = _N2, _P2
            for i in range(p):
                acc = -yv[i]
                for j in range(m):
                    acc += K[i, j] * xh[j]
                e[i] = acc
            f = 0.0
            for i in range(p):
                acc = 0.0
                for j in range(p):
                    acc += K[i, m + j] * e[j]
                nu[i] = -K[i, m + p] * sign(acc)
                f += K[i, m + p + 1] * nu[i]  # (24)/(28): B2_pinv nu, applied - commanded
            for i in range(m):
                acc = M[i, m] * u
                for j in range(m):
                    acc += M[i, j] * xh[j]
                for j in range(p):
                    acc += M[i, m + 1 + j] * yv[j] + M[i, m + 1 + p + j] * nu[j]
                xn[i] = acc
            for i in range(m):
                xh[i] = xn[i]
            if ob == 0:
                f_s = f
            else:
                f_d = f
        f_s_filt = lowpass(f_s_filt, f_s, mu_f, h)  # (30)
        f_d_filt = lowpass(f_d_filt, f_d, mu_f, h)
        R_f = lowpass(R_f, f_s_filt + f_d_filt, mu_F, h)  # (29a), optionally smoothed as (31)
        R_b = lowpass(R_b, f_s_filt - f_d_filt, mu_F, h)  # (29b)
        out[k, 0] = R_f
        out[k, 1] = R_b
        out[k, 2] = 0.5 * R_f  # dV: applied minus commanded volts (Table 3)
        out[k, 3] = 0.5 * R_b
    state[0], state[1], state[2], state[3], state[4] = started, f_s_filt, f_d_filt, R_f, R_b
    if fast and not gyros:
        z[0, 0], z[0, 1], z[0, 2], z[0, 3] = a0, a1, a2, a3
        z[1, 0], z[1, 1], z[1, 2], z[1, 3] = b0, b1, b2, b3
    return out
