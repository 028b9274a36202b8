"""Closed-loop simulation: :func:`simulate` turns a scenario and a seed into a :class:`Trace`."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from fdi_bench import _kernels
from fdi_bench.differentiator import levant_coefficients
from fdi_bench.faults import fault_profiles
from fdi_bench.plant import WORKSPACE
from fdi_bench.scenario import Scenario, load_scenario

__all__ = ["Trace", "simulate", "MEASURED_COLUMNS"]

# What a real rig logs: the only columns a detector may read.
MEASURED_COLUMNS = ("t", "eps_meas", "rho_meas", "theta_meas", "V_f", "V_b")
GYRO_COLUMNS = ("eps_dot_meas", "rho_dot_meas", "theta_dot_meas")

# Noise streams are keyed so that switching gyros on does not change the angle noise.
_STREAM_ANGLES, _STREAM_GYROS = 1, 2


@dataclass
class Trace:
    """One simulated run, recorded at the controller sample period.

    Attributes
    ----------
    time : ndarray (n,)
    states : ndarray (n, 6)
        True state [eps, rho, theta, eps_dot, rho_dot, theta_dot] in rad, rad/s.
    measurements : ndarray (n, 3)
        Measured angles (noise, quantization).
    gyros : ndarray (n, 3) or None
        Measured rates, where the scenario has rate gyros.
    inputs : ndarray (n, 2)
        Commanded voltages [V_f, V_b] after saturation.
    applied : ndarray (n, 2)
        Voltages reaching the motors, after the fault.
    gamma, bias : ndarray (n, 2)
        Fault truth: efficiency and additive bias per motor.
    fault_active : ndarray of bool (n, 2)
        Whether each motor is inside a fault interval.
    diverged : bool
        True if the run left the workspace or went non-finite; it then stops at
        ``diverged_at`` (seconds) and the arrays end there.
    """

    scenario: Scenario
    seed: int
    time: np.ndarray
    states: np.ndarray
    measurements: np.ndarray
    gyros: np.ndarray | None
    inputs: np.ndarray
    applied: np.ndarray
    gamma: np.ndarray
    bias: np.ndarray
    fault_active: np.ndarray
    diverged: bool = False
    diverged_at: float | None = None
    divergence: str = ""
    wall_time: float = field(default=0.0, compare=False)

    @property
    def dt(self) -> float:
        """Sample period of the record (the controller's)."""
        return self.scenario.sample_period

    def __len__(self) -> int:
        return self.time.shape[0]

    @property
    def nbytes(self) -> int:
        arrays = [
            self.time,
            self.states,
            self.measurements,
            self.inputs,
            self.applied,
            self.gamma,
            self.bias,
            self.fault_active,
        ]
        if self.gyros is not None:
            arrays.append(self.gyros)
        return int(sum(a.nbytes for a in arrays))

    def _measured_columns(self) -> dict[str, np.ndarray]:
        cols = {
            "eps_meas": self.measurements[:, 0],
            "rho_meas": self.measurements[:, 1],
            "theta_meas": self.measurements[:, 2],
        }
        if self.gyros is not None:
            cols.update({name: self.gyros[:, i] for i, name in enumerate(GYRO_COLUMNS)})
        return cols

    def to_frame(self) -> pd.DataFrame:
        """All channels as a DataFrame (radians, volts); see ``MEASURED_COLUMNS``."""
        states = ("eps", "rho", "theta", "eps_dot", "rho_dot", "theta_dot")
        cols = {"t": self.time, **{n: self.states[:, i] for i, n in enumerate(states)}}
        cols.update(self._measured_columns())
        cols.update(
            {
                "V_f": self.inputs[:, 0],
                "V_b": self.inputs[:, 1],
                "V_f_applied": self.applied[:, 0],
                "V_b_applied": self.applied[:, 1],
                "gamma_f": self.gamma[:, 0],
                "gamma_b": self.gamma[:, 1],
                "bias_f": self.bias[:, 0],
                "bias_b": self.bias[:, 1],
                "fault_f": self.fault_active[:, 0],
                "fault_b": self.fault_active[:, 1],
            }
        )
        return pd.DataFrame(cols)

    def measured_frame(self) -> pd.DataFrame:
        """Only what a rig would log: time, measured angles (and rates), commanded voltages."""
        cols = {"t": self.time, **self._measured_columns()}
        cols.update({"V_f": self.inputs[:, 0], "V_b": self.inputs[:, 1]})
        return pd.DataFrame(cols)

    def window(self, t0: float, t1: float) -> slice:
        """Index slice of the samples with t0 <= t < t1."""
        i0, i1 = np.searchsorted(self.time, [t0, t1], side="left")
        return slice(int(i0), int(i1))

    def phases(self) -> list[tuple[float, float, tuple[bool, bool]]]:
        """Stretches of constant fault state: (start, end, (front faulty, back faulty))."""
        act = self.fault_active
        if len(self) == 0:
            return []
        change = np.flatnonzero(np.any(act[1:] != act[:-1], axis=1)) + 1
        edges = [0, *change.tolist(), len(self)]
        end_t = self.time[-1] + self.dt
        out = []
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            t_end = self.time[b] if b < len(self) else end_t
            out.append((float(self.time[a]), float(t_end), (bool(act[a, 0]), bool(act[a, 1]))))
        return out


def simulate(scenario: Scenario | str, seed: int = 0) -> Trace:
    """Simulate the closed loop of ``scenario`` with measurement noise drawn from ``seed``.

    The same scenario and seed give a bit-identical trace. A run that leaves the workspace
    of Table 1 or goes non-finite stops there and is flagged (``trace.diverged``).
    """
    sc = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    n_steps, ratio, n_samp = sc.n_steps, sc.ratio, sc.n_samples
    t_steps = np.arange(n_steps) * sc.dt
    gamma, bias, active = fault_profiles(sc.faults, t_steps)

    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, _STREAM_ANGLES])))
    a = sc.sensors.noise
    noise = rng.uniform(-a, a, size=(n_samp, 3)) if a > 0 else np.zeros((n_samp, 3))
    if sc.sensors.gyros:
        rng_g = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, _STREAM_GYROS])))
        b = sc.sensors.gyro_noise
        gyro_noise = rng_g.uniform(-b, b, size=(n_samp, 3)) if b > 0 else np.zeros((n_samp, 3))
        out_gyro = np.empty((n_samp, 3))
    else:
        gyro_noise = np.zeros((0, 3))
        out_gyro = np.zeros((0, 3))
    truth = sc.feedback == "truth"
    if truth:
        noise[:] = 0.0
    coef = np.stack([levant_coefficients(sc.differentiator.order, L) for L in sc.differentiator.L])

    out_x = np.empty((n_samp, 6))
    out_y = np.empty((n_samp, 3))
    out_V = np.empty((n_samp, 2))
    out_Va = np.empty((n_samp, 2))
    start = time.perf_counter()
    n_rec, status, step = _kernels.closed_loop(
        np.asarray(sc.initial_state, dtype=np.float64),
        n_steps,
        ratio,
        sc.dt,
        sc.plant.as_array(),
        sc.model.as_array(),
        sc.gains.as_array(),
        0.0,
        sc.actuator.mu,
        sc.actuator.V_max,
        gamma,
        bias,
        noise,
        sc.quanta(),
        gyro_noise,
        coef,
        sc.differentiator.order,
        truth,
        WORKSPACE["eps"],
        WORKSPACE["rho"],
        out_x,
        out_y,
        out_gyro,
        out_V,
        out_Va,
    )
    wall = time.perf_counter() - start
    del noise, gyro_noise
    keep = slice(0, n_rec)
    idx = np.arange(n_rec) * ratio
    # Truth at the sample instants, as (n, 2) views of the (2, n) profiles.
    if ratio == 1 and n_rec == n_steps:
        gamma_s, bias_s, active_s = gamma.T, bias.T, active.T
    else:
        gamma_s, bias_s, active_s = gamma[:, idx].T, bias[:, idx].T, active[:, idx].T
    diverged = status != _kernels.OK
    reason = ""
    if status == _kernels.NONFINITE:
        reason = "state became non-finite"
    elif status == _kernels.LEFT_WORKSPACE:
        reason = "left the workspace of Table 1 (|eps| <= 25 deg, |rho| <= 90 deg)"

    def trim(arr):
        return arr if n_rec == arr.shape[0] else arr[keep].copy()

    return Trace(
        scenario=sc,
        seed=seed,
        time=idx * sc.dt,
        states=trim(out_x),
        measurements=trim(out_y),
        gyros=trim(out_gyro) if sc.sensors.gyros else None,
        inputs=trim(out_V),
        applied=trim(out_Va),
        gamma=gamma_s,
        bias=bias_s,
        fault_active=active_s,
        diverged=bool(diverged),
        diverged_at=float(step * sc.dt) if diverged else None,
        divergence=reason,
        wall_time=wall,
    )
