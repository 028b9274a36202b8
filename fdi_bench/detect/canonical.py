"""Edwards-Spurgeon canonical form for sliding-mode unknown-input observers.

For (A, B, C) with rank(CB) = rank(B) and stable invariant zeros, find T (z = T x) with

    C T^-1 = [0  I_p],   T B = [0; B2],   A_bar11 Hurwitz,

(Edwards & Spurgeon 1994, the paper's ref. [39]). The output coordinates stay the measured
outputs, so B2 = C B. The remaining n - p coordinates are rows of the left null space of B
complementary to C; adding multiples of the outputs that do not see the input (L Y C with
Y C B = 0) moves the eigenvalues of A_bar11 that are not invariant zeros, which are
placed with python-control's ``place``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

__all__ = ["CanonicalForm", "CanonicalFormError", "canonical_form", "observer_gains"]


class CanonicalFormError(ValueError):
    """The system does not admit the canonical form; the message says which condition."""


@dataclass(frozen=True)
class CanonicalForm:
    """The result of :func:`canonical_form`. ``sys_bar`` is ``similarity_transform(sys, T)``."""

    T: np.ndarray
    sys_bar: object
    n_out: int
    invariant_zeros: np.ndarray
    A11_eigenvalues: np.ndarray

    def blocks(self):
        """A_bar11, A_bar12, A_bar21, A_bar22, B_bar2."""
        A, B = np.asarray(self.sys_bar.A), np.asarray(self.sys_bar.B)
        q = A.shape[0] - self.n_out
        return A[:q, :q], A[:q, q:], A[q:, :q], A[q:, q:], B[q:, :]


def _rank(M: np.ndarray, tol: float = 1e-9) -> int:
    if M.size == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > tol * max(1.0, s[0])))


def _observable_split(A: np.ndarray, H: np.ndarray):
    """Orthonormal Q = [Q_o Q_u] splitting the observable part of the pair (A, H)."""
    n = A.shape[0]
    O = np.vstack([H @ np.linalg.matrix_power(A, k) for k in range(n)]) if H.size else None
    if O is None:
        return np.zeros((n, 0)), np.eye(n)
    r = _rank(O)
    _, _, Vt = np.linalg.svd(O)
    return Vt[:r].T, Vt[r:].T


def canonical_form(sys, poles=None) -> CanonicalForm:
    """Compute T and the transformed system for a sliding-mode unknown-input observer.

    Parameters
    ----------
    sys : control.StateSpace
        The linear plant (A, B, C); C with full row rank p, B with full column rank m.
    poles : sequence of float, optional
        Where to put the eigenvalues of A_bar11 that are free (those that are not invariant
        zeros); default -1, -2, ... .

    Raises
    ------
    CanonicalFormError
        If rank(CB) != rank(B), or an invariant zero is not in the open left half-plane.
    """
    import control

    A = np.asarray(sys.A, dtype=float)
    B = np.asarray(sys.B, dtype=float)
    C = np.asarray(sys.C, dtype=float)
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    if _rank(C) != p:
        raise CanonicalFormError(f"C must have full row rank {p}, has rank {_rank(C)}")
    rB, rCB = _rank(B), _rank(C @ B)
    if rCB != rB:
        raise CanonicalFormError(
            f"rank(CB) = {rCB} but rank(B) = {rB}: the outputs do not see every input "
            "directly (relative degree one is needed for an unknown-input observer)"
        )
    if rB != m:
        raise CanonicalFormError(f"B must have full column rank {m}, has rank {rB}")
    q = n - p
    # Rows orthogonal to B, complementary to the row space of C.
    N = sla.null_space(B.T).T  # (n - m) x n, N B = 0
    P_nullC = np.eye(n) - np.linalg.pinv(C) @ C
    U, _, _ = np.linalg.svd(N @ P_nullC)
    M = U[:, :q].T @ N  # q x n
    T0 = np.vstack([M, C])
    A0 = T0 @ A @ np.linalg.inv(T0)
    A0_11, A0_21 = A0[:q, :q], A0[q:, :q]
    # Outputs that the input does not reach: Y (CB) = 0.
    Y = sla.null_space((C @ B).T).T  # (p - m) x p
    H = Y @ A0_21
    Qo, Qu = _observable_split(A0_11, H)
    zeros = np.linalg.eigvals(Qu.T @ A0_11 @ Qu) if Qu.shape[1] else np.zeros(0, dtype=complex)
    if np.any(zeros.real >= -1e-9):
        raise CanonicalFormError(
            "invariant zeros not in the open left half-plane: "
            + ", ".join(f"{z:.4g}" for z in zeros[zeros.real >= -1e-9])
        )
    r = Qo.shape[1]
    L = np.zeros((q, Y.shape[0]))
    if r:
        want = np.asarray(poles, dtype=float) if poles is not None else -np.arange(1.0, r + 1)
        if want.shape != (r,):
            raise CanonicalFormError(f"{r} free eigenvalue(s) of A_bar11 to place, got {want}")
        if np.any(want >= 0):
            raise CanonicalFormError(f"poles must be in the open left half-plane, got {want}")
        Ao = Qo.T @ A0_11 @ Qo
        Ho = H @ Qo
        K = control.place(Ao.T, Ho.T, want)  # eig(Ao - K^T Ho) = want
        L = -Qo @ K.T
    elif poles is not None and len(poles):
        raise CanonicalFormError("A_bar11 has no free eigenvalues to place for this system")
    S = np.eye(n)
    S[:q, q:] = L @ Y
    T = S @ T0
    sys_bar = control.similarity_transform(sys, T)
    eig11 = np.sort_complex(np.linalg.eigvals(np.asarray(sys_bar.A)[:q, :q]))
    if q and np.any(eig11.real >= 0):  # pragma: no cover - excluded above by construction
        raise CanonicalFormError("A_bar11 is not Hurwitz")
    return CanonicalForm(T, sys_bar, p, zeros, eig11)


def observer_gains(cf: CanonicalForm, A22s: np.ndarray):
    """G_l, G_n of (22)/(26) and P of the Lyapunov equation P A22s + A22s^T P = -I.

    Returns
    -------
    Gl : (n, p), Gn : (n, p), P : (p, p), B2_pinv : (m, p)
        ``B2_pinv`` = (B2^T B2)^-1 B2^T maps the equivalent injection to the input fault.
    """
    import control

    A11, A12, A21, A22, B2 = cf.blocks()
    A22s = np.atleast_2d(np.asarray(A22s, dtype=float))
    p = cf.n_out
    if A22s.shape != (p, p):
        raise ValueError(f"A22s must be {p}x{p}, got shape {A22s.shape}")
    if np.any(np.linalg.eigvals(A22s).real >= 0):
        raise ValueError("A22s must be Hurwitz")
    Tinv = np.linalg.inv(cf.T)
    Gl = Tinv @ np.vstack([A12, A22 - A22s])
    Gn = Tinv @ np.vstack([np.zeros((A11.shape[0], p)), np.eye(p)])
    P = np.asarray(control.lyap(A22s.T, np.eye(p)))  # A22s^T P + P A22s + I = 0
    B2_pinv = np.linalg.solve(B2.T @ B2, B2.T)
    return Gl, Gn, P, B2_pinv
