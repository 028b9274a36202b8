"""Baseline: a Kalman filter with actuator-fault states on a plant's linear channels."""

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
from fdi_bench.sim.plant import DEFAULT_PLANT, get_plant

ENCODER_PULSES = (4096, 4096, 8192)  # the helicopter's encoders, pulses/rev (Section 7)


def _plant_pulses(plant: str):
    return tuple(get_plant(plant).pulses) or None


def design(model, h, *, q_fault=1e-5, noise=3e-4, pulses="plant", mu=0.0, plant=DEFAULT_PLANT):
    """Steady-state Kalman predictors of the plant's linear channels at the sample period
    ``h``.

    ``pulses`` is one encoder resolution per measured output, ``"plant"`` the plant's
    (:attr:`~fdi_bench.sim.plant.Plant.pulses`, none if it has none), or None.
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
    system = get_plant(plant)
    if isinstance(pulses, str):
        pulses = _plant_pulses(plant)
    channels = tuple(system.linear_channels(model))
    var = sensor_variance(noise, pulses, len(system.spec.outputs))
    out = []
    for sys, ch in zip(channel_models(channels, mu), channels, strict=True):
        rows = list(ch.outputs)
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
    """Kalman filter on a plant's linear channels, each with an actuator-fault state.

    Runs on any plant with a linear design model
    (:meth:`~fdi_bench.sim.plant.Plant.linear_channels`). On the helicopter these are the
    elevation (8) and pitch-travel (12) subsystems, linearized about the operating point
    (6): each gets a random-walk fault state f that adds to its input (u_s, u_d (5)), and
    optionally the motor lag (20). The steady-state filter is designed with
    ``control.dlqe`` on the zero-order-hold model at the sample period; its fault estimates
    are f_s and f_d, isolated by (29): R_f = f_s + f_d, R_b = f_s - f_d, twice the volts
    lost per motor (Table 3), and dV = R / 2 (another plant's channels give their own
    weights). Measured outputs only (rates are estimated).
    Augmenting the state with the unknown constant inputs is the classical bias estimator
    (Friedland, "Treatment of bias in recursive filtering", IEEE TAC 14(4), 1969).

    Parameters
    ----------
    q_fault : float
        Intensity of each fault state's random walk, V^2/s: larger is faster and noisier.
    noise : float
        Half-width a of the uniform angle noise the filter assumes, rad (variance a^2 / 3;
        the paper's simulation: 3e-4).
    pulses : sequence of int, ``"plant"`` or None
        Encoder pulses per revolution assumed on each measured output (quantization
        variance q^2 / 12, q = 2 pi / pulses); default ``"plant"``: the plant's encoders
        (the helicopter's 4096, 4096, 8192 on eps, rho, theta); None: none.
    mu : float
        Motor lag (20) to model, seconds; 0 (default) leaves it out, as the paper does.
    K_f : float, optional
        The helicopter's force-voltage constant to design with (a ``model`` override).
    model : dict, optional
        Design-model overrides (names of the plant's parameters).
    """

    name = "kalman"
    model_overrides = ("K_f",)

    def __init__(self, *, q_fault=1e-5, noise=3e-4, pulses="plant", mu=0.0, K_f=None, model=None):
        self.q_fault = q_fault
        self.noise = noise
        self.pulses = pulses
        self.mu = mu
        self.K_f = K_f
        self.model = model

    def _observers(self, channels, model, info: StreamInfo):
        q = self._check_number("q_fault", strict=True)
        noise = self._check_number("noise")
        mu = self._check_number("mu")
        n = len(info.spec.outputs)
        if self.pulses == "plant":
            pulses = _plant_pulses(info.plant)
            if pulses is not None and len(pulses) != n:
                raise ValueError(f"{self.display_name}: plant encoders {pulses} for {n} outputs")
        elif self.pulses is None:
            pulses = None
        else:
            pulses = self._check_numbers("pulses", n, low=1.0)
        if noise == 0.0 and pulses is None:
            raise ValueError(f"{self.display_name}: noise = 0 needs pulses (some noise)")
        ch = design(model, info.dt, q_fault=q, noise=noise, pulses=pulses, mu=mu, plant=info.plant)
        return tuple(c["packed"] for c in ch)
