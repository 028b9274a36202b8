"""Closed-loop simulation: :func:`simulate` turns a scenario and a seed into a :class:`Trace`.

The fixed-step loop itself is the numba kernel ``closed_loop`` at the end of this module.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from fdi_bench.sim.controllers import cta_constants, cta_elevation, cta_pitch_travel
from fdi_bench.sim.differentiator import levant_coefficients, levant_step
from fdi_bench.sim.faults import fault_profiles
from fdi_bench.sim.plant import WORKSPACE
from fdi_bench.sim.scenario import Scenario, load_scenario
from fdi_bench.sim.trace import Trace

__all__ = ["Trace", "simulate"]

# Status codes returned by closed_loop.
OK = 0
NONFINITE = 1
LEFT_WORKSPACE = 2

# Noise streams are keyed so that switching gyros on does not change the angle noise.
_STREAM_ANGLES, _STREAM_GYROS = 1, 2


def _noise(sc: Scenario, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Angle and gyro noise per controller sample (the gyro array is empty without gyros)."""
    n_samp = sc.n_samples
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, _STREAM_ANGLES])))
    a = sc.sensors.noise
    noise = rng.uniform(-a, a, size=(n_samp, 3)) if a > 0 else np.zeros((n_samp, 3))
    if sc.sensors.gyros:
        rng_g = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, _STREAM_GYROS])))
        b = sc.sensors.gyro_noise
        gyro_noise = rng_g.uniform(-b, b, size=(n_samp, 3)) if b > 0 else np.zeros((n_samp, 3))
    else:
        gyro_noise = np.zeros((0, 3))
    if sc.feedback == "truth":
        noise[:] = 0.0
    return noise, gyro_noise


def simulate(scenario: Scenario | str, seed: int = 0, salt: int | None = None) -> Trace:
    """Simulate the closed loop of ``scenario`` with measurement noise drawn from ``seed``.

    The same scenario and seed give a bit-identical trace. A run that leaves the workspace
    of Table 1 or goes non-finite stops there and is flagged (``trace.diverged``). Ranges
    in the scenario are drawn from ``seed`` (and ``salt``, for held-out draws); the trace's
    ``scenario`` is the drawn one.
    """
    sc = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    sc = sc.drawn(seed, salt)
    n_steps, ratio, n_samp = sc.n_steps, sc.ratio, sc.n_samples
    gamma, bias, active = fault_profiles(sc.faults, np.arange(n_steps) * sc.dt)
    noise, gyro_noise = _noise(sc, seed)
    coef = np.stack([levant_coefficients(sc.differentiator.order, L) for L in sc.differentiator.L])
    steps = np.array([n_steps, ratio, sc.differentiator.order, sc.feedback == "truth"])
    reals = np.array(
        [sc.dt, 0.0, sc.actuator.mu, sc.actuator.V_max, WORKSPACE["eps"], WORKSPACE["rho"]]
    )
    params = (sc.plant.as_array(), sc.model.as_array(), sc.gains.as_array(), reals)
    outs = (
        np.empty((n_samp, 6)),
        np.empty((n_samp, 3)),
        np.empty((gyro_noise.shape[0], 3)),
        np.empty((n_samp, 2)),
        np.empty((n_samp, 2)),
    )
    start = time.perf_counter()
    n_rec, status, step = closed_loop(
        np.asarray(sc.initial_state, dtype=np.float64),
        steps.astype(np.int64),
        params,
        coef,
        (gamma, bias),
        (noise, gyro_noise, sc.quanta()),
        outs,
    )
    wall = time.perf_counter() - start
    del noise, gyro_noise
    idx = np.arange(n_rec) * ratio
    # Truth at the sample instants, as (n, 2) views of the (2, n) profiles.
    if ratio == 1 and n_rec == n_steps:
        truth = gamma.T, bias.T, active.T
    else:
        truth = gamma[:, idx].T, bias[:, idx].T, active[:, idx].T

    def trim(arr):
        return arr if n_rec == arr.shape[0] else arr[:n_rec].copy()

    out_x, out_y, out_gyro, out_V, out_Va = (trim(o) for o in outs)
    diverged = status != OK
    return Trace(
        scenario=sc,
        seed=seed,
        time=idx * sc.dt,
        states=out_x,
        measurements=out_y,
        gyros=out_gyro if sc.sensors.gyros else None,
        inputs=out_V,
        applied=out_Va,
        gamma=truth[0],
        bias=truth[1],
        fault_active=truth[2],
        diverged=bool(diverged),
        diverged_at=float(step * sc.dt) if diverged else None,
        divergence=_DIVERGENCE.get(status, ""),
        wall_time=wall,
    )


_DIVERGENCE = {
    NONFINITE: "state became non-finite",
    LEFT_WORKSPACE: "left the workspace of Table 1 (|eps| <= 25 deg, |rho| <= 90 deg)",
}


# ---------------------------------------------------------------------------------------
# Kernel


@njit(cache=True, inline="always")
def _measure(x, noise, j, quant, y):
    """Measured angles y = x + noise, rounded to the encoder quanta where there are any."""
    for c in range(3):
        yc = x[c] + noise[j, c]
        if quant[c] > 0.0:
            yc = math.floor(yc / quant[c] + 0.5) * quant[c]
        y[c] = yc


@njit(cache=True, inline="always")
def _plant_step(x, F_f, F_b, Va_f, Va_b, plant, dt, mu, first):
    """One explicit-Euler step of (1a)-(1c) with the motor lag (20); returns the thrusts."""
    J_eps, J_rho, J_theta, K_f, L_a, L_h, tau_g = (
        plant[0],
        plant[1],
        plant[2],
        plant[3],
        plant[4],
        plant[5],
        plant[6],
    )
    if mu <= 0.0 or first:  # ideal motors, or the thrust starting at its commanded value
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
    return F_f, F_b


@njit(cache=True, inline="always")
def _status(x, eps_max, rho_max):
    for c in range(6):
        if not math.isfinite(x[c]):
            return NONFINITE
    if abs(x[0]) > eps_max or abs(x[1]) > rho_max:
        return LEFT_WORKSPACE
    return OK


@njit(cache=True)
def closed_loop(x0, steps, params, coef, faults, noise_in, outs):
    """Fixed-step (ODE1) closed loop: plant (1)+(20) at ``dt``, controller every ``ratio`` steps.

    ``steps`` = [n_steps, ratio, differentiator order, truth feedback (0/1)];
    ``params`` = (plant, model, gains, [dt, eps_bar, mu, V_max, eps_max, rho_max]);
    ``coef``: one row of Levant gains per angle; ``faults`` = (gamma, bias), each
    2 x n_steps (front then back) per plant step; ``noise_in`` = (angle noise per sample,
    gyro noise per sample or empty, encoder quanta, 0 = none); ``outs`` = (x, y, gyros, V,
    V applied) written per controller sample. Returns ``(n_recorded, status, step)``,
    ``step`` being where the run diverged (or -1).
    """
    n_steps, ratio, order, truth_feedback = steps[0], steps[1], steps[2], steps[3] != 0
    plant, model, gains, reals = params
    dt, eps_bar, mu, v_max, eps_max, rho_max = (
        reals[0],
        reals[1],
        reals[2],
        reals[3],
        reals[4],
        reals[5],
    )
    gamma, bias = faults
    noise, gyro_noise, quant = noise_in
    out_x, out_y, out_gyro, out_V, out_Va = outs
    h = ratio * dt
    kc = cta_constants(model, eps_bar)
    x = x0.copy()
    z = np.zeros((3, order + 1))
    work = np.empty(order + 1)
    y = np.empty(3)
    v1 = v2 = V_f = V_b = F_f = F_b = 0.0
    j = -1
    countdown = 0
    for k in range(n_steps):
        sample = countdown == 0
        if sample:
            countdown = ratio
            j += 1
            _measure(x, noise, j, quant, y)
            if k == 0:
                for c in range(3):
                    z[c, 0] = y[c]
            for c in range(3):
                levant_step(z[c], y[c], coef[c], order, h, work)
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
            if gyro_noise.shape[0] > 0:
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
        F_f, F_b = _plant_step(x, F_f, F_b, Va_f, Va_b, plant, dt, mu, k == 0)
        status = _status(x, eps_max, rho_max)
        if status != OK:
            return j + 1, status, k + 1
    return j + 1, OK, -1
