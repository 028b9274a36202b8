"""Scenarios: one closed-loop experiment, loaded from a TOML file and validated.

A scenario holds everything :func:`fdi_bench.simulate` needs except the seed: timing,
initial state, gains, the *true* plant and the *model* the controllers (and detectors)
are designed with, actuators, sensors, differentiator and faults. See ``scenarios/`` for
the shipped files and the README for every key.

Fault times and sizes and the initial angles may be ranges, ``{uniform = [low, high]}``,
drawn per seed (:meth:`Scenario.drawn`): from the seed alone for the public draws, or from
the seed and a secret salt for held-out draws that no contestant can know in advance.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from fdi_bench.resources import scenario_dirs
from fdi_bench.sim.controllers import GAIN_SETS, CTAGains
from fdi_bench.sim.faults import FAULT_KINDS, MOTORS, Fault
from fdi_bench.sim.plant import Actuator, PlantParams
from fdi_bench.sim.randomness import generator
from fdi_bench.tomlfile import ScenarioError, TableReader, read_toml, toml_index
from fdi_bench.validation import cut, did_you_mean, env_limit, show

__all__ = [
    "ID_RULE",
    "check_id",
    "Range",
    "Scenario",
    "Sensors",
    "DifferentiatorConfig",
    "ScenarioError",
    "load_scenario",
    "list_scenarios",
    "scenario_from_dict",
]


@dataclass(frozen=True)
class Sensors:
    """Measurement chain: bounded uniform noise, optional encoders and rate gyros."""

    noise: float = 3e-4  # rad, half-width of the uniform noise on each angle
    quantization: bool = False
    pulses: tuple[int, int, int] = (4096, 4096, 8192)  # Section 7, per revolution
    gyros: bool = False
    gyro_noise: float = 1e-3  # rad/s, half-width


@dataclass(frozen=True)
class DifferentiatorConfig:
    """The controllers' differentiator (19): order, L per angle channel, and how it is
    advanced per sample (``euler``, the paper's; ``livne-levant``; ``implicit``)."""

    order: int = 3
    L: tuple[float, float, float] = (300.0, 300.0, 300.0)
    discretization: str = "euler"


@dataclass(frozen=True)
class Range:
    """A value drawn per seed, uniform on [low, high], at ``path`` in the scenario's
    dictionary (e.g. ``("faults", 0, "start")``)."""

    path: tuple
    low: float
    high: float

    @property
    def key(self) -> str:
        out = ""
        for part in self.path:
            out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
        return out


# Stream of the draws, apart from the measurement noise drawn from the same seed.
_DRAW_STREAM = 0x5EED_D2A3


@dataclass(frozen=True)
class Scenario:
    """A validated closed-loop experiment. Angles in radians, times in seconds."""

    id: str
    description: str = ""
    duration: float = 100.0
    dt: float = 1e-4
    sample_period: float = 1e-4
    plant_integrator: str = "euler"  # or "rk4": the plant only, at dt
    initial_state_deg: tuple[float, ...] = (3.0, 5.0, -2.0, 0.0, 0.0, 0.0)
    gain_set: str = "simulation"
    gains: CTAGains = GAIN_SETS["simulation"]
    feedback: str = "estimated"
    plant: PlantParams = PlantParams()
    model: PlantParams = PlantParams()
    actuator: Actuator = Actuator()
    sensors: Sensors = Sensors()
    differentiator: DifferentiatorConfig = DifferentiatorConfig()
    faults: tuple[Fault, ...] = ()
    ranges: tuple[Range, ...] = ()
    # Fault tables that hold ranges, as written (JSON), so that e.g. a ``duration``
    # follows its drawn ``start``: (index, table).
    ranged_faults: tuple[tuple[int, str], ...] = ()
    source: str = field(default="<memory>", compare=False)

    @property
    def initial_state(self) -> tuple[float, ...]:
        """Initial state in radians and rad/s (the file gives degrees)."""
        return tuple(math.radians(v) for v in self.initial_state_deg)

    @property
    def n_steps(self) -> int:
        """Plant integration steps."""
        return int(round(self.duration / self.dt))

    @property
    def ratio(self) -> int:
        """Plant steps per controller sample."""
        return int(round(self.sample_period / self.dt))

    @property
    def n_samples(self) -> int:
        return -(-self.n_steps // self.ratio)

    def fault_events(self):
        """Every fault interval, sorted by start time."""
        events = [e for f in self.faults for e in f.events()]
        return sorted(events, key=lambda e: (e.start, MOTORS.index(e.motor)))

    def drawn(self, seed: int, salt: int | None = None) -> Scenario:
        """This scenario with every range drawn: from ``seed`` alone (public draws) or
        from ``seed`` and a secret ``salt`` (held-out draws). Without ranges: itself."""
        if not self.ranges:
            return self
        content = None if salt is None else self.content()
        rng = generator([_DRAW_STREAM, int(seed)], salt, content)
        data = self.to_dict()
        for r in self.ranges:
            _put(data, r.path, float(rng.uniform(r.low, r.high)))
        return scenario_from_dict(data, source=self.source)

    def drawn_values(self, ranges: tuple[Range, ...]) -> dict[str, float]:
        """What this (drawn) scenario holds where ``ranges`` (its source's) are, by key:
        ``{"faults[0].start": 31.4, ...}``."""
        data, out = self.to_dict(), {}
        for r in ranges:
            node = data
            try:
                for part in r.path:
                    node = node[part]
                out[r.key] = float(node)
            except (KeyError, IndexError, TypeError, ValueError):  # not a value there
                continue
        return out

    def to_dict(self) -> dict[str, Any]:
        """The scenario in the TOML file's vocabulary, every value resolved (a range as
        its ``{uniform = [low, high]}`` table)."""
        data = self._values()
        for i, table in self.ranged_faults:
            data["faults"][i] = json.loads(table)
        for r in self.ranges:
            if r.path[0] != "faults":
                _put(data, r.path, {"uniform": [r.low, r.high]})
        return data

    def content(self) -> dict[str, Any]:
        """What determines its trace: :meth:`to_dict` without its id and description."""
        d = self.to_dict()
        del d["id"], d["description"]
        return d

    def _values(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "description": self.description,
            "duration": self.duration,
            "dt": self.dt,
            "sample_period": self.sample_period,
            "plant_integrator": self.plant_integrator,
            "initial_state_deg": list(self.initial_state_deg),
            "gains": {"set": self.gain_set, **self.gains.to_dict()},
            "feedback": self.feedback,
            "plant": self.plant.to_dict(),
            "model": self.model.to_dict(),
            "actuator": {"mu": self.actuator.mu, "V_max": self.actuator.V_max},
            "sensors": {
                "noise": self.sensors.noise,
                "quantization": self.sensors.quantization,
                "pulses": list(self.sensors.pulses),
                "gyros": self.sensors.gyros,
                "gyro_noise": self.sensors.gyro_noise,
            },
            "differentiator": {
                "order": self.differentiator.order,
                "L": list(self.differentiator.L),
                "discretization": self.differentiator.discretization,
            },
            "faults": [f.to_dict() for f in self.faults],
        }

    def with_changes(self, changes: dict[str, Any], source: str | None = None) -> Scenario:
        """A new scenario with dotted-key changes, e.g. ``{"model.K_f": 0.4}``, validated."""
        data = self.to_dict()
        for dotted, value in changes.items():
            _set_dotted(data, dotted, value, source or self.source)
        return scenario_from_dict(data, source=source or self.source)

    def quanta(self) -> np.ndarray:
        """Encoder resolution per angle in radians (0 where quantization is off)."""
        if not self.sensors.quantization:
            return np.zeros(3)
        return np.array([2.0 * math.pi / p for p in self.sensors.pulses])


# ---------------------------------------------------------------------------------------
# Validation

_SCENARIO_KEYS = (
    "id",
    "description",
    "duration",
    "dt",
    "sample_period",
    "plant_integrator",
    "initial_state_deg",
    "gains",
    "feedback",
    "plant",
    "model",
    "actuator",
    "sensors",
    "differentiator",
    "faults",
)


def _params(data, source, path, base: PlantParams) -> PlantParams:
    r = TableReader(data, source, path)
    values = {
        name: r.number(name, getattr(base, name), low=0.0, low_open=True)
        for name in PlantParams.names()
    }
    r.finish(PlantParams.names())
    return PlantParams(**values)


def _gains(raw, source) -> tuple[str, CTAGains]:
    if isinstance(raw, str) or raw is None:
        name = raw or "simulation"
        if name not in GAIN_SETS:
            raise ScenarioError(
                source,
                "gains",
                f"unknown gain set {name!r}; allowed: "
                f"{', '.join(GAIN_SETS)}" + did_you_mean(name, GAIN_SETS),
            )
        return name, GAIN_SETS[name]
    r = TableReader(raw, source, "gains")
    name = r.string("set", "simulation", allowed=tuple(GAIN_SETS))
    base = GAIN_SETS[name]
    names = [f.name for f in fields(CTAGains)]
    values = {}
    for n in names:
        values[n] = r.number(n, getattr(base, n), low=0.0)
    if values["c"] <= 0:
        r.fail("c", f"must be > 0, got {values['c']!r}")
    r.finish(["set", *names])
    return name, CTAGains(**values)


def _faults(raw, source, duration) -> tuple[Fault, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise ScenarioError(source, "faults", "must be an array of tables ([[faults]])")
    out = []
    for i, item in enumerate(raw):
        r = TableReader(item, source, f"faults[{i}]")
        if "motor" not in r.data:
            r.fail("motor", f"is required; allowed: {', '.join(MOTORS)}")
        motor = r.string("motor", None, allowed=MOTORS)
        kind = r.string("kind", "persistent", allowed=tuple(FAULT_KINDS))
        cls = FAULT_KINDS[kind]
        r.finish(("motor", "kind", *cls.keys))
        fault = cls.from_table(r, motor)
        first = fault.segments()[0][0]
        if first >= duration:
            r.fail(
                "intervals" if "intervals" in cls.keys else "start",
                f"the fault starts at {first} s, after the end of the run "
                f"(duration = {duration} s)",
            )
        out.append(fault)
    _check_overlaps(out, source)
    return tuple(out)


def _check_overlaps(faults: list[Fault], source: str) -> None:
    """Faults on one motor must not overlap in time."""
    for motor in MOTORS:
        segs = sorted(
            (a, b, i) for i, f in enumerate(faults) if f.motor == motor for a, b in f.segments()
        )
        for (_, b0, i0), (a1, _, i1) in zip(segs, segs[1:], strict=False):
            if a1 < b0 and i0 != i1:
                raise ScenarioError(
                    source,
                    f"faults[{i1}]",
                    f"overlaps faults[{i0}] on the {motor} motor ({a1} s < {b0} s); "
                    "faults on one motor must not overlap",
                )


# Bytes one trace needs per plant step (fault profiles, time) and per sample (noise,
# states, measurements, inputs, scores), roughly: what simulate() and scoring allocate.
BYTES_PER_STEP = 48
BYTES_PER_SAMPLE = 256
MAX_TRACE_BYTES = 4 << 30  # FDI_BENCH_MAX_TRACE_BYTES raises it
PLANT_INTEGRATORS = ("euler", "rk4")


def max_trace_bytes() -> int:
    return env_limit("FDI_BENCH_MAX_TRACE_BYTES", MAX_TRACE_BYTES)


def _timing(r: TableReader) -> dict[str, float]:
    duration = r.number("duration", 100.0, low=0.0, low_open=True)
    dt = r.number("dt", 1e-4, low=0.0, low_open=True)
    if dt > duration:
        r.fail("dt", f"must not exceed the duration ({duration} s), got {dt}")
    sample_period = r.number("sample_period", dt, low=0.0, low_open=True)
    steps = duration / dt
    ratio = sample_period / dt
    if (
        not math.isfinite(ratio)
        or abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio)
        or (round(ratio) < 1)
    ):
        r.fail("sample_period", f"must be a whole multiple of dt ({dt}), got {sample_period}")
    # Before any allocation: what the run would need, against the limit.
    need = steps * BYTES_PER_STEP + steps / round(ratio) * BYTES_PER_SAMPLE
    limit = max_trace_bytes()
    if not math.isfinite(need) or need > limit:
        r.fail(
            "duration",
            f"a run of {duration:g} s at dt = {dt:g} s ({steps:.3g} steps) needs about "
            f"{need / 2**30:.3g} GiB, over the limit of {limit / 2**30:.3g} GiB "
            "(FDI_BENCH_MAX_TRACE_BYTES raises it)",
        )
    return {"duration": duration, "dt": dt, "sample_period": sample_period}


def _initial_state(r: TableReader) -> tuple[float, ...]:
    x0 = r.number_list("initial_state_deg", (3.0, 5.0, -2.0, 0.0, 0.0, 0.0), 6)
    if abs(x0[0]) > 25.0 or abs(x0[1]) > 90.0:
        r.fail(
            "initial_state_deg",
            "elevation must be within +-25 deg and pitch within "
            f"+-90 deg (Table 1), got {list(x0)}",
        )
    return tuple(x0)


def _plants(r: TableReader, source: str) -> dict[str, PlantParams]:
    plant = _params(r.raw("plant", {}), source, "plant", PlantParams())
    model = _params(r.raw("model", {}), source, "model", PlantParams())
    if plant.tau_g == 0 or model.tau_g == 0:
        r.fail(
            "plant",
            "masses and lengths give zero gravitational torque tau_g: the "
            "controller and residuals divide by it",
        )
    return {"plant": plant, "model": model}


def _actuator(raw, source: str) -> Actuator:
    ra = TableReader(raw, source, "actuator")
    actuator = Actuator(
        mu=ra.number("mu", 0.2, low=0.0), V_max=ra.number("V_max", 12.0, low=0.0, low_open=True)
    )
    ra.finish(("mu", "V_max"))
    return actuator


def _sensors(raw, source: str) -> Sensors:
    rs = TableReader(raw, source, "sensors")
    pulses = rs.number_list("pulses", (4096, 4096, 8192), 3, low=1, integer=True)
    sensors = Sensors(
        noise=rs.number("noise", 3e-4, low=0.0, high=1.0),
        quantization=rs.boolean("quantization", False),
        pulses=tuple(int(p) for p in pulses),
        gyros=rs.boolean("gyros", False),
        gyro_noise=rs.number("gyro_noise", 1e-3, low=0.0, high=100.0),
    )
    rs.finish(("noise", "quantization", "pulses", "gyros", "gyro_noise"))
    return sensors


def _differentiator(raw, source: str) -> DifferentiatorConfig:
    rd = TableReader(raw, source, "differentiator")
    order = rd.number("order", 3, low=1, high=5, integer=True)
    if isinstance(rd.raw("L", 300.0), list):
        L = rd.number_list("L", None, 3, low=0.0, low_open=True)
    else:
        L = (rd.number("L", 300.0, low=0.0, low_open=True),) * 3
    from fdi_bench.sim.differentiator import DISCRETIZATIONS

    disc = rd.string("discretization", "euler", allowed=DISCRETIZATIONS)
    rd.finish(("order", "L", "discretization"))
    return DifferentiatorConfig(order=order, L=tuple(L), discretization=disc)


def _put(data, path: tuple, value) -> None:
    node = data
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value


def _range_of(value, source: str, key: str) -> tuple[float, float] | None:
    """``(low, high)`` if ``value`` is a ``{uniform = [low, high]}`` table."""
    if not (isinstance(value, dict) and "uniform" in value):
        return None
    bounds = value["uniform"]
    if (
        len(value) != 1
        or not isinstance(bounds, list)
        or len(bounds) != 2
        or not all(isinstance(b, int | float) and not isinstance(b, bool) for b in bounds)
        or not all(math.isfinite(b) for b in bounds)
        or bounds[0] > bounds[1]
    ):
        raise ScenarioError(
            source,
            key,
            f"a range is {{uniform = [low, high]}} with low <= high, got {show(value)}",
        )
    return float(bounds[0]), float(bounds[1])


def _find_ranges(node, path: tuple, source: str, allowed: bool) -> list[Range]:
    """Every range table under ``node``; only fault fields and initial angles may be."""
    found = []
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for k, v in items:
        p = (*path, k)
        inside = allowed or p[:1] == ("initial_state_deg",) or p[:1] == ("faults",)
        bounds = _range_of(v, source, Range(p, 0, 0).key)
        if bounds is not None:
            if not inside or len(p) < 2:
                raise ScenarioError(
                    source,
                    Range(p, 0, 0).key,
                    "ranges ({uniform = [low, high]}) are allowed for fault times and sizes "
                    "and initial angles only",
                )
            found.append(Range(p, *bounds))
        elif isinstance(v, dict | list):
            found += _find_ranges(v, p, source, inside)
    return found


# Ids name files, figures and records: a safe alphabet and length (``~`` joins a
# calibration mode to the id it calibrates, e.g. ``paper~nominal``).
_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+~-]{0,99}")
ID_RULE = "1 to 100 letters, digits, '.', '_', '+', '-' or '~', starting with a letter or digit"


def check_id(r: TableReader, value: str) -> None:
    """Fail at ``id`` unless ``value`` follows :data:`ID_RULE`."""
    if not _ID.fullmatch(value):
        r.fail("id", f"must be {ID_RULE} (it names files and records), got {cut(value, 60)!r}")


def scenario_from_dict(
    data: dict[str, Any], source: str = "<memory>", default_id: str | None = None
) -> Scenario:
    """Validate a scenario given as the parsed contents of a TOML file.

    Ranges must give a valid scenario at both ends (every fault inside the run, no
    overlaps): the scenario is validated with every range at its low and at its high
    value.
    """
    if not isinstance(data, dict):
        return _concrete(data, source, default_id)
    ranges = tuple(_find_ranges(data, (), source, False))
    if not ranges:
        return _concrete(data, source, default_id)
    import copy

    ends = []
    for end in (0, 1):
        d = copy.deepcopy(data)
        for r in ranges:
            _put(d, r.path, (r.low, r.high)[end])
        ends.append(_concrete(d, source, default_id))
    ranged = sorted({r.path[1] for r in ranges if r.path[0] == "faults"})
    tables = tuple((i, json.dumps(data["faults"][i], sort_keys=True)) for i in ranged)
    return dataclasses.replace(ends[0], ranges=ranges, ranged_faults=tables)


def _concrete(
    data: dict[str, Any], source: str = "<memory>", default_id: str | None = None
) -> Scenario:
    r = TableReader(data, source, "")
    sid = r.string("id", default_id)
    if not sid:
        r.fail("id", "is required (a short name such as 'paper')")
    check_id(r, sid)
    description = r.string("description", "")
    timing = _timing(r)
    integrator = r.string("plant_integrator", "euler", allowed=PLANT_INTEGRATORS)
    x0 = _initial_state(r)
    gain_set, gains = _gains(r.raw("gains"), source)
    feedback = r.string("feedback", "estimated", allowed=("estimated", "truth"))
    plants = _plants(r, source)
    actuator = _actuator(r.raw("actuator", {}), source)
    sensors = _sensors(r.raw("sensors", {}), source)
    differentiator = _differentiator(r.raw("differentiator", {}), source)
    faults = _faults(r.raw("faults"), source, timing["duration"])
    r.finish(_SCENARIO_KEYS)
    return Scenario(
        id=sid,
        description=description,
        **timing,
        plant_integrator=integrator,
        initial_state_deg=x0,
        gain_set=gain_set,
        gains=gains,
        feedback=feedback,
        **plants,
        actuator=actuator,
        sensors=sensors,
        differentiator=differentiator,
        faults=faults,
        source=source,
    )


def _set_dotted(data: dict, dotted: str, value, source: str):
    parts = dotted.split(".")
    node = data
    for i, part in enumerate(parts[:-1]):
        if part.startswith("faults[") and part.endswith("]"):
            idx = part[len("faults[") : -1]
            if not idx.isdigit() or int(idx) >= len(data.get("faults", [])):
                raise ScenarioError(source, dotted, f"no such fault {part!r}")
            node = node["faults"][int(idx)]
            continue
        nxt = node.get(part)
        if not isinstance(nxt, dict):
            raise ScenarioError(
                source,
                dotted,
                f"{'.'.join(parts[: i + 1])!r} is not a table "
                "of the scenario" + did_you_mean(part, node),
            )
        node = nxt
    node[parts[-1]] = value


def list_scenarios() -> list[str]:
    """Ids of the scenarios found in the scenario folders."""
    return sorted(toml_index(scenario_dirs()))


def load_scenario(id_or_path: str | Path) -> Scenario:
    """Load and validate a scenario by id (``"paper"``) or by path to a TOML file.

    Raises
    ------
    ScenarioError
        With the file, the key and what is allowed, for any malformed input.
    """
    if isinstance(id_or_path, Scenario):
        return id_or_path
    path, data = read_toml(id_or_path, toml_index(scenario_dirs()), "scenario id")
    return scenario_from_dict(data, source=str(path), default_id=path.stem)
