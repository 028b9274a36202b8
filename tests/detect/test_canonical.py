import math

import control
import numpy as np
import pytest

from fdi_bench.detect.canonical import CanonicalFormError, canonical_form, observer_gains
from fdi_bench.plants.helicopter.model import (
    PlantParams,
    elevation_subsystem,
    pitch_travel_subsystem,
)

P = PlantParams()
C1 = [[1.0, 1.0]]
C2 = [[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0]]


def test_papers_T1_gives_the_printed_canonical_form():
    eps_bar = 0.2
    sys = elevation_subsystem(P, eps_bar=eps_bar, C=C1)
    bar = control.similarity_transform(sys, np.array([[2.0, 0.0], [1.0, 1.0]]))
    a = P.tau_g * math.sin(eps_bar) / P.J_eps
    assert np.allclose(bar.A, [[-1.0, 2.0], [-0.5 * (a + 1.0), 1.0]])
    assert np.allclose(bar.B, [[0.0], [P.K_f * P.L_a / P.J_eps]])
    assert np.allclose(bar.C, [[0.0, 1.0]])


def _assert_structure(sys, cf):
    A, B, C = (np.asarray(m) for m in (sys.A, sys.B, sys.C))
    n, p = A.shape[0], C.shape[0]
    Tinv = np.linalg.inv(cf.T)
    assert np.allclose(C @ Tinv, np.hstack([np.zeros((p, n - p)), np.eye(p)]))
    TB = cf.T @ B
    assert np.allclose(TB[: n - p], 0.0)
    assert np.allclose(TB[n - p :], C @ B)
    assert np.allclose(cf.sys_bar.A, cf.T @ A @ Tinv)


def test_elevation_form_has_the_invariant_zero_minus_one():
    sys = elevation_subsystem(P, C=C1)
    cf = canonical_form(sys)
    _assert_structure(sys, cf)
    # y = eps + eps_dot: transfer (s + 1) b / s^2, invariant zero at -1, nothing free.
    assert cf.invariant_zeros == pytest.approx([-1.0])
    assert cf.blocks()[0] == pytest.approx(np.array([[-1.0]]))


@pytest.mark.parametrize("poles", [None, (-3.0, -5.0)])
def test_pitch_travel_form_places_the_free_eigenvalues(poles):
    sys = pitch_travel_subsystem(P, C=C2)
    cf = canonical_form(sys, poles=poles)
    _assert_structure(sys, cf)
    assert cf.invariant_zeros.size == 0
    want = sorted(poles or (-1.0, -2.0))
    assert sorted(np.linalg.eigvals(cf.blocks()[0]).real) == pytest.approx(want)


def test_a_random_square_system_with_stable_zeros_works():
    rng = np.random.default_rng(3)
    n, m = 5, 2
    # Build it in canonical coordinates with a chosen stable A11, then scramble.
    A11 = np.diag([-1.0, -2.5, -4.0])
    Abar = rng.normal(size=(n, n))
    Abar[:3, :3] = A11
    Bbar = np.vstack([np.zeros((3, m)), rng.normal(size=(2, m))])
    Cbar = np.hstack([np.zeros((2, 3)), np.eye(2)])
    S = rng.normal(size=(n, n))
    Si = np.linalg.inv(S)
    sys = control.ss(Si @ Abar @ S, Si @ Bbar, Cbar @ S, 0)
    cf = canonical_form(sys)
    _assert_structure(sys, cf)
    assert sorted(cf.invariant_zeros.real) == pytest.approx([-4.0, -2.5, -1.0])


def test_rank_condition_failure_is_named():
    sys = elevation_subsystem(P)  # C = [1 0]: CB = 0, relative degree two
    with pytest.raises(CanonicalFormError, match=r"rank\(CB\) = 0 but rank\(B\) = 1"):
        canonical_form(sys)


def test_unstable_invariant_zero_is_named():
    sys = elevation_subsystem(P, C=[[1.0, -1.0]])  # y = eps - eps_dot: zero at +1
    with pytest.raises(CanonicalFormError, match="invariant zeros .* 1"):
        canonical_form(sys)


def test_lyapunov_P_matches_the_papers_values():
    cf1 = canonical_form(elevation_subsystem(P, C=C1))
    _, _, P1, _ = observer_gains(cf1, np.array([[-10.0]]))
    assert P1 == pytest.approx(np.array([[0.05]]))
    cf2 = canonical_form(pitch_travel_subsystem(P, C=C2))
    _, Gn, P2, Bp = observer_gains(cf2, np.diag([-10.0, -12.0]))
    assert P2 == pytest.approx(np.diag([0.05, 1 / 24]))
    assert np.allclose(cf2.T @ Gn, np.vstack([np.zeros((2, 2)), np.eye(2)]))
    assert Bp == pytest.approx(np.array([[P.J_rho / (P.K_f * P.L_h), 0.0]]))
