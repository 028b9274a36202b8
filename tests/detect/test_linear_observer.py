import numpy as np
import pytest

from fdi_bench.detect.linear_observer import channel_models
from fdi_bench.plants.helicopter.model import PlantParams, equilibrium_input
from fdi_bench.sim.plant import Plant, get_plant

P = PlantParams()
LINEAR = get_plant("helicopter").linear_channels(P)
B1 = P.K_f * P.L_a / P.J_eps  # (8)
B2 = P.K_f * P.L_h / P.J_rho  # (12)
C_TH = P.tau_g / P.J_theta  # (12): theta'' = tau_g cos(eps_bar) rho / J_theta


def _response(sys, s, column=None):
    A, B, C = (np.asarray(m, dtype=complex) for m in (sys.A, sys.B, sys.C))
    b = B[:, 0] if column is None else A[:, column]
    return C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, b)


@pytest.mark.parametrize("mu", [0.0, 0.2])
def test_channels_are_8_and_12_through_the_lag_20(mu):
    elev, pitch = channel_models(LINEAR, mu)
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
    for sys in channel_models(LINEAR, mu):
        A, B = np.asarray(sys.A), np.asarray(sys.B)
        assert A[:, -1] == pytest.approx(B[:, 0])  # u + f
        assert np.all(A[-1] == 0.0) and B[-1, 0] == 0.0  # f' = 0


def test_the_helicopters_channels_form_u_s_and_u_d_and_isolate_by_29():
    elev, pitch = LINEAR
    v = np.array([-6.0, -8.5])  # V_f, V_b
    u_s = np.dot(elev.mixing, v) - elev.offset
    u_d = np.dot(pitch.mixing, v) - pitch.offset
    assert u_s == pytest.approx(v.sum() - equilibrium_input(P))  # (5)
    assert u_d == pytest.approx(v[0] - v[1])
    assert elev.outputs == (0,) and pitch.outputs == (1, 2)  # eps; rho, theta
    f = np.array([2.0, -1.0])  # f_s, f_d
    S = np.column_stack([elev.scores, pitch.scores])
    E = np.column_stack([elev.estimates, pitch.estimates])
    assert S @ f == pytest.approx([f[0] + f[1], f[0] - f[1]])  # (29)
    assert E @ f == pytest.approx((S @ f) / 2)  # dV = R / 2 (Table 3)


def test_a_plant_without_a_linear_model_says_so():
    with pytest.raises(NotImplementedError, match="no linear design model"):
        Plant().linear_channels(P)
