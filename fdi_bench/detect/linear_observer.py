"""Linear fault-estimating observers of the two channels, for the model-based baselines.

The design model is the linearization (6) split as the elevation subsystem (8), input
u_s = V_f + V_b - u_seq, output eps, and the pitch-travel subsystem (12), input
u_d = V_f - V_b, outputs rho and theta. Each channel is augmented

- optionally with the motor lag (20), one state w per channel: mu w' = -w + (u + f), so
  that B drives w instead of the acceleration (``mu = 0``: not modelled, as the paper);
- with one actuator-fault state f that adds to the input, u + f (the fault reaches the
  plant exactly as the commanded voltage does, Table 3), last in the state vector.

These f are the unknown inputs f_s and f_d that the paper's sliding-mode UIOs estimate
((24), (28)); the scores are R_f = f_s + f_d and R_b = f_s - f_d (29), twice the volts
lost per motor (Table 3).

A detector (``kalman``, ``pi-observer``) only chooses the gain; sampled at the record's
period the observer is the linear recursion x <- Phi x + B u + L y, run by
:func:`observer_run` on both channels.
"""

from __future__ import annotations

import math

import control
import numpy as np
from numba import njit

from fdi_bench.detect.detector import Detector, Measurements, StreamInfo
from fdi_bench.numerics import kernel_input
from fdi_bench.plants.helicopter.model import (
    PlantParams,
    elevation_subsystem,
    equilibrium_input,
    pitch_travel_subsystem,
)

__all__ = [
    "ChannelObserver",
    "channel_models",
    "pack_observer",
    "observer_state",
    "observer_run",
    "sensor_variance",
]


def _augment(sys: control.StateSpace, mu: float, name: str) -> control.StateSpace:
    A, B, C = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C))
    states = list(sys.state_labels)
    if mu > 0.0:  # (20): the input reaches the dynamics through w
        n = A.shape[0]
        A = np.block([[A, B], [np.zeros((1, n)), -np.ones((1, 1)) / mu]])
        B = np.vstack([np.zeros((n, 1)), np.ones((1, 1)) / mu])
        C = np.hstack([C, np.zeros((C.shape[0], 1))])
        states.append("w")
    n = A.shape[0]
    A = np.block([[A, B], [np.zeros((1, n + 1))]])  # f' = 0 (driven by noise in a filter)
    B = np.vstack([B, np.zeros((1, 1))])
    C = np.hstack([C, np.zeros((C.shape[0], 1))])
    states.append("f")
    return control.ss(A, B, C, np.zeros((C.shape[0], 1)), states=states, name=name)


def channel_models(
    model: PlantParams, mu: float = 0.0
) -> tuple[control.StateSpace, control.StateSpace]:
    """The elevation and pitch-travel design models with the fault state (last).

    Parameters
    ----------
    model : PlantParams
        Design model (the stream's, with any overrides).
    mu : float
        Motor lag (20) to model, seconds; 0 leaves it out.

    Returns
    -------
    (StateSpace, StateSpace)
        Elevation: states eps, eps_dot[, w], f; output eps. Pitch-travel: states rho,
        theta, rho_dot, theta_dot[, w], f; outputs rho, theta. Input: u_s or u_d.
    """
    elev = elevation_subsystem(model)
    elev = control.ss(elev.A, elev.B, elev.C, elev.D, states=["eps", "eps_dot"])
    pitch = pitch_travel_subsystem(model)
    pitch = control.ss(
        pitch.A, pitch.B, pitch.C, pitch.D, states=["rho", "theta", "rho_dot", "theta_dot"]
    )
    return _augment(elev, mu, "elevation"), _augment(pitch, mu, "pitch-travel")


def pack_observer(Phi: np.ndarray, B: np.ndarray, L: np.ndarray) -> np.ndarray:
    """One channel's sampled observer x <- Phi x + B u + L y packed for the kernel, as
    the transpose of [Phi | B | L] (shape n + 1 + p by n)."""
    return np.ascontiguousarray(np.hstack([Phi, B, L]).T, dtype=np.float64)


def observer_state(model: PlantParams, P1: np.ndarray, P2: np.ndarray):
    """Fresh kernel arguments for two packed channel observers: (state, design)."""
    n1, n2 = P1.shape[1], P2.shape[1]
    scal = np.array([equilibrium_input(model)])  # operating point, eps_bar = 0
    st = (np.zeros(n1), np.zeros(n2), np.zeros(1), np.empty(max(n1, n2)))
    return st, (P1, P2, scal)


class ChannelObserver(Detector):
    """Base of the detectors that are a sampled linear observer of both channels.

    A subclass validates its parameters and returns the two packed observers from
    ``_observers(model, info)``; stepping and the batch kernel are shared.
    """

    estimate_names = ("dV_front", "dV_back")

    def _observers(self, model: PlantParams, info: StreamInfo) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _reset(self, info: StreamInfo) -> None:
        model = self._design_model(info)
        # The gains (python-control designs, 3 to 120 ms) are kept per model.
        P1, P2 = self._kept_design(model, info, lambda: self._observers(model, info))
        self._st, self._design = observer_state(model, P1, P2)

    def _update(self, t: float, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        return observer_run(
            kernel_input(y[None, :3]),
            kernel_input(u[None, :2]),
            self._st,
            self._design,
        )[0]

    def _run(self, meas: Measurements) -> np.ndarray:
        return observer_run(
            kernel_input(meas.angles),
            kernel_input(meas.inputs),
            self._st,
            self._design,
        )


# ---------------------------------------------------------------------------------------
# Kernel: ``update`` runs it on one sample, so that the two agree bit for bit. The loop is
# written out (no helper that takes arrays): numba compiles such calls to slower code.


@njit(cache=True, error_model="numpy")
def observer_run(angles, inputs, st, design):
    """Both channel observers per sample; returns (n, 4) = [R_f, R_b, dV_f, dV_b].

    ``st`` = (x_hat elevation, x_hat pitch-travel, [started], work), updated in place;
    ``design`` = (packed elevation observer, packed pitch-travel observer, [u_seq]). The
    positions in x_hat start at the first measurement, every other state at 0 (the
    operating point). Each packed observer is the transpose of [Phi | B | L]: column-wise
    accumulation keeps the n sums independent (and vectorizable).
    """
    x1, x2, started, work = st
    P1, P2, scal = design
    n1, n2 = P1.shape[1], P2.shape[1]  # outputs: eps; rho and theta
    n = angles.shape[0]
    out = np.empty((n, 4))
    for k in range(n):
        eps, rho, theta = angles[k, 0], angles[k, 1], angles[k, 2]
        if started[0] == 0.0:
            x1[0] = eps
            x2[0] = rho
            x2[1] = theta
            started[0] = 1.0
        # The two channels written out one after the other: a loop over them (arrays
        # chosen per pass, sizes known only at run time) compiles to code ~3x slower.
        u = inputs[k, 0] + inputs[k, 1] - scal[0]  # elevation: u_s (5), y = eps
        for i in range(n1):
            work[i] = P1[n1, i] * u + P1[n1 + 1, i] * eps
        for j in range(n1):
            xj = x1[j]
            for i in range(n1):
                work[i] += P1[j, i] * xj
        for i in range(n1):
            x1[i] = work[i]
        f_s = x1[n1 - 1]
        u = inputs[k, 0] - inputs[k, 1]  # pitch-travel: u_d (5), y = [rho, theta]
        for i in range(n2):
            work[i] = P2[n2, i] * u + P2[n2 + 1, i] * rho
        for i in range(n2):
            work[i] += P2[n2 + 2, i] * theta
        for j in range(n2):
            xj = x2[j]
            for i in range(n2):
                work[i] += P2[j, i] * xj
        for i in range(n2):
            x2[i] = work[i]
        f_d = x2[n2 - 1]
        out[k, 0] = f_s + f_d  # (29a)
        out[k, 1] = f_s - f_d  # (29b)
        out[k, 2] = 0.5 * out[k, 0]  # dV: applied minus commanded volts (Table 3)
        out[k, 3] = 0.5 * out[k, 1]
    return out


def sensor_variance(noise: float, pulses) -> np.ndarray:
    """Variance of each angle measurement: uniform noise of half-width ``noise`` (a^2 / 3)
    plus, with encoders of ``pulses`` per revolution, quantization q^2 / 12, q = 2 pi / N."""
    var = np.full(3, noise**2 / 3.0)
    if pulses is not None:
        q = 2.0 * math.pi / np.asarray(pulses, dtype=float)
        var = var + q**2 / 12.0
    return var
