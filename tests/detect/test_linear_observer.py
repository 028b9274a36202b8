import numpy as np
import pytest

from fdi_bench.detect.linear_observer import channel_models
from fdi_bench.plants.helicopter.model import PlantParams

P = PlantParams()
B1 = P.K_f * P.L_a / P.J_eps  # (8)
B2 = P.K_f * P.L_h / P.J_rho  # (12)
C_TH = P.tau_g / P.J_theta  # (12): theta'' = tau_g cos(eps_bar) rho / J_theta


def _response(sys, s, column=None):
    A, B, C = (np.asarray(m, dtype=complex) for m in (sys.A, sys.B, sys.C))
    b = B[:, 0] if column is None else A[:, column]
    return C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, b)


@pytest.mark.parametrize("mu", [0.0, 0.2])
def test_channels_are_8_and_12_through_the_lag_20(mu):
    elev, pitch = channel_models(P, mu)
    lag = 1 if mu else 0
    assert elev.nstates == 3 + lag and pitch.nstates == 5 + lag
    assert elev.state_labels[-1] == pitch.state_labels[-1] == "f"
    for s in (0.7j, 2.0 + 1.0j, 15.0j):
        motor = 1.0 / (mu * s + 1.0)  # (20)
        assert _response(elev, s)[0] == pytest.approx(B1 * motor / s**2)
        rho, theta = _response(pitch, s)
        assert rho == pytest.approx(B2 * motor / s**2)
        assert theta == pytest.approx(C_TH * rho / s**2)


@pytest.mark.parametrize("mu", [0.0, 0.2])
def test_fault_state_enters_exactly_as_the_commanded_input(mu):
    for sys in channel_models(P, mu):
        A, B = np.asarray(sys.A), np.asarray(sys.B)
        assert A[:, -1] == pytest.approx(B[:, 0])  # u + f
        assert np.all(A[-1] == 0.0) and B[-1, 0] == 0.0  # f' = 0
