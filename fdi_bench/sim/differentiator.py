"""Levant's arbitrary-order robust exact differentiator (19), and its discretizations.

For order n and a signal y with |y^(n+1)| <= L, the recursive form (19) is

    dz_0/dt = -lambda_n L^(1/(n+1)) |z_0 - y|^(n/(n+1)) sign(z_0 - y) + z_1 = v_0
    dz_i/dt = -lambda_(n-i) L^(1/(n+1-i)) |z_i - v_(i-1)|^((n-i)/(n+1-i)) sign(.) + z_(i+1)
    dz_n/dt = -lambda_0 L sign(z_n - v_(n-1)),

and z_i estimates the i-th derivative of y in finite time. Sampled at the period h, it
is advanced by one of three discretizations (``discretization``):

- ``euler``: explicit Euler, z += h v, as in the paper;
- ``livne-levant``: explicit Euler with the Taylor terms of Livne & Levant ("Proper
  discretization of homogeneous differentiators", Automatica 50, 2014),
  z_i += h v_i + sum_(s=2..n-i) h^s / s! z_(i+s), which keeps the continuous
  differentiator's accuracy |z_i - y^(i)| = O(h^(n+1-i));
- ``implicit``: implicit Euler of the equivalent non-recursive form
  dz_i/dt = -k_i |z_0 - y|^((n-i)/(n+1)) sign(z_0 - y) + z_(i+1), solved exactly per
  sample (a scalar root by Newton in the kernel), as in Carvajal-Rubio, Loukianov,
  Sanchez-Torres & Defoort (IEEE Access 7, 2019) and Mojallizadeh, Brogliato & Acary
  (Int. J. Robust Nonlinear Control 31, 2021). It has no discretization chattering:
  on a constant signal its outputs come to rest exactly. Seeber (Int. J. Robust
  Nonlinear Control, 2024) shows that this form can carry a bias error for signals with
  large higher derivatives and proposes a "proper" implicit form (outputs as linear
  combinations of the states), not implemented here.

The explicit forms estimate, after the sample at t_k, the derivatives at t_(k+1) (one
period ahead); the implicit form estimates them at t_k.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fdi_bench.numerics import sign, spow, spow3
from fdi_bench.validation import check_number

__all__ = [
    "DISCRETIZATIONS",
    "LAMBDAS",
    "LevantDifferentiator",
    "differentiator_coefficients",
    "levant_coefficients",
    "nonrecursive_coefficients",
    "scheme_code",
]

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


DISCRETIZATIONS = ("euler", "livne-levant", "implicit")


def scheme_code(discretization: str) -> int:
    """The kernels' code of a discretization name (0 euler, 1 livne-levant, 2 implicit)."""
    try:
        return DISCRETIZATIONS.index(discretization)
    except ValueError:
        raise ValueError(
            f"discretization must be one of {', '.join(DISCRETIZATIONS)}, got {discretization!r}"
        ) from None


def nonrecursive_coefficients(order, L, lambdas=None):
    """Gains k_i = lambdã_(n-i) L^((i+1)/(n+1)) of the non-recursive form, i = 0..n.

    With sigma = z_0 - y the form is dz_i/dt = -k_i |sigma|^((n-i)/(n+1)) sign(sigma)
    + z_(i+1), dz_n/dt = -k_n sign(sigma); the recursive form's lambdas give the same
    corrections on its sliding trajectories when lambdã_n = lambda_n and
    lambdã_(j) = lambda_j lambdã_(j+1)^(j/(j+1)) (Levant 2003).
    """
    levant_coefficients(order, L, lambdas)  # the same checks
    lam = LAMBDAS if lambdas is None else tuple(float(v) for v in lambdas)
    n, L = int(order), float(L)
    tilde = [0.0] * (n + 1)
    tilde[n] = lam[n]
    for j in range(n - 1, -1, -1):
        tilde[j] = lam[j] * tilde[j + 1] ** (j / (j + 1))
    return np.array([tilde[n - i] * L ** ((i + 1) / (n + 1)) for i in range(n + 1)])


def differentiator_coefficients(order, L, discretization="euler", lambdas=None):
    """The gains the kernels of ``discretization`` take: (19)'s recursive ones for the
    explicit forms, the non-recursive ones for ``implicit``."""
    if scheme_code(discretization) == 2:
        return nonrecursive_coefficients(order, L, lambdas)
    return levant_coefficients(order, L, lambdas)


class LevantDifferentiator:
    """Robust exact differentiator of any order from 1 to 5 on one or more channels.

    Parameters
    ----------
    order : int
        Number of derivatives estimated (the paper uses 3).
    L : float or sequence of float
        Lipschitz constant of the order-th derivative, one per channel (paper: 300).
    h : float
        Sample period, in seconds.
    lambdas : sequence of float, optional
        lambda_0, ..., lambda_n; Levant's standard sequence by default.
    discretization : {"euler", "livne-levant", "implicit"}
        How (19) is advanced per sample (see the module docstring).

    Examples
    --------
    >>> d = LevantDifferentiator(order=2, L=[1.0], h=1e-3)
    >>> z = d.run(np.sin(np.arange(0, 5, 1e-3))[:, None])  # (samples, channels, order+1)
    """

    def __init__(
        self, order: int = 3, L=300.0, h: float = 1e-4, lambdas=None, discretization="euler"
    ):
        L_arr = np.atleast_1d(np.asarray(L, dtype=np.float64))
        if L_arr.ndim != 1:
            raise ValueError("L must be a number or a flat sequence, one value per channel")
        if not (np.isfinite(h) and h > 0):
            raise ValueError(f"differentiator step h must be a finite number > 0, got {h!r}")
        self.order = int(order)
        self.L = L_arr
        self.h = float(h)
        self.discretization = discretization
        self.scheme = scheme_code(discretization)
        self.coef = np.stack(
            [differentiator_coefficients(self.order, Lc, discretization, lambdas) for Lc in L_arr]
        )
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
            diff_step(self.z[c], y[c], self.coef[c], self.order, self.h, self._work, self.scheme)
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
                np.ascontiguousarray(y[:, c]),
                self.coef[c],
                self.order,
                self.h,
                self.z[c],
                self.scheme,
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
def levant3_euler(z0, z1, z2, z3, y, c0, c1, c2, c3, h):
    """One Euler step of (19) for order 3 on plain floats: the new (z_0, .., z_3).

    The hot loops keep z in locals or index it directly: inside a loop, numba compiles a
    call that passes arrays to code several times slower than one on floats."""
    v0 = -c0 * spow(z0 - y, 3, 4) + z1
    v1 = -c1 * spow3(z1 - v0, 2) + z2
    v2 = -c2 * spow(z2 - v1, 1, 2) + z3
    v3 = -c3 * sign(z3 - v2)
    return z0 + h * v0, z1 + h * v1, z2 + h * v2, z3 + h * v3


@njit(cache=True, inline="always")
def levant3_update(z, y, coef, h):
    """``levant_update`` for order 3, unrolled (same result)."""
    z[0], z[1], z[2], z[3] = levant3_euler(
        z[0], z[1], z[2], z[3], y, coef[0], coef[1], coef[2], coef[3], h
    )


@njit(cache=True, inline="always")
def levant_step(z, y, coef, n, h, work):
    """One step of order ``n``, through the unrolled path for order 3."""
    if n == 3:
        levant3_update(z, y, coef, h)
    else:
        levant_update(z, y, coef, n, h, work)


@njit(cache=True)
def livne_levant_update(z, y, coef, n, h, work):
    """One step of Livne & Levant's (2014) discretization: Euler on (19) plus the Taylor
    terms z_i += h v_i + sum_(s=2..n-i) h^s / s! z_(i+s), the z's of the previous step."""
    levant_rates(z, y, coef, n, work)
    for i in range(n + 1):  # ascending: z_(i+s), s >= 2, are still the previous step's
        acc = h * work[i]
        hs = h
        fact = 1.0
        for s in range(2, n - i + 1):
            hs *= h
            fact *= s
            acc += hs / fact * z[i + s]
        z[i] += acc


@njit(cache=True)
def implicit_update(z, y, k, n, h):
    """One implicit-Euler step of the non-recursive form with gains ``k``
    (:func:`nonrecursive_coefficients`), at the time of the sample ``y``.

    z' = z + h F(z', y): with w = sum_i h^i z_i - y, the new error sigma' = z'_0 - y solves
    sigma' + sum_(i<n) h^(i+1) k_i |sigma'|^((n-i)/(n+1)) sign(sigma') + h^(n+1) k_n S = w,
    S in sign(sigma'). If |w| <= h^(n+1) k_n, sigma' = 0 and S = w / (h^(n+1) k_n);
    otherwise |sigma'| = s^(n+1) with s > 0 the root of a polynomial with positive
    coefficients (Newton from above converges monotonically). Then z' follows from z'_n
    down to z'_0.
    """
    w = z[0] - y  # first: exactly 0 at rest, so that rest is kept exactly
    hp = 1.0
    for i in range(1, n + 1):
        hp *= h
        w += hp * z[i]
    hp *= h
    top = hp * k[n]  # h^(n+1) k_n
    if abs(w) <= top:
        sig_s = 0.0
        S = w / top
    else:
        c = abs(w) - top
        s = c ** (1.0 / (n + 1))
        for _ in range(60):
            # p(s) = s^(n+1) + sum_i a_i s^(n-i) - c, a_i = h^(i+1) k_i, by Horner
            p = 1.0
            dp = 0.0
            hp = h
            for i in range(n):
                dp = dp * s + p
                p = p * s + hp * k[i]
                hp *= h
            dp = dp * s + p
            p = p * s - c
            step = p / dp
            s -= step
            if abs(step) <= 1e-15 * s:
                break
        sig_s = s
        S = 1.0 if w > 0.0 else -1.0
    # phi_i(sigma') = |sigma'|^((n-i)/(n+1)) sign(sigma') = S s^(n-i) when sigma' != 0
    z[n] -= h * k[n] * S
    phi = S  # S s^0, then times s per order downwards
    for i in range(n - 1, -1, -1):
        phi *= sig_s
        z[i] += h * (z[i + 1] - k[i] * phi)
    if sig_s == 0.0:  # on the sliding set z'_0 = y: rounding must not move it off
        z[0] = y


@njit(cache=True, inline="always")
def diff_step(z, y, coef, n, h, work, scheme):
    """One step of discretization ``scheme`` (0 euler (19), 1 livne-levant, 2 implicit);
    ``coef`` from :func:`differentiator_coefficients`."""
    if scheme == 0:
        levant_step(z, y, coef, n, h, work)
    elif scheme == 1:
        livne_levant_update(z, y, coef, n, h, work)
    else:
        implicit_update(z, y, coef, n, h)


@njit(cache=True)
def levant_run(y, coef, n, h, z_init, scheme=0):
    """Run the differentiator over a sampled signal; row k of the result is z after y[k]."""
    m = y.shape[0]
    out = np.empty((m, n + 1))
    z = z_init.copy()
    work = np.empty(n + 1)
    for k in range(m):
        diff_step(z, y[k], coef, n, h, work, scheme)
        for i in range(n + 1):
            out[k, i] = z[i]
    return out, z
