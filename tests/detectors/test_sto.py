import math

import numpy as np
import pytest
from fdi_bench.detectors.sto import default_gains, gains_converge, sto_step

import fdi_bench
from fdi_bench.plants.helicopter.model import PlantParams


@pytest.mark.parametrize("f_plus", [0.5, 2.0, 12.0, 100.0])
def test_default_gains_meet_davila_fridman_levant_and_levants_choice_does_not(f_plus):
    alpha, lam = default_gains(f_plus)
    assert gains_converge(alpha, lam, f_plus)
    # lambda > sqrt(2 / (alpha - f+)) (alpha + f+) (1 + p) / (1 - p) holds for p = 0.05
    p = 0.05
    assert lam > math.sqrt(2 / (alpha - f_plus)) * (alpha + f_plus) * (1 + p) / (1 - p)
    assert not gains_converge(1.1 * f_plus, 1.5 * math.sqrt(f_plus), f_plus)
    assert not gains_converge(f_plus, 100 * math.sqrt(f_plus), f_plus)  # alpha = f+


def _simulate(u_fault, mu=0.0, seconds=10.0, h=1e-4):
    """Elevation (1a) and pitch (1b) of the model with a constant voltage loss on the
    front motor (through the lag (20) when mu > 0), fed to ``sto_step``."""
    p = PlantParams()
    model = p.as_array()
    alpha, lam = default_gains(2.0)
    alpha2, lam2 = default_gains(12.0)
    scalars = np.array([h, alpha, alpha2, lam, lam2, 0.05, mu])
    st, out = np.zeros(11), np.zeros(4)
    x = np.array([0.02, 0.0, -0.03, 0.0])  # eps, eps_dot, rho, rho_dot
    F = np.zeros(2)  # thrust-equivalent voltages reaching the motors
    V_eq = -p.tau_g / (2 * p.K_f * p.L_a)
    hist = []
    for _ in range(int(seconds / h)):
        v_s, v_d = -3 * x[0] - 2 * x[1], -2 * x[2] - x[3]  # a stabilizing PD law
        V = np.array([V_eq + v_s + v_d, V_eq + v_s - v_d])
        applied = V + np.array([u_fault, 0.0])
        F = F + h / mu * (applied - F) if mu > 0 else applied
        sto_step(st, x[0], x[2], V[0], V[1], model, scalars, out)
        hist.append(out.copy())
        eps_dd = (p.L_a * math.cos(x[2]) * p.K_f * F.sum() + p.tau_g * math.cos(x[0])) / p.J_eps
        rho_dd = p.L_h * p.K_f * (F[0] - F[1]) / p.J_rho
        x = x + h * np.array([x[1], eps_dd, x[3], rho_dd])
    return np.array(hist)


@pytest.mark.parametrize("mu", [0.0, 0.2])
def test_equivalent_value_recovers_a_constant_motor_fault(mu):
    out = _simulate(1.5, mu=mu)
    R = out[-20_000:, :2].mean(axis=0)  # last 2 s
    assert R == pytest.approx([2 * 1.5, 0.0], abs=0.02)  # R_f = 2 dV_f (Table 3), R_b = 0


def test_gains_and_filter_are_validated(paper_trace):
    for spec, key in [
        ("sto[f_plus=[1]]", "f_plus"),
        ("sto[alpha=[1, -1]]", "alpha"),
        ("sto[lam='ab']", "lam"),
        ("sto[mu_f=0]", "mu_f"),
    ]:
        with pytest.raises(ValueError, match=key):
            fdi_bench.get_detector(spec).run(paper_trace)
