"""Compiled kernels: every hot loop of fdi-bench, on plain floats and arrays only.

Nothing here is public API. The modules in front (``differentiator``, ``controllers``,
``simulation`` and the built-in detectors) pack their parameters into float arrays and
call these functions; no numba type appears outside this module. ``cache=True`` writes
the compiled code to disk, so a second process loads it instead of compiling again.

Packed layouts
--------------
plant / model : [J_eps, J_rho, J_theta, K_f, L_a, L_h, tau_g]   (PlantParams.as_array)
gains         : [k11, k12, k13, k14, k21, k22, k23, k24, k25, k26, c]
levant coef   : coef[i] = lambda_{n-i} * L**(1/(n+1-i)), i = 0..n  (order n);
                closed_loop takes one such row per angle channel
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Status codes returned by closed_loop.
OK = 0
NONFINITE = 1
LEFT_WORKSPACE = 2


@njit(cache=True, inline="always")
def spow(x, num, den):
    """Signed power |x|^(num/den) sign(x), with fast paths for the exponents in use."""
    if x == 0.0:
        return 0.0
    a = abs(x)
    if num == 0:
        r = 1.0
    elif num == den:
        r = a
    elif den == 2:  # 1/2
        r = math.sqrt(a)
    elif den == 3:
        c = np.cbrt(a)
        r = c if num == 1 else c * c
    elif den == 4:
        s = math.sqrt(math.sqrt(a))
        r = s if num == 1 else s * s * s
    else:
        r = a ** (num / den)
    return r if x > 0.0 else -r


@njit(cache=True, inline="always")
def _sign(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(cache=True)
def levant_rates(z, y, coef, n, out):
    """Right-hand sides of (19) for the current ``z`` and input ``y``, written to ``out``."""
    target = y
    for i in range(n):
        v = -coef[i] * spow(z[i] - target, n - i, n + 1 - i) + z[i + 1]
        out[i] = v
        target = v
    out[n] = -coef[n] * _sign(z[n] - target)


@njit(cache=True)
def levant_update(z, y, coef, n, h, work):
    """Advance ``z`` in place by one Euler step of length ``h`` with input ``y``."""
    levant_rates(z, y, coef, n, work)
    for i in range(n + 1):
        z[i] += h * work[i]


@njit(cache=True, inline="always")
def levant3_update(z, y, coef, h):
    """``levant_update`` for order 3, unrolled: the closed loop's hot path (same result)."""
    v0 = -coef[0] * spow(z[0] - y, 3, 4) + z[1]
    v1 = -coef[1] * spow(z[1] - v0, 2, 3) + z[2]
    v2 = -coef[2] * spow(z[2] - v1, 1, 2) + z[3]
    v3 = -coef[3] * _sign(z[3] - v2)
    z[0] += h * v0
    z[1] += h * v1
    z[2] += h * v2
    z[3] += h * v3


@njit(cache=True)
def levant_run(y, coef, n, h, z_init):
    """Run the differentiator over a sampled signal; row k of the result is z after y[k]."""
    m = y.shape[0]
    out = np.empty((m, n + 1))
    z = z_init.copy()
    work = np.empty(n + 1)
    for k in range(m):
        if n == 3:
            levant3_update(z, y[k], coef, h)
        else:
            levant_update(z, y[k], coef, n, h, work)
        for i in range(n + 1):
            out[k, i] = z[i]
    return out, z


@njit(cache=True)
def cta_elevation(eps, eps_dot, v1, gains, model, eps_bar):
    """Elevation CTA: returns u_s (10) and dv1/dt (11b)."""
    J_eps, K_f, L_a, tau_g = model[0], model[3], model[4], model[6]
    u1 = -gains[0] * spow(eps, 1, 3) - gains[1] * spow(eps_dot, 1, 2) + v1  # (11a)
    v1_dot = -gains[2] * _sign(eps) - gains[3] * _sign(eps_dot)  # (11b)
    u_seq = -tau_g * math.cos(eps_bar) / (K_f * L_a)
    u_s = J_eps / (K_f * L_a) * (u1 + tau_g * math.sin(eps_bar) / J_eps * eps) + u_seq  # (10)
    return u_s, v1_dot


@njit(cache=True)
def cta_pitch_travel(rho, theta, rho_dot, theta_dot, v2, gains, model, eps_bar):
    """Pitch-travel CTA on s = theta_dot + c theta: returns u_d (14) and dv2/dt (15b)."""
    J_rho, J_theta, K_f, L_h, tau_g = model[1], model[2], model[3], model[5], model[6]
    c = gains[10]
    a = tau_g * math.cos(eps_bar) / J_theta
    s = theta_dot + c * theta
    s1 = c * theta_dot + a * rho  # (13a)
    s2 = c * a * rho + a * rho_dot  # (13b)
    u2 = -gains[4] * spow(s, 1, 4) - gains[5] * spow(s1, 1, 3) - gains[6] * spow(s2, 1, 2) + v2
    v2_dot = -gains[7] * _sign(s) - gains[8] * _sign(s1) - gains[9] * _sign(s2)  # (15b)
    u_d = (
        J_theta * J_rho / (tau_g * math.cos(eps_bar) * K_f * L_h) * (u2 - c * a * rho_dot)
    )  # (14)
    return u_d, v2_dot


@njit(cache=True)
def closed_loop(
    x0,
    n_steps,
    ratio,
    dt,
    plant,
    model,
    gains,
    eps_bar,
    mu,
    v_max,
    gamma,
    bias,
    noise,
    quant,
    gyro_noise,
    coef,
    order,
    truth_feedback,
    eps_max,
    rho_max,
    out_x,
    out_y,
    out_gyro,
    out_V,
    out_Va,
):
    """Fixed-step (ODE1) closed loop: plant (1)+(20) at ``dt``, controller every ``ratio`` steps.

    ``gamma``/``bias`` (2 x n_steps, front then back) are the fault profiles per plant
    step; ``noise`` (n_samples x 3) the measurement noise per controller sample; ``quant``
    the encoder quanta (0 = none). Outputs are written per controller sample. Returns
    ``(n_recorded, status, step)``, ``step`` being where the run diverged (or -1).
    """
    J_eps, J_rho, J_theta, K_f, L_a, L_h, tau_g = (
        plant[0],
        plant[1],
        plant[2],
        plant[3],
        plant[4],
        plant[5],
        plant[6],
    )
    h = ratio * dt
    x = x0.copy()
    z = np.zeros((3, order + 1))
    work = np.empty(order + 1)
    y = np.empty(3)
    v1 = 0.0
    v2 = 0.0
    V_f = 0.0
    V_b = 0.0
    F_f = 0.0
    F_b = 0.0
    have_gyro = gyro_noise.shape[0] > 0
    j = -1
    countdown = 0
    for k in range(n_steps):
        sample = countdown == 0
        if sample:
            countdown = ratio
            j += 1
            for c in range(3):
                yc = x[c] + noise[j, c]
                if quant[c] > 0.0:
                    yc = math.floor(yc / quant[c] + 0.5) * quant[c]
                y[c] = yc
            if k == 0:
                for c in range(3):
                    z[c, 0] = y[c]
            if order == 3:
                for c in range(3):
                    levant3_update(z[c], y[c], coef[c], h)
            else:
                for c in range(3):
                    levant_update(z[c], y[c], coef[c], order, h, work)
            if truth_feedback:
                e, r, th, ed, rd, thd = x[0], x[1], x[2], x[3], x[4], x[5]
            else:
                e, r, th, ed, rd, thd = y[0], y[1], y[2], z[0, 1], z[1, 1], z[2, 1]
            u_s, v1_dot = cta_elevation(e, ed, v1, gains, model, eps_bar)
            u_d, v2_dot = cta_pitch_travel(r, th, rd, thd, v2, gains, model, eps_bar)
            v1 += h * v1_dot
            v2 += h * v2_dot
            V_f = min(max(0.5 * (u_s + u_d), -v_max), v_max)
            V_b = min(max(0.5 * (u_s - u_d), -v_max), v_max)
            for c in range(6):
                out_x[j, c] = x[c]
            for c in range(3):
                out_y[j, c] = y[c]
            if have_gyro:
                for c in range(3):
                    out_gyro[j, c] = x[3 + c] + gyro_noise[j, c]
            out_V[j, 0] = V_f
            out_V[j, 1] = V_b
        # (2)-(3) and the additive fault; the motor cannot exceed its supply either.
        Va_f = min(max(gamma[0, k] * V_f + bias[0, k], -v_max), v_max)
        Va_b = min(max(gamma[1, k] * V_b + bias[1, k], -v_max), v_max)
        countdown -= 1
        if sample:
            out_Va[j, 0] = Va_f
            out_Va[j, 1] = Va_b
        if mu > 0.0:
            if k == 0:
                F_f = K_f * Va_f
                F_b = K_f * Va_b
        else:
            F_f = K_f * Va_f
            F_b = K_f * Va_b
        F_sum = F_f + F_b
        eps_dd = (L_a * math.cos(x[1]) * F_sum + tau_g * math.cos(x[0])) / J_eps  # (1a)
        rho_dd = L_h * (F_f - F_b) / J_rho  # (1b)
        theta_dd = -L_a * math.sin(x[1]) * F_sum / J_theta  # (1c)
        if mu > 0.0:  # (20): mu dF/dt + F = K_f V*
            F_f += dt / mu * (K_f * Va_f - F_f)
            F_b += dt / mu * (K_f * Va_b - F_b)
        x[0] += dt * x[3]
        x[1] += dt * x[4]
        x[2] += dt * x[5]
        x[3] += dt * eps_dd
        x[4] += dt * rho_dd
        x[5] += dt * theta_dd
        finite = True
        for c in range(6):
            if not math.isfinite(x[c]):
                finite = False
        if not finite:
            return j + 1, NONFINITE, k + 1
        if abs(x[0]) > eps_max or abs(x[1]) > rho_max:
            return j + 1, LEFT_WORKSPACE, k + 1
    return j + 1, OK, -1
