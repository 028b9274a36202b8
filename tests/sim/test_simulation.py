import math

import numpy as np
import pytest

import fdi_bench
from fdi_bench.plants.helicopter.model import PlantParams, equilibrium_voltage

V_EQ = equilibrium_voltage(PlantParams())  # (32), about -7.50 V
GAMMA = 0.7


def mean_inputs(trace, t0, t1):
    return trace.inputs[trace.window(t0, t1)].mean(axis=0)


def test_trace_frame_has_the_documented_columns(paper_trace):
    df = paper_trace.to_frame()
    for col in [
        "t",
        "eps",
        "rho",
        "theta",
        "eps_meas",
        "rho_meas",
        "theta_meas",
        "V_f",
        "V_b",
        "V_f_applied",
        "V_b_applied",
        "gamma_f",
        "gamma_b",
    ]:
        assert col in df.columns
    assert len(df) == 1_000_000 and df.t.iloc[1] == pytest.approx(1e-4)


def test_fault_free_voltages_settle_at_the_equilibrium(fault_free_trace):
    assert not fault_free_trace.diverged
    assert mean_inputs(fault_free_trace, 20, 100) == pytest.approx([V_EQ, V_EQ], rel=0.01)


def test_paper_voltages_compensate_the_faults(paper_trace):
    # Both motors at gamma = 0.7 in 45-60 s: each must command V_eq / gamma.
    assert mean_inputs(paper_trace, 45, 60) == pytest.approx([V_EQ / GAMMA] * 2, rel=0.01)
    assert V_EQ / GAMMA == pytest.approx(-10.71, abs=0.01)
    # Only the back motor faulty after 60 s.
    assert mean_inputs(paper_trace, 80, 100) == pytest.approx([V_EQ, V_EQ / GAMMA], rel=0.01)
    # Applied voltage is gamma times the commanded one while faulty.
    w = paper_trace.window(45, 60)
    assert np.allclose(paper_trace.applied[w], GAMMA * paper_trace.inputs[w])


def test_paper_angles_stay_near_the_origin(paper_trace):
    tr = paper_trace
    after = tr.time >= 20
    deg = np.degrees(np.abs(tr.states[:, :3]))
    assert deg[after, 0].max() < 2.0 and deg[after, 1].max() < 2.0
    # Travel: within 2 deg except the transient after the front fault clears at 60 s,
    # when the integral term of (15b) (rate k24 = 0.3) re-adapts; it is back by 85 s.
    quiet = ((tr.time >= 20) & (tr.time < 60)) | (tr.time >= 85)
    assert deg[quiet, 2].max() < 2.0
    assert deg[after, 2].max() < 10.0


def test_truth_feedback_without_noise_or_lag_converges_as_16():
    sc = fdi_bench.load_scenario("fault-free").with_changes(
        {"feedback": "truth", "sensors.noise": 0.0, "actuator.mu": 0.0, "duration": 35.0}
    )
    tr = fdi_bench.simulate(sc)
    late = tr.time >= 20
    assert np.abs(tr.states[late, :3]).max() < 1e-3
    # Once in the sliding mode s = theta_dot + c theta = 0 (here from about 24 s; the
    # fourth-order sliding mode is reached in finite time), theta decays as (16).
    s = tr.states[:, 5] + sc.gains.c * tr.states[:, 2]
    i1, i2 = np.searchsorted(tr.time, [28.0, 34.0])
    assert np.abs(s[i1:i2]).max() < 1e-3 * np.abs(sc.gains.c * tr.states[i1:i2, 2]).min()
    th1, th2 = tr.states[i1, 2], tr.states[i2, 2]
    rate = math.log(th2 / th1) / (tr.time[i2] - tr.time[i1])
    assert rate == pytest.approx(-sc.gains.c, rel=0.05)


def test_same_seed_is_bit_identical_and_another_seed_differs():
    sc = fdi_bench.load_scenario("fault-free").with_changes({"duration": 2.0})
    a, b, c = fdi_bench.simulate(sc, 3), fdi_bench.simulate(sc, 3), fdi_bench.simulate(sc, 4)
    assert np.array_equal(a.measurements, b.measurements)
    assert np.array_equal(a.states, b.states) and np.array_equal(a.inputs, b.inputs)
    assert not np.array_equal(a.measurements, c.measurements)


def test_noise_is_bounded_and_quantization_snaps_to_encoder_counts():
    sc = fdi_bench.load_scenario("fault-free").with_changes({"duration": 1.0})
    tr = fdi_bench.simulate(sc)
    err = tr.measurements - tr.states[:, :3]
    assert np.abs(err).max() <= 3e-4 and np.abs(err).max() > 2.5e-4
    q = fdi_bench.simulate(sc.with_changes({"sensors.noise": 0.0, "sensors.quantization": True}))
    quanta = 2 * np.pi / np.array([4096, 4096, 8192])
    counts = q.measurements / quanta
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    assert np.all(np.abs(q.measurements - q.states[:, :3]) <= quanta / 2 + 1e-12)


def test_gyros_appear_only_when_enabled_and_do_not_change_angle_noise():
    sc = fdi_bench.load_scenario("fault-free").with_changes({"duration": 1.0})
    plain = fdi_bench.simulate(sc)
    gy = fdi_bench.simulate(sc.with_changes({"sensors.gyros": True}))
    assert plain.gyros is None and "eps_dot_meas" not in plain.to_frame()
    assert np.array_equal(plain.measurements, gy.measurements)
    assert np.abs(gy.gyros - gy.states[:, 3:]).max() <= 1e-3


def test_coarser_sample_period_records_at_the_sample_rate():
    sc = fdi_bench.load_scenario("paper").with_changes({"sample_period": 1e-3})
    tr = fdi_bench.simulate(sc)
    assert len(tr) == 100_000 and not tr.diverged
    assert mean_inputs(tr, 45, 60) == pytest.approx([V_EQ / GAMMA] * 2, rel=0.02)


def test_unrecoverable_fault_is_flagged_as_diverged_with_its_time():
    # gamma = 0.3 on both motors needs V_eq / 0.3 = -25 V, beyond the 12 V supply.
    sc = fdi_bench.load_scenario("simultaneous-equal").with_changes(
        {"faults[0].gamma": 0.3, "faults[1].gamma": 0.3}
    )
    tr = fdi_bench.simulate(sc)
    assert tr.diverged and "workspace" in tr.divergence
    assert 30.0 < tr.diverged_at < 40.0
    assert len(tr) < sc.n_samples and tr.time[-1] <= tr.diverged_at


def test_a_million_step_trace_stays_under_200_MB(paper_trace):
    assert paper_trace.nbytes < 200e6


def test_seed_must_be_a_non_negative_integer():
    with pytest.raises(ValueError, match="seed"):
        fdi_bench.simulate("fault-free", seed=-1)


_FIELDS = ("time", "states", "measurements", "inputs", "applied", "gamma", "bias",
           "fault_active")  # fmt: skip


def _joined(pieces):
    return {f: np.concatenate([getattr(p, f) for p in pieces]) for f in _FIELDS}


@pytest.mark.parametrize(
    "name, changes, chunk",
    [
        # encoders, noise and the paper's faults, 1 ms control: pieces of 0.7 s (700 samples)
        ("experimental-gains", {"duration": 40.0, "sample_period": 1e-3}, 0.7),
        # 10 kHz with gyros, a piece length that does not divide the duration
        ("fault-free", {"duration": 3.3, "sensors.gyros": True}, 1.0),
    ],
)
def test_a_run_in_pieces_equals_the_run_at_once_bit_for_bit(name, changes, chunk):
    sc = fdi_bench.load_scenario(name).with_changes(changes)
    whole = fdi_bench.simulate(sc, seed=3)
    pieces = list(fdi_bench.simulate_chunks(sc, seed=3, chunk=chunk))
    assert len(pieces) == math.ceil(sc.duration / chunk - 1e-9)
    joined = _joined(pieces)
    for f in _FIELDS:
        assert np.array_equal(joined[f], getattr(whole, f)), f
    if sc.sensors.gyros:
        assert np.array_equal(np.concatenate([p.gyros for p in pieces]), whole.gyros)
    assert pieces[1].time[0] == whole.time[len(pieces[0])]


def test_a_run_in_pieces_stops_with_the_piece_it_diverged_in():
    sc = fdi_bench.load_scenario("simultaneous-equal").with_changes(
        {"faults[0].gamma": 0.3, "faults[1].gamma": 0.3, "sample_period": 1e-3}
    )
    whole = fdi_bench.simulate(sc)
    pieces = list(fdi_bench.simulate_chunks(sc, chunk=10.0))
    assert [p.diverged for p in pieces] == [False, False, False, True]
    assert pieces[-1].diverged_at == whole.diverged_at
    assert np.array_equal(_joined(pieces)["states"], whole.states)
