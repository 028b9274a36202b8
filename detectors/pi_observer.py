"""Baseline: a linear proportional-integral (unknown-input) observer of both channels."""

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
from fdi_bench.plants.helicopter.model import PlantParams


def default_poles(n: int, omega: float) -> np.ndarray:
    """n distinct real poles -omega (1, 1.1, 1.2, ...) rad/s (``control.place`` needs them
    distinct, as there are fewer outputs than poles)."""
    return -omega * (1.0 + 0.1 * np.arange(n))


def design(model, h, *, poles_1, poles_2, mu=0.0):
    """PI observers of both channels, sampled at ``h``.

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
    out = []
    for sys, poles in zip(channel_models(model, mu), (poles_1, poles_2), strict=True):
        A, B, C = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C))
        with warnings.catch_warnings():
            # scipy's YT iteration warns when it stops short of its robustness goal; the
            # poles themselves are checked below.
            warnings.simplefilter("ignore", UserWarning)
            L = np.asarray(control.place(A.T, C.T, poles), dtype=float).T
        placed = np.sort_complex(np.linalg.eigvals(A - L @ C))
        if not np.allclose(placed, np.sort_complex(np.asarray(poles, dtype=complex)), rtol=1e-6):
            raise ValueError(f"{sys.name}: poles {list(poles)} could not be placed accurately")
        obs = control.ss(A - L @ C, np.hstack([B, L]), np.eye(A.shape[0]), 0)
        obsd = control.c2d(obs, h, "zoh")
        Ad, Bd = np.asarray(obsd.A, dtype=float), np.asarray(obsd.B, dtype=float)
        packed = pack_observer(Ad, Bd[:, :1], Bd[:, 1:])
        out.append(dict(sys=sys, L=L, poles=np.asarray(poles), observer=obsd, packed=packed))
    return out


class PIObserver(ChannelObserver):
    """Proportional-integral observer: the integral states estimate the unknown inputs.

    On the linearized elevation (8) and pitch-travel (12) subsystems, each augmented with
    an integral state f that adds to its input (u_s, u_d (5)) and optionally the motor lag
    (20), a Luenberger observer whose error poles are placed by ``control.place``
    (Wojciechowski's PI observer; Busawon & Kabore, *Int. J. Control* 74 (2001)). The
    integral states converge to constant unknown inputs: f_s, f_d, isolated by (29),
    R_f = f_s + f_d, R_b = f_s - f_d (twice the volts lost per motor, Table 3), dV = R / 2.
    Measured angles only.

    Parameters
    ----------
    omega : float
        Bandwidth in rad/s of the default poles ``-omega (1, 1.1, 1.2, ...)``.
    poles_1, poles_2 : sequence of float, optional
        Error poles (rad/s, real, negative, distinct) of the elevation channel (3 states, 4
        with the lag) and of the pitch-travel channel (5, or 6); default from ``omega``.
    mu : float
        Motor lag (20) to model, seconds; 0 (default) leaves it out, as the paper does.
    K_f, model
        Design-model overrides, as for ``diff-residual``.
    """

    name = "pi-observer"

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

    def _observers(self, model: PlantParams, info: StreamInfo):
        omega = self._check_number("omega", strict=True)
        mu = self._check_number("mu")
        lag = 1 if mu > 0 else 0
        p1 = self._poles("poles_1", 3 + lag, omega)
        p2 = self._poles("poles_2", 5 + lag, omega)
        try:
            ch = design(model, info.dt, poles_1=p1, poles_2=p2, mu=mu)
        except ValueError as exc:  # scipy's placement, or ours failing its check
            raise ValueError(f"{self.display_name}: {exc}") from None
        return ch[0]["packed"], ch[1]["packed"]
