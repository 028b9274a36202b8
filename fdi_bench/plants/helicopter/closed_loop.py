"""The helicopter's closed loop: (1a)-(1c) with the motor lag (20) and saturation, the CTA
laws (10)-(15) fed by the Levant differentiator (19), as numba kernels.

:class:`HelicopterRun` advances one run piece by piece through ``closed_loop`` (the
paper's discretizations) or ``closed_loop_general`` (any differentiator discretization,
RK4 for the plant); :func:`simulate_open_loop` drives the plant alone.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from fdi_bench.plants.helicopter import model
from fdi_bench.plants.helicopter.controllers import (
    cta_constants,
    elevation_law,
    pitch_travel_law,
)
from fdi_bench.plants.helicopter.model import WORKSPACE, PlantParams
from fdi_bench.plants.helicopter.spec import HELICOPTER
from fdi_bench.sim.differentiator import (
    diff_step,
    differentiator_coefficients,
    levant3_euler,
    scheme_code,
)
from fdi_bench.sim.faults import fault_profiles
from fdi_bench.sim.noise import MeasurementNoise, measured
from fdi_bench.sim.trace import Trace
from fdi_bench.validation import check_number

if TYPE_CHECKING:
    from fdi_bench.sim.scenario import Scenario

__all__ = ["HelicopterRun", "simulate_open_loop", "closed_loop", "closed_loop_general"]

# Status codes returned by closed_loop.
OK = 0
NONFINITE = 1
LEFT_WORKSPACE = 2

INTEGRATORS = ("euler", "rk4")
# The loop's scalars between chunks: v1, v2, V_f, V_b, F_f, F_b.
_CARRY = 6


class HelicopterRun:
    """One closed-loop run, advanced piece by piece by the kernel ``closed_loop``."""

    def __init__(self, sc: Scenario, seed: int, salt: int | None = None):
        self.sc, self.seed = sc, seed
        self.noise = MeasurementNoise(sc, seed, salt)
        d = sc.differentiator
        self.coef = np.stack(
            [differentiator_coefficients(d.order, L, d.discretization) for L in d.L]
        )
        self.codes = (scheme_code(d.discretization), INTEGRATORS.index(sc.plant_integrator))
        reals = np.array(
            [sc.dt, 0.0, sc.actuator.mu, sc.actuator.V_max, WORKSPACE["eps"], WORKSPACE["rho"]]
        )
        self.params = (sc.plant.as_array(), sc.model.as_array(), sc.gains.as_array(), reals)
        self.x = np.array(sc.initial_state, dtype=np.float64)
        self.z = np.zeros((3, sc.differentiator.order + 1))
        self.carry = np.zeros(_CARRY)
        self.k = 0  # plant steps done

    def pieces(self, per: int) -> Iterator[Trace]:
        sc = self.sc
        while self.k < sc.n_steps:
            trace = self._piece(min(per, sc.n_steps - self.k))
            yield trace
            if trace.diverged:
                return

    def _piece(self, n: int) -> Trace:
        sc, ratio, k0 = self.sc, self.sc.ratio, self.k
        j0 = -(-k0 // ratio)  # samples before this piece (pieces hold whole periods)
        n_samp = -(-(k0 + n) // ratio) - j0
        steps_t = (k0 + np.arange(n)) * sc.dt
        gamma, bias, active = fault_profiles(sc.faults, steps_t, HELICOPTER.motors)
        noise, gyro_noise = self.noise.draw(n_samp)
        steps = np.array(
            [n, ratio, sc.differentiator.order, sc.feedback == "truth", k0, *self.codes]
        )
        outs = (
            np.empty((n_samp, 6)),
            np.empty((n_samp, 3)),
            np.empty((gyro_noise.shape[0], 3)),
            np.empty((n_samp, 2)),
            np.empty((n_samp, 2)),
        )
        start = time.perf_counter()
        kernel = closed_loop if self.codes == (0, 0) else closed_loop_general
        n_rec, status, step = kernel(
            self.x,
            self.z,
            self.carry,
            steps.astype(np.int64),
            self.params,
            self.coef,
            (gamma, bias),
            (noise, gyro_noise, sc.quanta()),
            outs,
        )
        wall = time.perf_counter() - start
        del noise, gyro_noise
        self.k = k0 + n if status == OK else sc.n_steps
        # Truth at the sample instants, as (n, 2) views of the (2, n) profiles.
        if ratio == 1 and n_rec == n:
            truth = gamma.T, bias.T, active.T
        else:
            idx = np.arange(n_rec) * ratio  # sample instants, in this piece's plant steps
            truth = gamma[:, idx].T, bias[:, idx].T, active[:, idx].T

        def trim(arr):
            return arr if n_rec == arr.shape[0] else arr[:n_rec].copy()

        # The sample instants: the steps themselves when the controller samples every step.
        times = trim(steps_t) if ratio == 1 else ((j0 + np.arange(n_rec)) * ratio) * sc.dt

        out_x, out_y, out_gyro, out_V, out_Va = (trim(o) for o in outs)
        diverged = status != OK
        return Trace(
            scenario=sc,
            seed=self.seed,
            time=times,
            states=out_x,
            measurements=out_y,
            gyros=out_gyro if sc.sensors.gyros else None,
            inputs=out_V,
            applied=out_Va,
            gamma=truth[0],
            bias=truth[1],
            fault_active=truth[2],
            diverged=bool(diverged),
            diverged_at=float((k0 + step) * sc.dt) if diverged else None,
            divergence=_DIVERGENCE.get(status, ""),
            wall_time=wall,
        )


def simulate_open_loop(
    voltage,
    duration: float,
    dt: float,
    *,
    plant: PlantParams | None = None,
    mu: float = 0.2,
    x0=None,
    integrator: str = "euler",
) -> np.ndarray:
    """The plant (1a)-(1c) with the motor lag (20), driven open-loop: the final state.

    ``voltage(t)`` gives the applied voltages (front, back) at the times ``t`` (an array),
    shape (len(t), 2); it is evaluated at each step's start (and, for ``rk4``, middle and
    end). ``x0`` is the initial state in radians (default 0); the thrusts start at their
    commanded value. Returns ``[eps, rho, theta, eps_dot, rho_dot, theta_dot]`` at
    ``duration``. The closed loop uses the same step functions, with the voltages held.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    check_number(dt, low=0.0, low_open=True)
    n = int(round(check_number(duration, low=0.0) / dt))
    p = (plant or PlantParams()).as_array()
    x = np.zeros(6) if x0 is None else np.array(x0, dtype=np.float64)
    F = np.zeros(2)
    rk4 = integrator == "rk4"
    per = 1_000_000  # steps per call: the voltages of a piece at a time
    for k0 in range(0, n, per):
        k = np.arange(k0, min(n, k0 + per))
        t = k * dt
        v0 = np.ascontiguousarray(voltage(t), dtype=np.float64)
        vh = np.ascontiguousarray(voltage(t + 0.5 * dt), dtype=np.float64) if rk4 else v0
        v1 = np.ascontiguousarray(voltage(t + dt), dtype=np.float64) if rk4 else v0
        _open_loop(x, F, v0, vh, v1, p, float(dt), float(mu), rk4, k0 == 0)
    return x


@njit(cache=True)
def _open_loop(x, F, v0, vh, v1, plant, dt, mu, rk4, first):
    stages = np.empty((3, 6))  # RK4: stage slope, weighted sum, stage state
    F_f, F_b = F[0], F[1]
    for k in range(v0.shape[0]):
        f = first and k == 0
        if rk4:
            F_f, F_b = _plant_rk4_step(
                x, F_f, F_b, v0[k, 0], v0[k, 1], vh[k, 0], vh[k, 1], v1[k, 0], v1[k, 1],
                plant, dt, mu, f, stages,
            )  # fmt: skip
        else:
            F_f, F_b = _plant_step(x, F_f, F_b, v0[k, 0], v0[k, 1], plant, dt, mu, f)
    F[0], F[1] = F_f, F_b


_DIVERGENCE = {
    NONFINITE: "state became non-finite",
    LEFT_WORKSPACE: "left the workspace of Table 1 (|eps| <= 25 deg, |rho| <= 90 deg)",
}


# ---------------------------------------------------------------------------------------
# Kernel


# (1a)-(1c) as the kernels call it: the one definition, compiled and inlined into each.
accelerations = njit(cache=True, inline="always")(model.accelerations)


@njit(cache=True, inline="always")
def _plant_step(x, F_f, F_b, Va_f, Va_b, plant, dt, mu, first):
    """One explicit-Euler step of (1a)-(1c) with the motor lag (20); returns the thrusts."""
    x[0], x[1], x[2], x[3], x[4], x[5], F_f, F_b = _euler_step(
        x[0], x[1], x[2], x[3], x[4], x[5], F_f, F_b, Va_f, Va_b,
        plant[0], plant[1], plant[2], plant[3], plant[4], plant[5], plant[6], dt, mu, first,
    )  # fmt: skip
    return F_f, F_b


@njit(cache=True, inline="always")
def _euler_step(x0, x1, x2, x3, x4, x5, F_f, F_b, Va_f, Va_b, J_eps, J_rho, J_theta, K_f,
                L_a, L_h, tau_g, dt, mu, first):  # fmt: skip
    """:func:`_plant_step` on plain floats: the new state x0..x5 and thrusts F_f, F_b."""
    if mu <= 0.0 or first:  # ideal motors, or the thrust starting at its commanded value
        F_f = K_f * Va_f
        F_b = K_f * Va_b
    eps_dd, rho_dd, theta_dd = accelerations(x0, x1, F_f, F_b, J_eps, J_rho, J_theta, L_a,
                                             L_h, tau_g)  # fmt: skip
    if mu > 0.0:  # (20): mu dF/dt + F = K_f V*
        F_f += dt / mu * (K_f * Va_f - F_f)
        F_b += dt / mu * (K_f * Va_b - F_b)
    return (x0 + dt * x3, x1 + dt * x4, x2 + dt * x5, x3 + dt * eps_dd, x4 + dt * rho_dd,
            x5 + dt * theta_dd, F_f, F_b)  # fmt: skip


@njit(cache=True, inline="always")
def _derivs(x, F_f, F_b, plant, out):
    """(1a)-(1c): the state's rates for thrusts F_f, F_b (out: 6 values)."""
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3], out[4], out[5] = accelerations(x[0], x[1], F_f, F_b, plant[0], plant[1],
                                           plant[2], plant[4], plant[5], plant[6])  # fmt: skip


@njit(cache=True, inline="always")  # only closed_loop_general and _open_loop use it
def _plant_rk4_step(x, F_f, F_b, Va0, Va1, Vh0, Vh1, Ve0, Ve1, plant, dt, mu, first, work):
    """One classical Runge-Kutta step of (1a)-(1c) with the lag (20) as two more states;
    the applied voltages at the step's start, middle and end (held constant in the loop)."""
    K_f = plant[3]
    if mu <= 0.0 or first:
        F_f = K_f * Va0
        F_b = K_f * Va1
    k, acc, xs = work[0], work[1], work[2]
    lag = mu > 0.0
    Fs_f, Fs_b = F_f, F_b
    g_f = g_b = acc_f = acc_b = 0.0
    for s in range(4):  # stages at offsets 0, dt/2, dt/2, dt, weights 1, 2, 2, 1
        a = 0.0 if s == 0 else (0.5 if s < 3 else 1.0)
        v_f = Va0 if s == 0 else (Vh0 if s < 3 else Ve0)
        v_b = Va1 if s == 0 else (Vh1 if s < 3 else Ve1)
        for c in range(6):
            xs[c] = x[c] if s == 0 else x[c] + a * dt * k[c]
        if s > 0:
            Fs_f = F_f + a * dt * g_f if lag else K_f * v_f
            Fs_b = F_b + a * dt * g_b if lag else K_f * v_b
        _derivs(xs, Fs_f, Fs_b, plant, k)
        g_f = (K_f * v_f - Fs_f) / mu if lag else 0.0
        g_b = (K_f * v_b - Fs_b) / mu if lag else 0.0
        w = 1.0 if s == 0 or s == 3 else 2.0
        for c in range(6):
            acc[c] = k[c] if s == 0 else acc[c] + w * k[c]
        acc_f = g_f if s == 0 else acc_f + w * g_f
        acc_b = g_b if s == 0 else acc_b + w * g_b
    for c in range(6):
        x[c] += dt / 6.0 * acc[c]
    if lag:
        F_f += dt / 6.0 * acc_f
        F_b += dt / 6.0 * acc_b
    return F_f, F_b


@njit(cache=True, inline="always")
def _status(x, eps_max, rho_max):
    for c in range(6):
        if not math.isfinite(x[c]):
            return NONFINITE
    if abs(x[0]) > eps_max or abs(x[1]) > rho_max:
        return LEFT_WORKSPACE
    return OK


@njit(cache=True, error_model="numpy")
def closed_loop(x, z, carry, steps, params, coef, faults, noise_in, outs):
    """Fixed-step closed loop: plant (1)+(20) at ``dt``, controller every ``ratio`` steps,
    with the paper's discretizations (explicit Euler, ODE1, for the plant and the
    differentiator; :func:`closed_loop_general` takes the others).

    Runs ``n`` plant steps from global step ``k0``, continuing the state: ``x`` (plant),
    ``z`` (differentiator, one row per angle) and ``carry`` (v1, v2, V_f, V_b, F_f, F_b)
    are updated in place, so consecutive calls equal one long call.
    ``steps`` = [n, ratio, differentiator order, truth feedback (0/1), k0, differentiator
    discretization (0 euler, 1 livne-levant, 2 implicit), plant integrator (0 euler, 1 rk4)];
    ``params`` = (plant, model, gains, [dt, eps_bar, mu, V_max, eps_max, rho_max]);
    ``coef``: one row of Levant gains per angle; ``faults`` = (gamma, bias), each
    2 x n (front then back) per plant step; ``noise_in`` = (angle noise per sample,
    gyro noise per sample or empty, encoder quanta, 0 = none); ``outs`` = (x, y, gyros, V,
    V applied) written per controller sample. Returns ``(n_recorded, status, step)``,
    ``step`` being where (in this call's steps) the run diverged (or -1).
    """
    # steps[5] and steps[6] are 0 here: a loop with no other branch in it.
    return _closed_loop(x, z, carry, steps, params, coef, faults, noise_in, outs, 0, False)


@njit(cache=True)
def closed_loop_general(x, z, carry, steps, params, coef, faults, noise_in, outs):
    """:func:`closed_loop` for any differentiator discretization and plant integrator
    (``steps[5]``, ``steps[6]``); compiled only where a scenario asks for one."""
    return _closed_loop(
        x, z, carry, steps, params, coef, faults, noise_in, outs, steps[5], steps[6] != 0
    )


@njit(cache=True, inline="always")
def _closed_loop(x, z, carry, steps, params, coef, faults, noise_in, outs, scheme, rk4):
    """The loop of :func:`closed_loop`; inlined with constant ``scheme`` and ``rk4`` the
    compiler drops the branches not taken."""
    n_steps, ratio, order, truth_feedback, k0 = (
        steps[0],
        steps[1],
        steps[2],
        steps[3] != 0,
        steps[4],
    )
    stages = np.empty((3, 6))  # RK4: stage slope, weighted sum, stage state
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
    J_eps, J_rho, J_theta, K_f, L_a, L_h, tau_g = (plant[0], plant[1], plant[2], plant[3],
                                                   plant[4], plant[5], plant[6])  # fmt: skip
    # The laws' gains and constants as floats: the loop calls no function on arrays.
    g11, g12, g13, g14 = gains[0], gains[1], gains[2], gains[3]
    g21, g22, g23, g24, g25, g26, g_c = (gains[4], gains[5], gains[6], gains[7], gains[8],
                                         gains[9], gains[10])  # fmt: skip
    kc0, kc1, kc2, kc3, kc4 = kc[0], kc[1], kc[2], kc[3], kc[4]
    q0, q1, q2 = quant[0], quant[1], quant[2]
    work = np.empty(order + 1)
    y = np.empty(3)
    v1, v2, V_f, V_b, F_f, F_b = carry[0], carry[1], carry[2], carry[3], carry[4], carry[5]
    # The loop's state lives in floats, not in x and z: the compiler cannot tell the arrays
    # from the outputs, so it would store and reload them at every step. Written back at
    # the end; the other differentiators (diff_step) keep z in place.
    x0, x1, x2, x3, x4, x5 = x[0], x[1], x[2], x[3], x[4], x[5]
    paper_diff = scheme == 0 and order == 3  # the paper's differentiator, on floats
    a0 = a1 = a2 = a3 = b0 = b1 = b2 = b3 = c0 = c1 = c2 = c3 = 0.0  # z rows: eps, rho, theta
    ca0 = ca1 = ca2 = ca3 = cb0 = cb1 = cb2 = cb3 = cc0 = cc1 = cc2 = cc3 = 0.0  # their gains
    if paper_diff:
        a0, a1, a2, a3 = z[0, 0], z[0, 1], z[0, 2], z[0, 3]
        b0, b1, b2, b3 = z[1, 0], z[1, 1], z[1, 2], z[1, 3]
        c0, c1, c2, c3 = z[2, 0], z[2, 1], z[2, 2], z[2, 3]
        ca0, ca1, ca2, ca3 = coef[0, 0], coef[0, 1], coef[0, 2], coef[0, 3]
        cb0, cb1, cb2, cb3 = coef[1, 0], coef[1, 1], coef[1, 2], coef[1, 3]
        cc0, cc1, cc2, cc3 = coef[2, 0], coef[2, 1], coef[2, 2], coef[2, 3]
    j = -1
    stop = -1
    for k in range(n_steps):
        kg = k0 + k
        sample = kg % ratio == 0
        if sample:
            j += 1
            y0 = measured(x0, noise[j, 0], q0)
            y1 = measured(x1, noise[j, 1], q1)
            y2 = measured(x2, noise[j, 2], q2)
            if paper_diff:
                if kg == 0:
                    a0, b0, c0 = y0, y1, y2
                a0, a1, a2, a3 = levant3_euler(a0, a1, a2, a3, y0, ca0, ca1, ca2, ca3, h)
                b0, b1, b2, b3 = levant3_euler(b0, b1, b2, b3, y1, cb0, cb1, cb2, cb3, h)
                c0, c1, c2, c3 = levant3_euler(c0, c1, c2, c3, y2, cc0, cc1, cc2, cc3, h)
                ed, rd, thd = a1, b1, c1
            else:
                y[0], y[1], y[2] = y0, y1, y2
                if kg == 0:
                    for c in range(3):
                        z[c, 0] = y[c]
                for c in range(3):
                    diff_step(z[c], y[c], coef[c], order, h, work, scheme)
                ed, rd, thd = z[0, 1], z[1, 1], z[2, 1]
            if truth_feedback:
                e, r, th, ed, rd, thd = x0, x1, x2, x3, x4, x5
            else:
                e, r, th = y0, y1, y2
            u_s, v1_dot = elevation_law(e, ed, v1, g11, g12, g13, g14, kc0, kc1, kc2)
            u_d, v2_dot = pitch_travel_law(
                r, th, rd, thd, v2, g21, g22, g23, g24, g25, g26, g_c, kc3, kc4
            )
            v1 += h * v1_dot
            v2 += h * v2_dot
            V_f = min(max(0.5 * (u_s + u_d), -v_max), v_max)
            V_b = min(max(0.5 * (u_s - u_d), -v_max), v_max)
            out_x[j, 0], out_x[j, 1], out_x[j, 2] = x0, x1, x2
            out_x[j, 3], out_x[j, 4], out_x[j, 5] = x3, x4, x5
            out_y[j, 0], out_y[j, 1], out_y[j, 2] = y0, y1, y2
            if gyro_noise.shape[0] > 0:
                out_gyro[j, 0] = x3 + gyro_noise[j, 0]
                out_gyro[j, 1] = x4 + gyro_noise[j, 1]
                out_gyro[j, 2] = x5 + gyro_noise[j, 2]
            out_V[j, 0] = V_f
            out_V[j, 1] = V_b
        # (2)-(3) and the additive fault; the motor cannot exceed its supply either.
        Va_f = min(max(gamma[0, k] * V_f + bias[0, k], -v_max), v_max)
        Va_b = min(max(gamma[1, k] * V_b + bias[1, k], -v_max), v_max)
        if sample:
            out_Va[j, 0] = Va_f
            out_Va[j, 1] = Va_b
        if rk4:  # the voltages are held over the step (zero-order hold)
            x[0], x[1], x[2], x[3], x[4], x[5] = x0, x1, x2, x3, x4, x5
            F_f, F_b = _plant_rk4_step(
                x, F_f, F_b, Va_f, Va_b, Va_f, Va_b, Va_f, Va_b, plant, dt, mu, kg == 0, stages
            )
            x0, x1, x2, x3, x4, x5 = x[0], x[1], x[2], x[3], x[4], x[5]
        else:
            x0, x1, x2, x3, x4, x5, F_f, F_b = _euler_step(
                x0, x1, x2, x3, x4, x5, F_f, F_b, Va_f, Va_b,
                J_eps, J_rho, J_theta, K_f, L_a, L_h, tau_g, dt, mu, kg == 0,
            )  # fmt: skip
        if abs(x0) > eps_max or abs(x1) > rho_max or not (
            math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)
            and math.isfinite(x3) and math.isfinite(x4) and math.isfinite(x5)
        ):  # fmt: skip
            stop = k + 1
            break
    x[0], x[1], x[2], x[3], x[4], x[5] = x0, x1, x2, x3, x4, x5
    if paper_diff:
        z[0, 0], z[0, 1], z[0, 2], z[0, 3] = a0, a1, a2, a3
        z[1, 0], z[1, 1], z[1, 2], z[1, 3] = b0, b1, b2, b3
        z[2, 0], z[2, 1], z[2, 2], z[2, 3] = c0, c1, c2, c3
    if stop >= 0:
        return j + 1, _status(x, eps_max, rho_max), stop
    carry[0], carry[1], carry[2], carry[3], carry[4], carry[5] = v1, v2, V_f, V_b, F_f, F_b
    return j + 1, OK, -1
