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


@njit(cache=True)
def cta_elevation(eps, eps_dot, v1, gains, k):
    """Elevation CTA: returns u_s (10) and dv1/dt (11b); ``k`` from ``cta_constants``."""
    u1 = -gains[0] * spow(eps, 1, 3) - gains[1] * spow(eps_dot, 1, 2) + v1  # (11a)
    v1_dot = -gains[2] * _sign(eps) - gains[3] * _sign(eps_dot)  # (11b)
    u_s = k[0] * (u1 + k[1] * eps) + k[2]  # (10)
    return u_s, v1_dot


@njit(cache=True)
def cta_pitch_travel(rho, theta, rho_dot, theta_dot, v2, gains, k):
    """Pitch-travel CTA on s = theta_dot + c theta: returns u_d (14) and dv2/dt (15b)."""
    c = gains[10]
    a = k[3]
    s = theta_dot + c * theta
    s1 = c * theta_dot + a * rho  # (13a)
    s2 = c * a * rho + a * rho_dot  # (13b)
    u2 = -gains[4] * spow(s, 1, 4) - gains[5] * spow(s1, 1, 3) - gains[6] * spow(s2, 1, 2) + v2
    v2_dot = -gains[7] * _sign(s) - gains[8] * _sign(s1) - gains[9] * _sign(s2)  # (15b)
    u_d = k[4] * (u2 - c * a * rho_dot)  # (14)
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
    kc = cta_constants(model, eps_bar)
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
            u_s, v1_dot = cta_elevation(e, ed, v1, gains, kc)
            u_d, v2_dot = cta_pitch_travel(r, th, rd, thd, v2, gains, kc)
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


# ---------------------------------------------------------------------------------------
# Detectors. Each has a ``*_step`` (one sample, state updated in place) used by the
# streaming ``update`` and a ``*_run`` that loops the same step: bit-identical by
# construction.


@njit(cache=True, inline="always")
def _lowpass_pair(state, i, a, b, mu, h):
    """First-order filters mu x' + x = input ((30), (31)) on state[i], state[i + 1]; mu = 0
    passes the input through."""
    if mu > 0.0:
        state[i] += h / mu * (a - state[i])
        state[i + 1] += h / mu * (b - state[i + 1])
    else:
        state[i] = a
        state[i + 1] = b


@njit(cache=True, inline="always")
def _emit(out, r_f, r_b):
    """Detector output row: scores, then dV = R / 2 (applied minus commanded volts)."""
    out[0] = r_f
    out[1] = r_b
    out[2] = 0.5 * r_f
    out[3] = 0.5 * r_b


@njit(cache=True, inline="always")
def _diff_update(z, y, coef, order, h, work):
    if order == 3:
        levant3_update(z, y, coef, h)
    else:
        levant_update(z, y, coef, order, h, work)


@njit(cache=True, inline="always")
def diff_residual_step(z, state, y_eps, y_rho, V_f, V_b, coef, order, h, model, mu_F, work, out):
    """Residuals (17a)-(17b), isolation (18a)-(18b) and filter (31) for one sample.

    ``z`` (2 x order+1): differentiators on eps and rho; ``state`` = [started, R_f, R_b].
    ``out`` = [R_f, R_b, dV_f, dV_b] with dV = R / 2 (applied minus commanded voltage).
    """
    J_eps, J_rho, K_f, L_a, L_h, tau_g = model[0], model[1], model[3], model[4], model[5], model[6]
    if state[0] == 0.0:
        z[0, 0] = y_eps
        z[1, 0] = y_rho
        state[0] = 1.0
    _diff_update(z[0], y_eps, coef[0], order, h, work)
    _diff_update(z[1], y_rho, coef[1], order, h, work)
    R_eps = (J_eps * z[0, 2] - tau_g * math.cos(y_eps)) / (K_f * L_a * math.cos(y_rho)) - (
        V_f + V_b
    )  # (17a)
    R_rho = J_rho * z[1, 2] / (K_f * L_h) - (V_f - V_b)  # (17b)
    R_f = R_eps + R_rho  # (18a)
    R_b = R_eps - R_rho  # (18b)
    _lowpass_pair(state, 1, R_f, R_b, mu_F, h)  # (31)
    _emit(out, state[1], state[2])


@njit(cache=True)
def diff_residual_run(angles, inputs, z, state, coef, order, h, model, mu_F):
    n = angles.shape[0]
    out = np.empty((n, 4))
    work = np.empty(order + 1)
    row = np.empty(4)
    for k in range(n):
        diff_residual_step(
            z,
            state,
            angles[k, 0],
            angles[k, 1],
            inputs[k, 0],
            inputs[k, 1],
            coef,
            order,
            h,
            model,
            mu_F,
            work,
            row,
        )
        for i in range(4):
            out[k, i] = row[i]
    return out


@njit(cache=True, inline="always")
def smo_update(xh, u, M, K, S, r):
    """Sliding-mode observer (22)/(26), one explicit-Euler step; returns the fault estimate.

    The step is packed as ``M = [I + h(A - G_l C) | h B | h G_l | h G_n]`` (n rows) and
    ``K = [C | P | rho | B2_pinv^T]`` (p rows), so that
    x_hat <- M [x_hat; u; y; nu] with nu = -rho sign(P e_y) (23)/(27), e_y = C x_hat - y.
    Scratch rows of ``S`` from ``r``: e_y, nu, the new x_hat, and y (the input).
    """
    n = M.shape[0]
    p = K.shape[0]
    for i in range(p):
        acc = -S[r + 3, i]
        for j in range(n):
            acc += K[i, j] * xh[j]
        S[r, i] = acc
    f = 0.0
    for i in range(p):
        acc = 0.0
        for j in range(p):
            acc += K[i, n + j] * S[r, j]
        S[r + 1, i] = -K[i, n + p] * _sign(acc)
        f += K[i, n + p + 1] * S[r + 1, i]  # (24)/(28): B2_pinv nu, applied minus commanded
    for i in range(n):
        acc = M[i, n] * u
        for j in range(n):
            acc += M[i, j] * xh[j]
        for j in range(p):
            acc += M[i, n + 1 + j] * S[r + 3, j] + M[i, n + 1 + p + j] * S[r + 1, j]
        S[r + 2, i] = acc
    for i in range(n):
        xh[i] = S[r + 2, i]
    return f


@njit(cache=True, inline="always")
def sm_uio_step(
    z,
    xh1,
    xh2,
    state,
    eps,
    rho,
    theta,
    eps_dot_m,
    rho_dot_m,
    has_rates,
    V_f,
    V_b,
    coef,
    order,
    h,
    u_seq,
    M1,
    K1,
    M2,
    K2,
    mu_f,
    mu_F,
    work,
    S,
    out,
):
    """Both observers, fault estimates (24)/(28) through filter (30), isolation (29).

    ``state`` = [started, f_s, f_d, R_f, R_b]; ``out`` = [R_f, R_b, dV_f, dV_b];
    ``S`` = scratch, shape (8, 4).
    """
    if state[0] == 0.0:
        z[0, 0] = eps
        z[1, 0] = rho
        xh1[0] = eps
        xh2[0] = rho
        xh2[1] = theta
        state[0] = 1.0
    if has_rates:
        eps_dot, rho_dot = eps_dot_m, rho_dot_m
    else:
        _diff_update(z[0], eps, coef[0], order, h, work)
        _diff_update(z[1], rho, coef[1], order, h, work)
        eps_dot, rho_dot = z[0, 1], z[1, 1]
    S[3, 0] = eps + eps_dot  # C1 = [1 1]  (21)
    S[7, 0] = rho + rho_dot  # C2 = [[1 0 1 0], [0 1 0 0]]  (25)
    S[7, 1] = theta
    f_s = smo_update(xh1, V_f + V_b - u_seq, M1, K1, S, 0)
    f_d = smo_update(xh2, V_f - V_b, M2, K2, S, 4)
    _lowpass_pair(state, 1, f_s, f_d, mu_f, h)  # (30)
    R_f = state[1] + state[2]  # (29a)
    R_b = state[1] - state[2]  # (29b)
    _lowpass_pair(state, 3, R_f, R_b, mu_F, h)  # optional extra smoothing, as (31)
    _emit(out, state[3], state[4])


@njit(cache=True)
def sm_uio_run(
    angles,
    rates,
    inputs,
    has_rates,
    z,
    xh1,
    xh2,
    state,
    coef,
    order,
    h,
    u_seq,
    M1,
    K1,
    M2,
    K2,
    mu_f,
    mu_F,
):
    n = angles.shape[0]
    out = np.empty((n, 4))
    work = np.empty(order + 1)
    row = np.empty(4)
    S = np.zeros((8, 4))
    for k in range(n):
        r_e = rates[k, 0] if has_rates else 0.0
        r_r = rates[k, 1] if has_rates else 0.0
        sm_uio_step(
            z,
            xh1,
            xh2,
            state,
            angles[k, 0],
            angles[k, 1],
            angles[k, 2],
            r_e,
            r_r,
            has_rates,
            inputs[k, 0],
            inputs[k, 1],
            coef,
            order,
            h,
            u_seq,
            M1,
            K1,
            M2,
            K2,
            mu_f,
            mu_F,
            work,
            S,
            row,
        )
        for i in range(4):
            out[k, i] = row[i]
    return out


# ---------------------------------------------------------------------------------------
# Residual evaluation


@njit(cache=True)
def alarm_logic(score, threshold, confirm_n, hold_n):
    """Alarm sequence from |score| > threshold, confirmed and held.

    The alarm rises once |score| has exceeded ``threshold`` for ``confirm_n`` consecutive
    samples (1 = at once) and falls ``hold_n`` samples after it last did.
    """
    n = score.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    run = 0
    since = hold_n + 1
    on = False
    for k in range(n):
        if abs(score[k]) > threshold:
            run += 1
        else:
            run = 0
        if run >= confirm_n:
            on = True
            since = 0
        elif on:
            since += 1
            if since > hold_n:
                on = False
        out[k] = on
    return out
