"""Levant's arbitrary-order robust exact differentiator, recursive form (19).

For order n and a signal y with |y^(n+1)| <= L,

    dz_0/dt = -lambda_n L^(1/(n+1)) |z_0 - y|^(n/(n+1)) sign(z_0 - y) + z_1 = v_0
    dz_i/dt = -lambda_(n-i) L^(1/(n+1-i)) |z_i - v_(i-1)|^((n-i)/(n+1-i)) sign(.) + z_(i+1)
    dz_n/dt = -lambda_0 L sign(z_n - v_(n-1)),

integrated with explicit Euler at the sample period, as in the paper. z_i estimates the
i-th derivative of y in finite time.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fdi_bench.numerics import sign, spow
from fdi_bench.validation import check_number

__all__ = ["LAMBDAS", "LevantDifferentiator", "levant_coefficients"]

# Levant's standard sequence lambda_0, lambda_1, ... (order 3 uses 1.1, 1.5, 3, 5).
LAMBDAS = (1.1, 1.5, 3.0, 5.0, 8.0, 12.0)
MAX_ORDER = len(LAMBDAS) - 1


def levant_coefficients(order: int, L: float, lambdas: tuple[float, ...] | None = None):
    """Packed gains ``coef[i] = lambda_(n-i) L^(1/(n+1-i))``, i = 0..n, for the kernels."""
    if not (isinstance(order, int | np.integer) and 1 <= order <= MAX_ORDER):
        raise ValueError(f"differentiator order must be an integer from 1 to {MAX_ORDER}")
    try:
        L = check_number(float(L) if isinstance(L, np.floating) else L, low=0.0, low_open=True)
    except ValueError:
        raise ValueError(f"differentiator L must be a finite number > 0, got {L!r}") from None
    lam = LAMBDAS if lambdas is None else tuple(float(v) for v in lambdas)
    if len(lam) < order + 1:
        raise ValueError(f"order {order} needs {order + 1} lambdas, got {len(lam)}")
    n = order
    return np.array([lam[n - i] * L ** (1.0 / (n + 1 - i)) for i in range(n + 1)])


class LevantDifferentiator:
    """Robust exact differentiator of any order from 1 to 5 on one or more channels.

    Parameters
    ----------
    order : int
        Number of derivatives estimated (the paper uses 3).
    L : float or sequence of float
        Lipschitz constant of the order-th derivative, one per channel (paper: 300).
    h : float
        Sample period of the explicit Euler integration, in seconds.
    lambdas : sequence of float, optional
        lambda_0, ..., lambda_n; Levant's standard sequence by default.

    Examples
    --------
    >>> d = LevantDifferentiator(order=2, L=[1.0], h=1e-3)
    >>> z = d.run(np.sin(np.arange(0, 5, 1e-3))[:, None])  # (samples, channels, order+1)
    """

    def __init__(self, order: int = 3, L=300.0, h: float = 1e-4, lambdas=None):
        L_arr = np.atleast_1d(np.asarray(L, dtype=np.float64))
        if L_arr.ndim != 1:
            raise ValueError("L must be a number or a flat sequence, one value per channel")
        if not (np.isfinite(h) and h > 0):
            raise ValueError(f"differentiator step h must be a finite number > 0, got {h!r}")
        self.order = int(order)
        self.L = L_arr
        self.h = float(h)
        self.coef = np.stack([levant_coefficients(self.order, Lc, lambdas) for Lc in L_arr])
        self.z = np.zeros((L_arr.size, self.order + 1))
        self._work = np.empty(self.order + 1)
        self._started = False

    @property
    def channels(self) -> int:
        return self.L.size

    def reset(self, y0=None) -> None:
        """Clear the state; with ``y0``, start z_0 at it (the derivatives at zero)."""
        self.z[:] = 0.0
        self._started = y0 is not None
        if y0 is not None:
            self.z[:, 0] = np.broadcast_to(np.asarray(y0, dtype=np.float64), (self.channels,))

    def step(self, y) -> np.ndarray:
        """Feed one sample (one value per channel); returns z, shape (channels, order+1)."""
        y = np.broadcast_to(np.asarray(y, dtype=np.float64), (self.channels,))
        if not self._started:
            self.reset(y)
        for c in range(self.channels):
            levant_update(self.z[c], y[c], self.coef[c], self.order, self.h, self._work)
        return self.z.copy()

    def run(self, y) -> np.ndarray:
        """Feed a whole record, shape (samples,) or (samples, channels).

        Returns z after each sample, shape (samples, channels, order+1); continues from the
        current state, so ``run`` in pieces equals one ``run`` and equals ``step`` in a loop.
        """
        y = np.asarray(y, dtype=np.float64)
        if y.ndim == 1:
            y = y[:, None]
        if y.shape[1] != self.channels:
            raise ValueError(f"expected {self.channels} channels, got {y.shape[1]}")
        out = np.empty((y.shape[0], self.channels, self.order + 1))
        if y.shape[0] == 0:
            return out
        if not self._started:
            self.reset(y[0])
        for c in range(self.channels):
            zc, last = levant_run(
                np.ascontiguousarray(y[:, c]), self.coef[c], self.order, self.h, self.z[c]
            )
            out[:, c, :] = zc
            self.z[c] = last
        return out


# ---------------------------------------------------------------------------------------
# Kernels. ``coef`` is one row of ``levant_coefficients``; ``z`` holds z_0 .. z_n.


@njit(cache=True)
def levant_rates(z, y, coef, n, out):
    """Right-hand sides of (19) for the current ``z`` and input ``y``, written to ``out``."""
    target = y
    for i in range(n):
        v = -coef[i] * spow(z[i] - target, n - i, n + 1 - i) + z[i + 1]
        out[i] = v
        target = v
    out[n] = -coef[n] * sign(z[n] - target)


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
    v3 = -coef[3] * sign(z[3] - v2)
    z[0] += h * v0
    z[1] += h * v1
    z[2] += h * v2
    z[3] += h * v3


@njit(cache=True, inline="always")
def levant_step(z, y, coef, n, h, work):
    """One step of order ``n``, through the unrolled path for order 3."""
    if n == 3:
        levant3_update(z, y, coef, h)
    else:
        levant_update(z, y, coef, n, h, work)


@njit(cache=True)
def levant_run(y, coef, n, h, z_init):
    """Run the differentiator over a sampled signal; row k of the result is z after y[k]."""
    m = y.shape[0]
    out = np.empty((m, n + 1))
    z = z_init.copy()
    work = np.empty(n + 1)
    for k in range(m):
        levant_step(z, y[k], coef, n, h, work)
        for i in range(n + 1):
            out[k, i] = z[i]
    return out, z
