"""Differentiator discretizations against the theory, and the plant integrators.

Livne & Levant (2014): sampled at tau with no noise, the continuous differentiator's
accuracy |z_i - f^(i)| = O(tau^(n+1-i)) is kept by their Taylor-term discretization; plain
explicit Euler keeps it only for the lowest and highest derivative. An implicit Euler
step has no discretization chattering. RK4 is of order 4, explicit Euler of order 1.
"""

import numpy as np
import pytest

import fdi_bench
from fdi_bench.plants.helicopter.closed_loop import simulate_open_loop
from fdi_bench.plants.helicopter.model import PlantParams, equilibrium_voltage
from fdi_bench.sim.differentiator import DISCRETIZATIONS, LevantDifferentiator
from fdi_bench.tomlfile import ScenarioError

TAUS = [0.02, 0.01, 0.005, 0.0025]
DERIVS = [np.sin, np.cos, lambda t: -np.sin(t), lambda t: -np.cos(t)]


def _slopes(discretization: str) -> np.ndarray:
    """Log-log slopes of max |z_i - sin^(i)| after convergence against tau, order 3."""
    errs = []
    for tau in TAUS:
        t = np.arange(0.0, 60.0, tau)
        d = LevantDifferentiator(order=3, L=[2.0], h=tau, discretization=discretization)
        z = d.run(np.sin(t))[:, 0, :]
        # An explicit step after the sample at t_k estimates t_(k+1); the implicit, t_k.
        at = t + (0.0 if discretization == "implicit" else tau)
        late = t > 40.0
        errs.append([np.abs(z[late, i] - DERIVS[i](at[late])).max() for i in range(4)])
    errs = np.array(errs)
    return np.array([np.polyfit(np.log(TAUS), np.log(errs[:, i]), 1)[0] for i in range(4)])


def test_livne_levant_keeps_the_continuous_accuracy_tau_to_the_n_plus_1_minus_i():
    assert _slopes("livne-levant") == pytest.approx([4.0, 3.0, 2.0, 1.0], abs=0.3)


def test_explicit_euler_keeps_it_only_for_the_lowest_and_highest_derivative():
    s = _slopes("euler")
    assert s[[0, 3]] == pytest.approx([4.0, 1.0], abs=0.3)
    assert s[1] < 1.5 and s[2] < 1.5  # tau^3 and tau^2 would be 3 and 2


def test_implicit_euler_comes_to_rest_exactly_on_a_constant_where_euler_chatters():
    y = np.full(4000, 0.3)
    diffs = {}
    for disc in ("implicit", "euler"):
        d = LevantDifferentiator(order=3, L=[300.0], h=1e-3, discretization=disc)
        d.reset([0.2])  # start 0.1 away
        z = d.run(y)[:, 0, :]
        diffs[disc] = np.abs(np.diff(z[-1000:], axis=0)).max()
        if disc == "implicit":  # at rest on the signal, up to rounding
            assert np.abs(z[-1, :] - [0.3, 0.0, 0.0, 0.0]).max() < 1e-10
    assert diffs["implicit"] <= 1e-12
    assert diffs["euler"] > 1e-9


def test_an_implicit_step_solves_its_own_equation():
    """z' = z + h F(z', y): F is the non-recursive form with the new error z'_0 - y."""
    d = LevantDifferentiator(order=3, L=[50.0], h=1e-2, discretization="implicit")
    k, n, h = d.coef[0], 3, d.h
    rng = np.random.default_rng(4)
    d.reset([0.0])
    for y in rng.normal(size=200):
        z_old = d.z[0].copy()
        z_new = d.step([y])[0]
        sigma = z_new[0] - y
        phi = [abs(sigma) ** ((n - i) / (n + 1)) * np.sign(sigma) for i in range(n)]
        if sigma == 0.0:  # the sign is set-valued: its value is whatever closes step n
            s = (z_old[n] - z_new[n]) / (h * k[n])
            assert -1.0 - 1e-12 <= s <= 1.0 + 1e-12
        else:
            s = np.sign(sigma)
        rhs = [-k[i] * phi[i] + z_new[i + 1] for i in range(n)] + [-k[n] * s]
        assert np.allclose(z_new, z_old + h * np.array(rhs), rtol=1e-10, atol=1e-12)


def test_a_discretization_is_named_or_refused_with_the_choices():
    with pytest.raises(ValueError, match="euler, livne-levant, implicit"):
        LevantDifferentiator(order=3, L=[1.0], h=1e-3, discretization="tustin")
    with pytest.raises(ScenarioError, match="differentiator.discretization"):
        fdi_bench.load_scenario("paper").with_changes({"differentiator.discretization": "rk"})
    with pytest.raises(ValueError, match="diff-residual.*discretization must be one of"):
        fdi_bench.get_detector("diff-residual[discretization='exact']").run(
            fdi_bench.simulate(
                fdi_bench.load_scenario("fault-free").with_changes({"duration": 0.1})
            )
        )


@pytest.mark.parametrize("disc", DISCRETIZATIONS)
def test_the_closed_loop_runs_with_each_differentiator_discretization(disc):
    sc = fdi_bench.load_scenario("fault-free").with_changes(
        {"duration": 30.0, "sample_period": 1e-3, "differentiator.discretization": disc}
    )
    tr = fdi_bench.simulate(sc)
    assert not tr.diverged
    v_eq = equilibrium_voltage(PlantParams())
    assert tr.inputs[tr.time > 20].mean(axis=0) == pytest.approx([v_eq, v_eq], rel=0.01)


# -- the plant integrators ------------------------------------------------------------------

V_EQ = equilibrium_voltage(PlantParams())


def _voltage(t):
    return np.column_stack([V_EQ + 0.05 * np.sin(1.3 * t), V_EQ + 0.05 * np.cos(0.7 * t)])


def _order(integrator: str, dts) -> list[float]:
    x = [simulate_open_loop(_voltage, 10.0, dt, integrator=integrator)[:3] for dt in dts]
    d = [np.abs(x[i] - x[i + 1]).max() for i in range(len(x) - 1)]
    return [float(np.log2(d[i] / d[i + 1])) for i in range(len(d) - 1)]


def test_step_halving_shows_rk4_of_order_4_and_euler_of_order_1():
    assert _order("rk4", [2e-2, 1e-2, 5e-3])[0] == pytest.approx(4.0, abs=0.3)
    assert _order("euler", [1e-3, 5e-4, 2.5e-4])[0] == pytest.approx(1.0, abs=0.05)


def test_rk4_at_1e4_agrees_with_euler_at_1e6_up_to_eulers_own_error():
    rk4 = simulate_open_loop(_voltage, 10.0, 1e-4, integrator="rk4")[:3]
    e1 = simulate_open_loop(_voltage, 10.0, 1e-6)[:3]
    e2 = simulate_open_loop(_voltage, 10.0, 2e-6)[:3]
    # Euler's error at 1e-6 is about e1 - e2 (order 1), 4e-6 rad here; Richardson's
    # extrapolation 2 e1 - e2 removes it, and RK4 at 100 times the step matches that.
    assert np.abs(rk4 - (2 * e1 - e2)).max() < 1e-9
    assert np.abs(rk4 - e1) == pytest.approx(np.abs(e1 - e2), rel=0.01)


def test_the_closed_loop_with_rk4_holds_the_paper_levels_and_detects_alike():
    """The closed loop is chaotic in the small: compare outcomes, not samples."""
    sc = fdi_bench.load_scenario("paper")
    out = {}
    for integ in ("euler", "rk4"):
        tr = fdi_bench.simulate(sc.with_changes({"plant_integrator": integ}))
        assert not tr.diverged
        r = fdi_bench.get_detector("diff-residual").run(tr).scores
        out[integ] = (tr.inputs[tr.window(45, 60)].mean(axis=0), r[tr.window(45, 60)].mean(0))
    (v_e, r_e), (v_r, r_r) = out["euler"], out["rk4"]
    assert v_r == pytest.approx(v_e, rel=0.01)  # V_eq / gamma on both motors (Table 3)
    assert r_r == pytest.approx(r_e, abs=0.1)
