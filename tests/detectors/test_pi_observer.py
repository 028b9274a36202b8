import numpy as np
import pytest
import scipy.linalg
from fdi_bench.detectors.pi_observer import default_poles, design

import fdi_bench
from fdi_bench.plants.helicopter.model import PlantParams

H = 1e-4


@pytest.mark.parametrize("mu", [0.0, 0.2])
def test_error_dynamics_have_the_placed_eigenvalues(mu):
    lag = 1 if mu else 0
    p1, p2 = default_poles(3 + lag, 10.0), [-4.0, -6.0, -8.0, -10.0, -12.0, -14.0][: 5 + lag]
    channels = design(PlantParams(), H, poles=(p1, p2), mu=mu)
    for ch, poles in zip(channels, (p1, p2), strict=True):
        A, C = np.asarray(ch["sys"].A), np.asarray(ch["sys"].C)
        ev = np.sort(np.linalg.eigvals(A - ch["L"] @ C).real)
        assert ev == pytest.approx(np.sort(poles), rel=1e-6)
        # the sampled observer (zero-order hold): Phi = expm((A - L C) h), poles exp(p h)
        Phi = ch["packed"][: A.shape[0]].T
        assert Phi == pytest.approx(scipy.linalg.expm((A - ch["L"] @ C) * H), abs=1e-12)
        ev_d = np.sort(np.linalg.eigvals(Phi).real)
        assert ev_d == pytest.approx(np.sort(np.exp(np.asarray(poles) * H)), abs=1e-9)


def test_integral_states_converge_to_a_constant_unknown_input():
    # Error dynamics e' = (A - L C) e with a constant fault: the integral state's error
    # decays at the placed rate, so after 10 s at poles <= -10 rad/s it is gone.
    (ch1, _) = design(PlantParams(), H, poles=(default_poles(3, 10.0), default_poles(5, 10.0)))
    A, B, C = (np.asarray(m) for m in (ch1["sys"].A, ch1["sys"].B, ch1["sys"].C))
    Ad = scipy.linalg.expm(A * H)  # the plant itself, exactly sampled, u = 0
    x = np.array([0.01, 0.0, 3.0])  # f = 3 V, constant
    PT = ch1["packed"]
    n = A.shape[0]
    xh = np.array([0.01, 0.0, 0.0])
    for _ in range(100_000):
        y = C @ x
        xh = PT[:n].T @ xh + PT[n + 1] * y[0]
        x = Ad @ x
    assert xh[-1] == pytest.approx(3.0, rel=1e-3)


@pytest.mark.parametrize(
    "spec, key",
    [
        ("pi-observer[poles_1=[-1, -1, -2]]", "poles_1"),
        ("pi-observer[poles_1=[-1, -2]]", "poles_1"),
        ("pi-observer[poles_2=[1, -2, -3, -4, -5]]", "poles_2"),
        ("pi-observer[omega=0]", "omega"),
    ],
)
def test_bad_poles_are_refused_naming_the_parameter(paper_trace, spec, key):
    with pytest.raises(ValueError, match=key):
        fdi_bench.get_detector(spec).run(paper_trace)


def test_explicit_poles_replace_the_default_ones(paper_trace):
    a = fdi_bench.get_detector("pi-observer").run(paper_trace).scores
    spec = "pi-observer[poles_1=[-5, -5.5, -6]]"  # = default_poles(3, 5): the same design
    b = fdi_bench.get_detector(spec).run(paper_trace).scores
    assert np.array_equal(a, b)
