import math

import numpy as np
import pytest

from fdi_bench.plants.helicopter.model import (
    PlantParams,
    dynamics,
    elevation_subsystem,
    equilibrium_voltage,
    linearize,
    pitch_travel_subsystem,
)

# Table 2, written out again so the test does not read the defaults it checks.
G, MW, LW, MH, LA, KF, JE = 9.81, 1.87, 0.47, 1.15, 0.66, 0.1188, 0.91


def test_default_parameters_are_table_2():
    p = PlantParams()
    assert (p.J_eps, p.J_rho, p.J_theta) == (0.91, 0.0364, 0.91)
    assert (p.K_f, p.M_h, p.M_w, p.L_a, p.L_h, p.L_w, p.g) == (
        0.1188,
        1.15,
        1.87,
        0.66,
        0.177,
        0.47,
        9.81,
    )


def test_equilibrium_voltage_is_minus_tau_g_over_2_kf_la():
    tau_g = G * (MW * LW - MH * LA)
    expected = -tau_g / (2 * KF * LA)
    assert equilibrium_voltage() == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(-7.50, abs=0.01)


def test_equilibrium_thrust_gives_zero_acceleration():
    p = PlantParams()
    F = p.K_f * equilibrium_voltage(p)
    assert np.allclose(dynamics(np.zeros(6), F, F, p), 0.0, atol=1e-12)


def test_linearization_matches_finite_difference_jacobian():
    p = PlantParams()
    sys = linearize(p)
    F0 = p.K_f * equilibrium_voltage(p)
    h = 1e-6
    A = np.zeros((6, 6))
    for i in range(6):
        dx = np.zeros(6)
        dx[i] = h
        A[:, i] = (dynamics(dx, F0, F0, p) - dynamics(-dx, F0, F0, p)) / (2 * h)
    B = np.zeros((6, 2))
    for j, (df, db) in enumerate([(0.5, 0.5), (0.5, -0.5)]):  # u_s, u_d -> V_f, V_b (5)
        up = dynamics(np.zeros(6), F0 + p.K_f * df * h, F0 + p.K_f * db * h, p)
        dn = dynamics(np.zeros(6), F0 - p.K_f * df * h, F0 - p.K_f * db * h, p)
        B[:, j] = (up - dn) / (2 * h)
    assert np.allclose(sys.A, A, atol=1e-6)
    assert np.allclose(sys.B, B, atol=1e-6)


def test_subsystems_8_and_12_are_blocks_of_6():
    p = PlantParams()
    full = linearize(p, eps_bar=0.1)
    el = elevation_subsystem(p, eps_bar=0.1)
    pt = pitch_travel_subsystem(p, eps_bar=0.1)
    assert np.allclose(el.A, full.A[np.ix_([0, 3], [0, 3])])
    assert np.allclose(el.B[:, 0], full.B[[0, 3], 0])
    assert np.allclose(pt.A, full.A[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])])
    assert pt.A[3, 0] == pytest.approx(p.tau_g * math.cos(0.1) / p.J_theta)
