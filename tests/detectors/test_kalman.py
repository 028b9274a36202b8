import math

import numpy as np
import pytest
import scipy.linalg
from fdi_bench.detectors.kalman import ENCODER_PULSES, design

import fdi_bench
from fdi_bench.detect.linear_observer import sensor_variance
from fdi_bench.plants.helicopter.model import PlantParams

H = 1e-4


@pytest.fixture(scope="module", params=[0.0, 0.2], ids=["no-lag", "lag"])
def channels(request):
    return design(PlantParams(), H, q_fault=0.1, mu=request.param)


def test_error_covariance_solves_the_discrete_riccati_equation(channels):
    for ch in channels:
        A, C = np.asarray(ch["sys"].A), np.asarray(ch["sys"].C)
        GQG = ch["G"] @ ch["Q"] @ ch["G"].T
        P, R = ch["P"], ch["R"]
        # P = A P A' - A P C' (C P C' + R)^-1 C P A' + G Q G'  (the filter's DARE)
        res = A @ P @ A.T - A @ P @ C.T @ np.linalg.solve(C @ P @ C.T + R, C @ P @ A.T) + GQG - P
        assert np.linalg.norm(res) < 1e-9 * np.linalg.norm(P)
        ref = scipy.linalg.solve_discrete_are(A.T, C.T, GQG, R)
        assert np.linalg.norm(P - ref) < 1e-6 * np.linalg.norm(ref)


def test_gain_is_the_predictor_gain_of_that_covariance_and_the_poles_are_stable(channels):
    for ch in channels:
        A, C, P, R = np.asarray(ch["sys"].A), np.asarray(ch["sys"].C), ch["P"], ch["R"]
        L = A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
        assert ch["L"] == pytest.approx(L, rel=1e-6, abs=1e-12)
        poles = np.linalg.eigvals(A - ch["L"] @ C)
        assert np.all(np.abs(poles) < 1.0)
        assert np.sort_complex(poles) == pytest.approx(np.sort_complex(ch["poles"]), abs=1e-9)


def test_measurement_noise_default_is_the_papers_sensors():
    ch = design(PlantParams(), H)
    q = 2 * math.pi / np.array(ENCODER_PULSES)
    var = (3e-4) ** 2 / 3 + q**2 / 12  # uniform half-width a: a^2/3; quantization q^2/12
    assert np.diag(ch[0]["R"]) == pytest.approx(var[:1])
    assert np.diag(ch[1]["R"]) == pytest.approx(var[1:])
    assert sensor_variance(1e-3, None, 3) == pytest.approx(np.full(3, 1e-6 / 3))


def test_fault_states_estimate_a_constant_input_fault_on_the_sampled_linear_model(channels):
    # Data from the filter's own (exact, noise-free) sampled models with a constant fault
    # on each channel, fed to the kernel as angles and voltages: the augmented fault
    # states must converge to them (R_f = f_s + f_d, R_b = f_s - f_d, (29)).
    from fdi_bench.detect.linear_observer import observer_run, observer_state
    from fdi_bench.numerics import kernel_input
    from fdi_bench.plants.helicopter.model import equilibrium_voltage
    from fdi_bench.sim.plant import get_plant

    model, n, f_true = PlantParams(), 100_000, (2.0, -1.5)
    linear = get_plant("helicopter").linear_channels(model)
    st, des = observer_state(linear, tuple(ch["packed"] for ch in channels))
    u_seq = linear[0].offset
    assert u_seq == pytest.approx(2 * equilibrium_voltage(model))  # (5), (32)
    u, ys = np.zeros((n, 2)), []  # u_s, u_d per sample; each channel's outputs
    for c, (ch, f) in enumerate(zip(channels, f_true, strict=True)):
        A, B, C = (np.asarray(m) for m in (ch["sys"].A, ch["sys"].B, ch["sys"].C))
        x = np.zeros(A.shape[0])
        x[-1] = f  # the fault is the last state, constant
        x[0] = 0.01
        rate = [i for i, s in enumerate(ch["sys"].state_labels) if s.endswith("_dot")][0]
        y = np.zeros((n, C.shape[0]))
        for k in range(n):
            u[k, c] = -20.0 * x[0] - 5.0 * x[rate]  # any known input; it keeps x bounded
            y[k] = C @ x
            x = A @ x + B[:, 0] * u[k, c]
        ys.append(y)
    angles = np.column_stack([ys[0][:, 0], ys[1][:, 0], ys[1][:, 1]])
    inputs = np.column_stack([u[:, 0] + u[:, 1], u[:, 0] - u[:, 1]]) / 2.0
    inputs += u_seq / 2.0  # (5): V_f + V_b - u_seq = u_s, V_f - V_b = u_d
    out = observer_run(kernel_input(angles), kernel_input(inputs), st, des)  # as the detector
    f_s, f_d = (out[-1, 0] + out[-1, 1]) / 2, (out[-1, 0] - out[-1, 1]) / 2
    assert f_s == pytest.approx(f_true[0], rel=1e-3)
    assert f_d == pytest.approx(f_true[1], rel=1e-3)
    assert np.array_equal(out[:, 2:], 0.5 * out[:, :2])  # dV = R / 2 (Table 3), exactly


def test_design_follows_the_model_parameters_and_not_the_scenarios_noise(paper_trace):
    # Designed from the stream's model: an explicit K_f changes the scores; R is a
    # parameter, so the same filter runs on data with another noise level.
    a = fdi_bench.get_detector("kalman").run(paper_trace).scores
    b = fdi_bench.get_detector("kalman[K_f=0.2]").run(paper_trace).scores
    assert not np.allclose(a, b)
    from fdi_bench.detect.measurements import as_measurements

    quiet = fdi_bench.load_scenario("fault-free").with_changes(
        {"duration": 1.0, "sensors.noise": 1e-6}
    )
    gains = []
    for tr in (paper_trace, fdi_bench.simulate(quiet)):
        det = fdi_bench.get_detector("kalman")
        det.reset(as_measurements(tr).info)
        gains.append(det._design[:2])
    assert all(np.array_equal(x, y) for x, y in zip(*gains, strict=True))


@pytest.mark.parametrize(
    "spec, key",
    [
        ("kalman[q_fault=0]", "q_fault"),
        ("kalman[noise=-1]", "noise"),
        ("kalman[pulses=[4096, 4096]]", "pulses"),
        ("kalman[mu='x']", "mu"),
        ("kalman[noise=0,pulses=None]", "noise"),
    ],
)
def test_bad_parameters_are_refused_naming_the_parameter(paper_trace, spec, key):
    with pytest.raises(ValueError, match=key):
        fdi_bench.get_detector(spec).run(paper_trace)
