import pytest

from fdi_bench.plants.helicopter.controllers import control_law, mix
from fdi_bench.plants.helicopter.gains import GAIN_SETS, get_gains
from fdi_bench.plants.helicopter.model import PlantParams, equilibrium_voltage


def test_gain_sets_are_the_papers():
    s, e = GAIN_SETS["simulation"], GAIN_SETS["experimental"]
    assert (s.k11, s.k12, s.k13, s.k14) == (1.2, 2.2, 0.1, 0.0)
    assert (s.k21, s.k22, s.k23, s.k24, s.k25, s.k26) == (3, 5, 8, 0.3, 0, 0)
    assert (e.k11, e.k12, e.k13, e.k14) == (4, 14, 0.2, 0)
    assert (e.k21, e.k22, e.k23, e.k24, e.k25, e.k26) == (10, 14, 28, 0.2, 0, 0)
    assert s.c == e.c == 0.5


def test_at_the_origin_the_control_is_the_equilibrium_feedforward():
    p = PlantParams()
    u_s, u_d, dv1, dv2 = control_law([0, 0, 0], [0, 0, 0], 0.0, 0.0, GAIN_SETS["simulation"], p)
    assert u_s == pytest.approx(2 * equilibrium_voltage(p))
    assert u_d == 0.0 and dv1 == 0.0 and dv2 == 0.0
    assert mix(u_s, u_d) == pytest.approx((equilibrium_voltage(p),) * 2)


def test_elevation_law_follows_10_and_11():
    p, g = PlantParams(), GAIN_SETS["simulation"]
    eps, eps_dot, v1 = 0.01, -0.02, 0.05
    u1 = -g.k11 * eps ** (1 / 3) + g.k12 * abs(eps_dot) ** 0.5 + v1
    expected = p.J_eps / (p.K_f * p.L_a) * u1 - p.tau_g / (p.K_f * p.L_a)
    u_s, _, dv1, _ = control_law([eps, 0, 0], [eps_dot, 0, 0], v1, 0.0, g, p)
    assert u_s == pytest.approx(expected, rel=1e-12)
    assert dv1 == pytest.approx(-g.k13)


def test_pitch_travel_law_follows_13_to_15():
    p, g = PlantParams(), GAIN_SETS["simulation"]
    rho, theta, rho_dot, theta_dot, v2 = 0.02, -0.03, 0.01, 0.004, 0.1
    a = p.tau_g / p.J_theta
    s = theta_dot + g.c * theta
    s1 = g.c * theta_dot + a * rho
    s2 = g.c * a * rho + a * rho_dot

    def sp(x, q):
        return abs(x) ** q * (1 if x > 0 else -1)

    u2 = -g.k21 * sp(s, 1 / 4) - g.k22 * sp(s1, 1 / 3) - g.k23 * sp(s2, 1 / 2) + v2
    expected = p.J_theta * p.J_rho / (p.tau_g * p.K_f * p.L_h) * (u2 - g.c * a * rho_dot)
    _, u_d, _, dv2 = control_law([0, rho, theta], [0, rho_dot, theta_dot], 0, v2, g, p)
    assert u_d == pytest.approx(expected, rel=1e-12)
    assert dv2 == pytest.approx(-g.k24 * (1 if s > 0 else -1))


def test_unknown_gain_set_names_the_allowed_ones():
    with pytest.raises(ValueError, match="experimental, simulation"):
        get_gains("simulaton")
