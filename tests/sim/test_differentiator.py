import numpy as np
import pytest

from fdi_bench.sim.differentiator import LAMBDAS, LevantDifferentiator, levant_coefficients


def test_coefficients_of_order_3_are_the_papers_lambdas_scaled_by_L():
    L = 300.0
    c = levant_coefficients(3, L)
    assert LAMBDAS[:4] == (1.1, 1.5, 3.0, 5.0)
    assert c == pytest.approx([5 * L**0.25, 3 * L ** (1 / 3), 1.5 * L**0.5, 1.1 * L])


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
def test_estimates_converge_on_a_smooth_signal(order):
    h = 1e-4
    t = np.arange(0, 8, h)
    y = np.sin(t)  # every derivative is bounded by 1; L = 2 covers it
    d = LevantDifferentiator(order=order, L=2.0, h=h)
    z = d.run(y)[:, 0, :]
    late = t > 6
    derivs = [np.sin(t), np.cos(t), -np.sin(t), -np.cos(t), np.sin(t), np.cos(t)]
    assert np.max(np.abs(z[late, 1] - derivs[1][late])) < 1e-2
    if order >= 2:
        assert np.max(np.abs(z[late, 2] - derivs[2][late])) < 0.1


def test_error_shrinks_with_the_noise_level():
    h = 1e-4
    t = np.arange(0, 10, h)
    rng = np.random.default_rng(0)
    errs = []
    for eta in (1e-3, 1e-5):
        y = np.sin(t) + rng.uniform(-eta, eta, t.size)
        z = LevantDifferentiator(order=3, L=2.0, h=h).run(y)[:, 0, :]
        late = t > 6
        errs.append(np.max(np.abs(z[late, 1] - np.cos(t[late]))))
    assert errs[1] < errs[0] / 3


def test_convergence_is_in_finite_time_from_a_wrong_start():
    h = 1e-4
    t = np.arange(0, 6, h)
    y = 2.0 + 0.5 * t  # derivative 0.5, all higher ones zero
    z = LevantDifferentiator(order=2, L=1.0, h=h).run(y)[:, 0, :]
    err = np.abs(z[:, 1] - 0.5)
    assert err[0] > 0.4
    converged = np.flatnonzero(err > 1e-3)
    assert converged.size and t[converged[-1]] < 5.0  # stays converged afterwards


def test_step_loop_equals_run_and_run_in_pieces():
    rng = np.random.default_rng(1)
    y = np.cumsum(rng.normal(size=(500, 2)), axis=0) * 1e-3
    a = LevantDifferentiator(order=3, L=[300, 50], h=1e-3)
    b = LevantDifferentiator(order=3, L=[300, 50], h=1e-3)
    c = LevantDifferentiator(order=3, L=[300, 50], h=1e-3)
    za = a.run(y)
    zb = np.stack([b.step(row) for row in y])
    zc = np.concatenate([c.run(y[:123]), c.run(y[123:])])
    assert np.array_equal(za, zb)
    assert np.array_equal(za, zc)


@pytest.mark.parametrize("order", [0, 6])
def test_order_outside_1_to_5_is_rejected(order):
    with pytest.raises(ValueError, match="from 1 to 5"):
        LevantDifferentiator(order=order)
