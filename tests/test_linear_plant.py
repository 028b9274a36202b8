"""The plant seam's proof: a second plant, defined here alone, runs through the simulator,
the linear baselines (``kalman``, ``pi-observer``) and a suite.

The plant is a mass ``m`` held against gravity ``g`` by one drive of ``b`` newtons per
volt, with viscous damping ``c``: m x'' = b V_applied - m g - c x'. A PD law with the
design model's feedforward holds it at x = 0: V = m g / b - k_p y - k_d v_hat (v_hat a
dirty derivative of the measured position). A persistent fault of efficiency gamma
applies gamma V; at the new steady state b gamma V = m g, so the commanded input is
V_eq / gamma and the volts lost are dV = (gamma - 1) V = (gamma - 1) V_eq / gamma.
The plant is linear, so its linear channel (input u = V - V_eq, fault f adding to u) is
exact and the observers' fault estimate converges to that dV.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import control
import numpy as np
import pandas as pd
import pytest

from fdi_bench.bench.tasks import TIMING_FIELDS
from fdi_bench.sim.faults import fault_profiles
from fdi_bench.sim.noise import MeasurementNoise
from fdi_bench.sim.plant import (
    PLANTS_ENV,
    Actuator,
    LinearChannel,
    Plant,
    get_plant,
    register_plant,
)
from fdi_bench.sim.signals import Channel, Signal, SignalSpec
from fdi_bench.sim.trace import Trace

KIND = "test-damped-mass"
CHANNEL = "drive"  # its one actuator channel
GAMMA, FAULT_START, DURATION = 0.7, 2.0, 6.0


@dataclass(frozen=True)
class MassParams:
    """The mass's parameters (SI units)."""

    m: float = 0.5  # kg
    c: float = 0.5  # N s/m, viscous damping
    b: float = 1.0  # N/V, the drive's force per volt
    g: float = 9.81  # m/s^2, the load the drive holds

    def replace(self, **changes: float) -> MassParams:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @property
    def V_eq(self) -> float:
        """The input that holds the mass still: m g / b."""
        return self.m * self.g / self.b


@dataclass(frozen=True)
class PDGains:
    """A PD state-feedback law on the measured position and its dirty derivative."""

    k_p: float = 8.0  # V/m
    k_d: float = 3.0  # V s/m
    a: float = 50.0  # rad/s, the dirty derivative's bandwidth

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


SPEC = SignalSpec(
    plant="a damped mass held against gravity by one drive (a test plant)",
    outputs=(Signal("x", "m", "$x$", "m"),),
    rates=(Signal("x_dot", "m/s", r"$\dot x$", "m/s"),),
    channels=(Channel(CHANNEL, "d", "V_d"),),
)


class MassRun:
    """One closed-loop run, piece by piece: Euler steps of the plant at ``dt``, the PD
    law at the sample period (its command held between samples)."""

    def __init__(self, sc, seed: int, salt: int | None = None):
        self.sc, self.seed = sc, seed
        self.noise = MeasurementNoise(sc, seed, salt)
        self.x, self.v = (float(s) for s in sc.initial_state)
        self.z = self.x  # the dirty derivative's filter state
        self.V = sc.model.V_eq
        self.k = 0

    def pieces(self, per: int):
        while self.k < self.sc.n_steps:
            trace = self._piece(min(per, self.sc.n_steps - self.k))
            yield trace
            if trace.diverged:
                return

    def _piece(self, n: int) -> Trace:
        sc, p, gains, model = self.sc, self.sc.plant, self.sc.gains, self.sc.model
        k0, ratio, dt, T = self.k, sc.ratio, sc.dt, sc.sample_period
        steps_t = (k0 + np.arange(n)) * dt
        gamma, bias, active = fault_profiles(sc.faults, steps_t, SPEC.motors)
        idx = np.flatnonzero((k0 + np.arange(n)) % ratio == 0)
        noise, gyro_noise = self.noise.draw(idx.size)
        v_max, bound = sc.actuator.V_max, get_plant(KIND).workspace["x"]
        x, v, z, V = self.x, self.v, self.z, self.V
        rows = []
        start, status, j = time.perf_counter(), "", 0
        for i in range(n):
            if (k0 + i) % ratio == 0:
                y = x + noise[j, 0]
                v_hat = gains.a * (y - z)
                z += T * gains.a * (y - z)
                V = min(max(model.V_eq - gains.k_p * y - gains.k_d * v_hat, -v_max), v_max)
                rate = v + gyro_noise[j, 0] if sc.sensors.gyros else math.nan
                rows.append((x, v, y, rate, V))
                j += 1
            applied = min(max(gamma[0, i] * V + bias[0, i], -v_max), v_max)
            acc = (p.b * applied - p.m * p.g - p.c * v) / p.m
            x, v = x + dt * v, v + dt * acc
            if not (math.isfinite(x) and math.isfinite(v)) or abs(x) > bound:
                status = "left the workspace"
                break
        self.x, self.v, self.z, self.V = x, v, z, V
        self.k = sc.n_steps if status else k0 + n
        arr = np.array(rows, dtype=np.float64).reshape(-1, 5)
        idx = idx[: arr.shape[0]]
        truth = gamma[:, idx].T, bias[:, idx].T, active[:, idx].T
        return Trace(
            scenario=sc,
            seed=self.seed,
            time=(k0 + idx) * dt,
            states=arr[:, :2].copy(),
            measurements=arr[:, 2:3].copy(),
            gyros=arr[:, 3:4].copy() if sc.sensors.gyros else None,
            inputs=arr[:, 4:5].copy(),
            applied=np.clip(truth[0] * arr[:, 4:5] + truth[1], -v_max, v_max),
            gamma=np.ascontiguousarray(truth[0]),
            bias=np.ascontiguousarray(truth[1]),
            fault_active=np.ascontiguousarray(truth[2]),
            diverged=bool(status),
            diverged_at=float((k0 + i) * dt) if status else None,
            divergence=status,
            wall_time=time.perf_counter() - start,
        )


class DampedMass(Plant):
    """The mass of the module's docstring, with its exact linear channel."""

    kind = KIND
    spec = SPEC
    params = MassParams
    gain_sets = {"pd": PDGains()}
    initial_state_deg = (0.0, 0.0)
    workspace = {"x": 2.0}
    actuator = Actuator(mu=0.0, V_max=12.0)
    pulses = ()
    check_scenario = {
        "id": "mass-conformance",
        "duration": 3.0,
        "dt": 1e-3,
        "sample_period": 1e-3,
        "faults": [{"motor": "drive", "kind": "persistent", "gamma": GAMMA, "start": 1.5}],
    }

    def start(self, scenario, seed: int, salt: int | None = None) -> MassRun:
        return MassRun(scenario, seed, salt)

    def linear_channels(self, model: MassParams) -> tuple[LinearChannel, ...]:
        # x'' = (-c x' + b (u + f)) / m with u = V - V_eq: the plant itself, exactly.
        A = np.array([[0.0, 1.0], [0.0, -model.c / model.m]])
        B = np.array([[0.0], [model.b / model.m]])
        sys = control.ss(A, B, np.array([[1.0, 0.0]]), 0.0, states=["x", "x_dot"], name="drive")
        return (
            LinearChannel(
                name="drive",
                system=sys,
                outputs=(0,),
                mixing=(1.0,),
                offset=model.V_eq,
                scores=(1.0,),
                estimates=(1.0,),
            ),
        )


PLANT = DampedMass()
try:
    register_plant(PLANT)
except ValueError:  # registered already: this module imported again under another name
    pass

SCENARIO_TOML = f"""
id = "mass-drive-persistent"
description = "a persistent loss of efficiency of the mass's drive"
duration = {DURATION}
dt = 1e-3
sample_period = 1e-3

[plant]
kind = "{KIND}"

[[faults]]
motor = "drive"
kind = "persistent"
gamma = {GAMMA}
start = {FAULT_START}
"""


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    import fdi_bench

    path = tmp_path_factory.mktemp("mass") / "mass-drive-persistent.toml"
    path.write_text(SCENARIO_TOML, encoding="utf-8")
    return fdi_bench.simulate(fdi_bench.load_scenario(str(path)), seed=0)


def _expected_dV(model=MassParams()) -> float:
    return (GAMMA - 1.0) * model.V_eq / GAMMA  # b gamma V = m g at the faulty steady state


def test_the_trace_takes_its_shapes_and_names_from_the_plants_spec(trace):
    n = trace.time.shape[0]
    assert trace.plant == KIND and trace.spec is SPEC
    assert n == round(DURATION / 1e-3) and not trace.diverged
    assert trace.states.shape == (n, 2) and trace.measurements.shape == (n, 1)
    assert trace.inputs.shape == trace.applied.shape == trace.gamma.shape == (n, 1)
    assert trace.gyros is None
    assert list(trace.measured_frame().columns) == ["t", "x_meas", "V_d"]
    assert {"x", "x_dot", "V_d_applied", "gamma_d"} <= set(trace.to_frame().columns)
    after = trace.time >= FAULT_START
    assert np.all(trace.gamma[after] == GAMMA) and np.all(trace.gamma[~after] == 1.0)
    # the loop holds the mass: before the fault at V_eq, after it at V_eq / gamma
    model = MassParams()
    late = trace.time >= DURATION - 1.0
    assert trace.inputs[trace.window(1.0, FAULT_START)].mean() == pytest.approx(
        model.V_eq, abs=0.02
    )
    assert trace.inputs[late].mean() == pytest.approx(model.V_eq / GAMMA, abs=0.05)


@pytest.mark.parametrize("spec", ["kalman[q_fault=0.1]", "pi-observer"])
def test_the_linear_baselines_estimate_the_drives_lost_volts(trace, spec):
    import fdi_bench

    det = fdi_bench.get_detector(spec)
    res = det.run(trace)
    assert res.names == ("r_drive", "dV_drive") == det.output_names
    assert res.scores.shape == (trace.time.shape[0], 1)
    r, dV = res.scores[:, 0], res.estimates["dV_drive"]
    before = trace.window(1.0, FAULT_START)
    late = trace.time >= DURATION - 1.0
    assert abs(r[before].mean()) < 0.05  # no fault: no residual
    assert abs(r[late].mean()) > 1.0  # the fault: the residual rises
    assert dV[late].mean() == pytest.approx(_expected_dV(), rel=0.05)
    # the estimate is the applied minus the commanded volts (Table 3's sense)
    lost = (trace.applied - trace.inputs)[late, 0].mean()
    assert dV[late].mean() == pytest.approx(lost, rel=0.05)
    # a rig log of the same plant gives the same result (its step, from the times, may
    # differ from the scenario's in the last bits)
    from fdi_bench.detect.measurements import as_measurements

    table = as_measurements(trace.measured_frame(), plant=KIND)
    assert table.plant == KIND and table.model == MassParams()
    assert np.allclose(det.run(table).values, res.values, rtol=1e-6, atol=1e-9)


def test_the_helicopters_detectors_refuse_the_plant_naming_it(trace):
    import fdi_bench

    for name in ("diff-residual", "sm-uio", "sto"):
        with pytest.raises(ValueError, match=rf"{name}.*helicopter.*{KIND}"):
            fdi_bench.get_detector(name).run(trace)
    with pytest.raises(ValueError, match="unknown model parameter.*K_f.*allowed: m, c, b, g"):
        fdi_bench.get_detector("kalman", K_f=0.2).run(trace)
    with pytest.raises(ValueError, match="poles_2"):
        fdi_bench.get_detector("pi-observer", poles_2=[-1.0, -2.0, -3.0]).run(trace)


def test_a_log_of_the_plant_is_checked_against_its_workspace_and_supply():
    from fdi_bench.detect.measurements import MeasurementError, as_measurements

    t = np.arange(1000) * 1e-3
    good = pd.DataFrame({"t": t, "x_meas": 0.1, "V_d": 5.0})
    assert as_measurements(good, plant=KIND).angles.shape == (1000, 1)
    with pytest.raises(MeasurementError, match="x_meas.*beyond 4 m"):  # twice 2 m
        as_measurements(good.assign(x_meas=5.0), plant=KIND)
    with pytest.raises(MeasurementError, match="V_d.*beyond 18 V"):  # 1.5 x 12 V
        as_measurements(good.assign(V_d=20.0), plant=KIND)
    with pytest.raises(MeasurementError, match="missing column.*V_d"):
        as_measurements(good.drop(columns="V_d"), plant=KIND)


def test_the_plants_check_record_passes_the_conformance_checks_for_the_linear_baselines():
    import fdi_bench
    from fdi_bench.detect.checks import run_checks

    for spec in ("kalman", "pi-observer"):
        failed = [r for r in run_checks(fdi_bench.get_detector(spec), plant=KIND) if r.failed]
        assert not failed, failed


def test_the_shared_record_carries_the_plant_and_rebuilds_its_model(trace):
    from fdi_bench.sandbox import transport

    with transport.SharedRecord.of_trace(trace, reuse=False) as record:
        desc = record.descriptor
        assert desc["plant"] == KIND and desc["model"] == MassParams().to_dict()


@pytest.mark.slow
def test_a_suite_runs_the_linear_baselines_on_the_plant(tmp_path, monkeypatch):
    # The plant must be found in every process of the run: the pool's workers and the
    # contestants (which read only the package, the installed packages and the drop-in
    # folders). This module, copied into a drop-in folder, is named in FDI_BENCH_PLANTS.
    import fdi_bench
    from fdi_bench.bench.suite import suite_from_dict

    dropin = tmp_path / "dropin"
    dropin.mkdir()
    shutil.copy(__file__, dropin / "linear_mass_plant.py")
    scenarios = tmp_path / "scenarios"
    scenarios.mkdir()
    (scenarios / "mass-drive-persistent.toml").write_text(SCENARIO_TOML, encoding="utf-8")
    monkeypatch.setenv("FDI_BENCH_DETECTOR_PATH", str(dropin))
    monkeypatch.setenv("FDI_BENCH_SCENARIO_PATH", str(scenarios))
    monkeypatch.setenv(PLANTS_ENV, "fdi_bench.dropin_detectors.linear_mass_plant:PLANT")
    from fdi_bench.resources import refresh_dropins

    refresh_dropins()
    suite = suite_from_dict(
        {
            "id": "mass",
            "description": "the linear baselines on the damped mass",
            "seeds": 1,
            "calibration_seeds": 1,
            "settling": 1.0,
            "transition": 0.5,
            "detectors": ["kalman[q_fault=0.1]", "pi-observer"],
            "evaluators": ["far", "plugins:CopyOfFar"],
            "cases": [{"scenario": "mass-drive-persistent"}],
        },
        source="<test>",
    )
    # The copy of far is a plug-in: it runs in a process of its own, on the scores of
    # the plant's one channel sent through shared memory.
    monkeypatch.syspath_prepend(str(Path(__file__).parent / "hostile_evaluators"))
    res = fdi_bench.run_suite(suite, out=str(tmp_path / "out"), progress=False)
    assert res.meta["plant"] == KIND
    runs = pd.DataFrame(res.runs)
    names = {"kalman[q_fault=0.1]", "pi-observer"}
    rows = {f"{d} + {e}" for d in names for e in ("far", "far-copy")}
    assert set(runs["detector"]) - names - rows <= {"oracle", "no-alarm"}  # the references
    entrants = runs[runs["detector"].isin(names)]
    assert set(entrants["detector"]) == names
    assert (entrants["status"] == "ok").all() and entrants["detected"].all()
    # Its records are named by its one channel, and its confusion classes are its own.
    assert f"threshold_{CHANNEL}" in runs.columns and "threshold_front" not in runs.columns
    assert {f"conf_none_{CHANNEL}", f"conf_{CHANNEL}_{CHANNEL}"} <= set(runs.columns)
    assert not [c for c in runs.columns if "both" in c]
    # Its alarms are one column: faulty samples (the fault lasts to the end of the run)
    # scored in the channel's class, healthy ones in "none", and every sample counted once.
    assert (entrants[f"conf_{CHANNEL}_{CHANNEL}"] > 0).all()
    assert (entrants["conf_none_none"] > 0).all()
    assert (entrants[f"conf_{CHANNEL}_{CHANNEL}"] > entrants[f"conf_{CHANNEL}_none"]).all()
    assert (entrants["conf_none_none"] > entrants[f"conf_none_{CHANNEL}"]).all()
    cells = [f"conf_{a}_{b}" for a in ("none", CHANNEL) for b in ("none", CHANNEL)]
    assert (entrants[cells].sum(axis=1) == entrants[cells].sum(axis=1).iloc[0]).all()
    # The plug-in's rows are the built-in's, timing aside.
    for det in names:
        for level in ("own", "budget"):
            rows = {}
            for ev in ("far", "far-copy"):
                row = runs[(runs["detector"] == f"{det} + {ev}") & (runs["level"] == level)]
                assert len(row) == 1, (det, ev, level)
                rows[ev] = row.drop(columns=["detector", "evaluator", *TIMING_FIELDS]).iloc[0]
            assert rows["far"]["status"] == "ok"
            pd.testing.assert_series_equal(rows["far"], rows["far-copy"], check_names=False)
