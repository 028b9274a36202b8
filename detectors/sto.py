"""Baseline: super-twisting second-order sliding-mode observers of elevation and pitch."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fdi_bench.detect.detector import Detector, Measurements, StreamInfo
from fdi_bench.numerics import kernel_input, sign


def gains_converge(alpha: float, lam: float, f_plus: float) -> bool:
    """Davila, Fridman & Levant's (2005) sufficient condition for finite-time convergence:
    alpha > f+ and lambda > sqrt(2 / (alpha - f+)) (alpha + f+) (1 + p) / (1 - p) for some
    p in (0, 1), i.e. lambda > sqrt(2 / (alpha - f+)) (alpha + f+)."""
    return alpha > f_plus and lam > math.sqrt(2.0 / (alpha - f_plus)) * (alpha + f_plus)


def default_gains(f_plus: float) -> tuple[float, float]:
    """alpha = 2 f+, lambda = 5 sqrt(f+): the condition holds with p up to 0.08 (Levant's
    usual lambda = 1.5 sqrt(f+), alpha = 1.1 f+ works in practice but does not meet it)."""
    return 2.0 * f_plus, 5.0 * math.sqrt(f_plus)


class SuperTwistingObserver(Detector):
    """Super-twisting observers (Davila, Fridman & Levant, IEEE TAC 50(11), 2005).

    For each of the elevation and pitch channels, x1 the measured angle and x2 its rate,
    x1'' = f(x, u) + xi with f the nominal model (1a), (1b) and xi the unknown part,

        x1_hat' = x2_hat + lambda |e|^(1/2) sign(e),   e = x1 - x1_hat,
        x2_hat' = f(x1, x2_hat, u) + alpha sign(e),

    integrated with explicit Euler at the sample period, as the differentiator (19). With
    |xi| <= f+ and gains meeting :func:`gains_converge`, e = e' = 0 after a finite time;
    then the equivalent value of alpha sign(e) is xi. Filtered by mu_f v' + v = alpha sign(e)
    (as (30)), it gives the unknown inputs f_s = v_eps J_eps / (K_f L_a cos rho) and
    f_d = v_rho J_rho / (K_f L_h), isolated by (29): R_f = f_s + f_d, R_b = f_s - f_d
    (twice the volts lost per motor, Table 3), dV = R / 2.

    With the motor lag mu modelled, f uses the commanded voltages through the lag (20) and
    xi is the lagged fault; the filter becomes (1 + mu s) / (1 + mu_f s)^2, whose lead
    undoes the lag, so the estimate is again in volts before the motor (the second stage
    keeps the lead from amplifying the switching of alpha sign(e)).

    Parameters
    ----------
    f_plus : sequence of 2 float
        Bounds f+ on |xi| for elevation and pitch, rad/s^2.
    alpha, lam : sequence of 2 float, optional
        Gains per channel; default :func:`default_gains` of ``f_plus``.
    mu_f : float
        Time constant of the filter on the equivalent value, seconds (> 0).
    mu : float
        Motor lag (20) to model, seconds; 0 (default) leaves it out, as the paper does.
    K_f, model
        Design-model overrides, as for ``diff-residual``.
    """

    name = "sto"
    estimate_names = ("dV_front", "dV_back")
    plants = ("helicopter",)  # its model (1a)-(1c), angles and motors
    model_overrides = ("K_f",)

    def __init__(
        self, *, f_plus=(2.0, 12.0), alpha=None, lam=None, mu_f=0.5, mu=0.0, K_f=None, model=None
    ):
        self.f_plus = f_plus
        self.alpha = alpha
        self.lam = lam
        self.mu_f = mu_f
        self.mu = mu
        self.K_f = K_f
        self.model = model

    def gains(self) -> tuple[np.ndarray, np.ndarray]:
        """(alpha, lambda) per channel, from the parameters."""
        f_plus = self._check_numbers("f_plus", 2, strict=True)
        defaults = [default_gains(f) for f in f_plus]
        alpha = (
            np.array([a for a, _ in defaults])
            if self.alpha is None
            else self._check_numbers("alpha", 2, strict=True)
        )
        lam = (
            np.array([w for _, w in defaults])
            if self.lam is None
            else self._check_numbers("lam", 2, strict=True)
        )
        return alpha, lam

    def _reset(self, info: StreamInfo) -> None:
        alpha, lam = self.gains()
        mu_f = self._check_number("mu_f", strict=True)
        mu = self._check_number("mu")
        model = self._design_model(info)
        # Kernel arguments: the state [started, x1_eps, x2_eps, x1_rho, x2_rho, w_f, w_b,
        # v_eps, v_rho, v2_eps, v2_rho], the model and
        # [h, alpha_eps, alpha_rho, lam_eps, lam_rho, mu_f, mu].
        self._st = np.zeros(11)
        self._model = model.as_array()
        self._scalars = np.array([info.dt, *alpha, *lam, mu_f, mu])
        self._row = np.empty(4)

    def _update(self, t: float, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        sto_step(self._st, y[0], y[1], u[0], u[1], self._model, self._scalars, self._row)
        return self._row.copy()

    def _run(self, meas: Measurements) -> np.ndarray:
        return sto_run(
            kernel_input(meas.angles),
            kernel_input(meas.inputs),
            self._st,
            self._model,
            self._scalars,
        )


# ---------------------------------------------------------------------------------------
# Kernels: ``sto_step`` is one sample (state updated in place), used by ``update``;
# ``sto_run`` loops the same step, so the two agree bit for bit.


@njit(cache=True, inline="always")
def _channel(st, i, y, f, b, alpha, lam, h, mu_f, mu):
    """One observer: x1_hat = st[i], x2_hat = st[i + 1], filter states st[j], st[j + 2]
    with j = 7 + (i - 1) / 2. Returns the unknown input in volts."""
    e = y - st[i]
    s = sign(e)
    xi = alpha * s  # its equivalent value is the unknown acceleration
    st[i] += h * (st[i + 1] + lam * math.sqrt(abs(e)) * s)
    st[i + 1] += h * (f + xi)
    j = 7 + (i - 1) // 2
    st[j] += h / mu_f * (xi / b - st[j])  # mu_f v' + v = xi / b  (as (30))
    if mu == 0.0:
        return st[j]
    # (1 + mu s) / (1 + mu_f s)^2: a second stage, then the lead that undoes the lag (20)
    dv = (st[j] - st[j + 2]) / mu_f
    st[j + 2] += h * dv
    return st[j + 2] + mu * dv


@njit(cache=True, inline="always")
def sto_step(st, eps, rho, V_f, V_b, model, scalars, out):
    """Both observers, the filtered equivalent values and isolation (29) for one sample.

    ``st`` = [started, x1_eps, x2_eps, x1_rho, x2_rho, w_f, w_b, v_eps, v_rho, v2_eps,
    v2_rho]; ``model``
    as ``PlantParams.as_array``; ``scalars`` = [h, alpha_eps, alpha_rho, lam_eps, lam_rho,
    mu_f, mu]. ``out`` = [R_f, R_b, dV_f, dV_b].
    """
    J_eps, J_rho, K_f, L_a, L_h, tau_g = model[0], model[1], model[3], model[4], model[5], model[6]
    h, mu_f, mu = scalars[0], scalars[5], scalars[6]
    if st[0] == 0.0:
        st[1] = eps
        st[3] = rho
        st[5] = V_f
        st[6] = V_b
        st[0] = 1.0
    if mu > 0.0:  # (20): thrust-equivalent voltages
        st[5] += h / mu * (V_f - st[5])
        st[6] += h / mu * (V_b - st[6])
        W_f, W_b = st[5], st[6]
    else:
        W_f, W_b = V_f, V_b
    b_eps = K_f * L_a * math.cos(rho) / J_eps
    b_rho = K_f * L_h / J_rho
    f_eps = b_eps * (W_f + W_b) + tau_g * math.cos(eps) / J_eps  # (1a), nominal
    f_rho = b_rho * (W_f - W_b)  # (1b), nominal
    f_s = _channel(st, 1, eps, f_eps, b_eps, scalars[1], scalars[3], h, mu_f, mu)
    f_d = _channel(st, 3, rho, f_rho, b_rho, scalars[2], scalars[4], h, mu_f, mu)
    out[0] = f_s + f_d  # (29a)
    out[1] = f_s - f_d  # (29b)
    out[2] = 0.5 * out[0]  # dV: applied minus commanded volts (Table 3)
    out[3] = 0.5 * out[1]


@njit(cache=True, error_model="numpy")
def sto_run(angles, inputs, st, model, scalars):
    n = angles.shape[0]
    out = np.empty((n, 4))
    row = np.empty(4)
    for k in range(n):
        sto_step(st, angles[k, 0], angles[k, 1], inputs[k, 0], inputs[k, 1], model, scalars, row)
        for i in range(4):
            out[k, i] = row[i]
    return out
