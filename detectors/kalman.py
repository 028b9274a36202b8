"""Baseline: a Kalman filter with actuator-fault states on the linearized channels."""

from __future__ import annotations

import control
import numpy as np

from fdi_bench.detect.detector import StreamInfo
from fdi_bench.detect.linear_observer import (
    ChannelObserver,
    channel_models,
    pack_observer,
    sensor_variance,
)
from fdi_bench.plants.helicopter.model import PlantParams

ENCODER_PULSES = (4096, 4096, 8192)  # the rig's encoders, pulses per revolution (Section 7)


def design(model, h, *, q_fault=1e-5, noise=3e-4, pulses=ENCODER_PULSES, mu=0.0):
    """Steady-state Kalman predictors of both channels at the sample period ``h``.

    Each channel of :func:`~fdi_bench.detect.linear_observer.channel_models` is sampled
    with a zero-order hold (``control.c2d``); the fault state is a random walk whose
    per-sample increment has variance ``q_fault * h`` and the measurement noise covariance
    is diagonal (:func:`~fdi_bench.detect.linear_observer.sensor_variance`).
    ``control.dlqe`` gives the gain L of the predictor
    x(k+1|k) = A x(k|k-1) + B u(k) + L (y(k) - C x(k|k-1)), i.e. Phi = A - L C.

    Returns
    -------
    list of dict
        Per channel: ``sys`` (sampled model), ``G``, ``Q``, ``R``, ``L``, ``P`` (the a
        priori error covariance, solution of the discrete Riccati equation), ``poles``
        and ``packed`` (for the kernel).
    """
    var = sensor_variance(noise, pulses)
    out = []
    for sys, rows in zip(channel_models(model, mu), ([0], [1, 2]), strict=True):
        sysd = control.c2d(sys, h, "zoh")
        A, B, C = (np.asarray(m, dtype=float) for m in (sysd.A, sysd.B, sysd.C))
        n = A.shape[0]
        G = np.zeros((n, 1))
        G[-1, 0] = 1.0
        Q = np.array([[q_fault * h]])
        R = np.diag(var[rows])
        L, P, E = control.dlqe(A, G, C, Q, R)
        L = np.asarray(L, dtype=float)
        out.append(
            dict(
                sys=sysd,
                G=G,
                Q=Q,
                R=R,
                L=L,
                P=np.asarray(P, dtype=float),
                poles=np.asarray(E),
                packed=pack_observer(A - L @ C, B, L),
            )
        )
    return out


class KalmanFDI(ChannelObserver):
    """Kalman filter on the linearized model with two actuator-fault states.

    The elevation (8) and pitch-travel (12) subsystems, linearized about the operating point
    (6), each get a random-walk fault state f that adds to their input (u_s, u_d (5)), and
    optionally the motor lag (20). The steady-state filter is designed with
    ``control.dlqe`` on the zero-order-hold model at the sample period; its fault estimates
    are f_s and f_d, isolated by (29): R_f = f_s + f_d, R_b = f_s - f_d, twice the volts
    lost per motor (Table 3), and dV = R / 2. Measured angles only (rates are estimated).
    Augmenting the state with the unknown constant inputs is the classical bias estimator
    (Friedland, "Treatment of bias in recursive filtering", IEEE TAC 14(4), 1969).

    Parameters
    ----------
    q_fault : float
        Intensity of each fault state's random walk, V^2/s: larger is faster and noisier.
    noise : float
        Half-width a of the uniform angle noise the filter assumes, rad (variance a^2 / 3;
        the paper's simulation: 3e-4).
    pulses : sequence of 3 int, optional
        Encoder pulses per revolution assumed on eps, rho, theta (quantization variance
        q^2 / 12, q = 2 pi / pulses); default the rig's 4096, 4096, 8192; None: none.
    mu : float
        Motor lag (20) to model, seconds; 0 (default) leaves it out, as the paper does.
    K_f, model
        Design-model overrides, as for ``diff-residual``.
    """

    name = "kalman"

    def __init__(
        self, *, q_fault=1e-5, noise=3e-4, pulses=ENCODER_PULSES, mu=0.0, K_f=None, model=None
    ):
        self.q_fault = q_fault
        self.noise = noise
        self.pulses = pulses
        self.mu = mu
        self.K_f = K_f
        self.model = model

    def _observers(self, model: PlantParams, info: StreamInfo):
        q = self._check_number("q_fault", strict=True)
        noise = self._check_number("noise")
        mu = self._check_number("mu")
        pulses = None if self.pulses is None else self._check_numbers("pulses", 3, low=1.0)
        if noise == 0.0 and pulses is None:
            raise ValueError(f"{self.display_name}: noise = 0 needs pulses (some noise)")
        ch = design(model, info.dt, q_fault=q, noise=noise, pulses=pulses, mu=mu)
        return ch[0]["packed"], ch[1]["packed"]
