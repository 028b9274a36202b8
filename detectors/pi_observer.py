"""Baseline: a linear proportional-integral (unknown-input) observer of a plant's linear
channels."""

from __future__ import annotations

import warnings

import control
import numpy as np

from fdi_bench.detect.detector import StreamInfo
from fdi_bench.detect.linear_observer import (
    ChannelObserver,
    channel_models,
    pack_observer,
)
from fdi_bench.sim.plant import DEFAULT_PLANT, get_plant


def default_poles(n: int, omega: float) -> np.ndarray:
    """n distinct real poles -omega (1, 1.1, 1.2, ...) rad/s (``control.place`` needs them
    distinct, as there are fewer outputs than poles)."""
    return -omega * (1.0 + 0.1 * np.arange(n))


def design(model, h, *, poles, mu=0.0, plant=DEFAULT_PLANT):
    """PI observers of the plant's linear channels, sampled at ``h``; ``poles``: one
    sequence per channel.

    For a channel x' = A x + B (u + f), y = C x with the fault state appended (f' = 0,
    :func:`~fdi_bench.detect.linear_observer.channel_models`), the observer
    x_hat' = A x_hat + B u + L (y - C x_hat) has the error dynamics e' = (A - L C) e; L is
    placed with ``control.place`` so that eig(A - L C) = the given poles. The observer is
    an LTI system with inputs [u; y], sampled with a zero-order hold (``control.c2d``),
    so the discrete poles are exp(pole * h).

    Returns
    -------
    list of dict
        Per channel: ``sys`` (continuous augmented model), ``L``, ``poles`` (placed),
        ``observer`` (sampled observer) and ``packed`` (for the kernel).
    """
    channels = tuple(get_plant(plant).linear_channels(model))
    out = []
    for sys, placed_at in zip(channel_models(channels, mu), poles, strict=True):
        A, B, C = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C))
        with warnings.catch_warnings():
            # scipy's YT iteration warns when it stops short of its robustness goal; the
            # poles themselves are checked below.
            warnings.simplefilter("ignore", UserWarning)
            L = np.asarray(control.place(A.T, C.T, placed_at), dtype=float).T
        placed = np.sort_complex(np.linalg.eigvals(A - L @ C))
        if not np.allclose(
            placed, np.sort_complex(np.asarray(placed_at, dtype=complex)), rtol=1e-6
        ):
            raise ValueError(f"{sys.name}: poles {list(placed_at)} could not be placed accurately")
        obs = control.ss(A - L @ C, np.hstack([B, L]), np.eye(A.shape[0]), 0)
        obsd = control.c2d(obs, h, "zoh")
        Ad, Bd = np.asarray(obsd.A, dtype=float), np.asarray(obsd.B, dtype=float)
        packed = pack_observer(Ad, Bd[:, :1], Bd[:, 1:])
        out.append(dict(sys=sys, L=L, poles=np.asarray(placed_at), observer=obsd, packed=packed))
    return out


class PIObserver(ChannelObserver):
    """Proportional-integral observer: the integral states estimate the unknown inputs.

    Runs on any plant with a linear design model
    (:meth:`~fdi_bench.sim.plant.Plant.linear_channels`): each channel, augmented with an
    integral state f that adds to its input and optionally the actuator lag, gets a
    Luenberger observer whose error poles are placed by ``control.place``
    (Wojciechowski's PI observer; Busawon & Kabore, *Int. J. Control* 74 (2001)). The
    integral states converge to constant unknown inputs. On the helicopter the channels
    are the linearized elevation (8) and pitch-travel (12) subsystems, inputs u_s, u_d
    (5), lag (20): f_s, f_d are isolated by (29), R_f = f_s + f_d, R_b = f_s - f_d (twice
    the volts lost per motor, Table 3), dV = R / 2. Measured outputs only.

    Parameters
    ----------
    omega : float
        Bandwidth in rad/s of the default poles ``-omega (1, 1.1, 1.2, ...)``.
    poles_1, poles_2 : sequence of float, optional
        Error poles (rad/s, real, negative, distinct) of the first and second linear
        channel, one per state of the augmented channel (the helicopter's elevation: 3
        states, 4 with the lag; its pitch-travel: 5, or 6); default from ``omega``. A plant
        with one channel takes no ``poles_2``; further channels take the default.
    mu : float
        Motor lag (20) to model, seconds; 0 (default) leaves it out, as the paper does.
    K_f : float, optional
        The helicopter's force-voltage constant to design with (a ``model`` override).
    model : dict, optional
        Design-model overrides (names of the plant's parameters).
    """

    name = "pi-observer"
    model_overrides = ("K_f",)

    def __init__(self, *, omega=5.0, poles_1=None, poles_2=None, mu=0.0, K_f=None, model=None):
        self.omega = omega
        self.poles_1 = poles_1
        self.poles_2 = poles_2
        self.mu = mu
        self.K_f = K_f
        self.model = model

    def _poles(self, name: str, n: int, omega: float) -> np.ndarray:
        if getattr(self, name) is None:
            return default_poles(n, omega)
        poles = self._check_numbers(name, n, low=None)
        if np.any(poles >= 0) or len(set(poles.tolist())) != n:
            raise ValueError(
                f"{self.display_name}: {name} must be {n} distinct negative numbers, "
                f"got {getattr(self, name)!r}"
            )
        return poles

    def _observers(self, channels, model, info: StreamInfo):
        omega = self._check_number("omega", strict=True)
        mu = self._check_number("mu")
        lag = 1 if mu > 0 else 0
        given = ("poles_1", "poles_2")
        extra = [n for n in given[len(channels) :] if getattr(self, n) is not None]
        if extra:
            raise ValueError(
                f"{self.display_name}: {', '.join(extra)} given, but plant {info.plant!r} "
                f"has {len(channels)} linear channel(s)"
            )
        poles = []
        for c, ch in enumerate(channels):
            n = ch.system.nstates + 1 + lag  # the channel's states[, w], f
            if c < len(given):
                poles.append(self._poles(given[c], n, omega))
            else:
                poles.append(default_poles(n, omega))
        try:
            ch = design(model, info.dt, poles=poles, mu=mu, plant=info.plant)
        except ValueError as exc:  # scipy's placement, or ours failing its check
            raise ValueError(f"{self.display_name}: {exc}") from None
        return tuple(c["packed"] for c in ch)
