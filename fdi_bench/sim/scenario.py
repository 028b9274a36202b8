"""Scenarios: one closed-loop experiment, loaded from a TOML file and validated.

A scenario holds everything :func:`fdi_bench.simulate` needs except the seed: its plant
(``[plant] kind``, the helicopter by default), timing, initial state, gains, the *true*
plant's parameters and the *model* the controllers (and detectors) are designed with,
actuators, sensors, differentiator and faults. What depends on the plant (parameters, gain
sets, the state's length, the workspace, channel names) is checked against it. See
``scenarios/`` for the shipped files and the README for every key.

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
from fdi_bench.sim.faults import FAULT_KINDS, Fault
from fdi_bench.sim.plant import DEFAULT_PLANT, Actuator, Plant, get_plant, param_names, plant_kinds
from fdi_bench.sim.randomness import generator
from fdi_bench.sim.signals import SignalSpec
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
    pulses: tuple[int, ...] = (4096, 4096, 8192)  # per revolution, per output
    gyros: bool = False
    gyro_noise: float = 1e-3  # rad/s, half-width


@dataclass(frozen=True)
class DifferentiatorConfig:
    """The controllers' differentiator (19): order, L per angle channel, and how it is
    advanced per sample (``euler``, the paper's; ``livne-levant``; ``implicit``)."""

    order: int = 3
    L: tuple[float, ...] = (300.0, 300.0, 300.0)  # per output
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
    kind: str = DEFAULT_PLANT  # the plant's kind, ``[plant] kind``
    duration: float = 100.0
    dt: float = 1e-4
    sample_period: float = 1e-4
    plant_integrator: str = "euler"  # or "rk4": the plant only, at dt
    # None: the plant's defaults (its initial state, first gain set, parameters).
    initial_state_deg: tuple[float, ...] | None = None
    gain_set: str | None = None
    gains: Any = None
    feedback: str = "estimated"
    plant: Any = None  # the true plant's parameters, the plant's ``params`` type
    model: Any = None  # the design model's, the same type
    actuator: Actuator = Actuator()
    sensors: Sensors = Sensors()
    differentiator: DifferentiatorConfig = DifferentiatorConfig()
    faults: tuple[Fault, ...] = ()
    ranges: tuple[Range, ...] = ()
    # Fault tables that hold ranges, as written (JSON), so that e.g. a ``duration``
    # follows its drawn ``start``: (index, table).
    ranged_faults: tuple[tuple[int, str], ...] = ()
    source: str = field(default="<memory>", compare=False)

    def __post_init__(self):
        system = self.system
        for name, default in (
            ("initial_state_deg", lambda: tuple(system.initial_state_deg)),
            ("gain_set", lambda: system.default_gain_set),
            ("gains", lambda: system.gain_sets[self.gain_set]),
            ("plant", system.params),
            ("model", system.params),
        ):
            if getattr(self, name) is None:
                object.__setattr__(self, name, default())

    @property
    def system(self) -> Plant:
        """The plant object this scenario runs (:func:`fdi_bench.sim.plant.get_plant`)."""
        return get_plant(self.kind)

    @property
    def spec(self) -> SignalSpec:
        """The plant's signal spec: outputs, rates, channels and their names."""
        return self.system.spec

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
        motors = self.spec.motors
        return sorted(events, key=lambda e: (e.start, motors.index(e.motor)))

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
            # The default kind is left out, so the helicopter's scenarios keep the
            # content (record keys, held-out draws) they had before plants had kinds.
            "plant": ({} if self.kind == DEFAULT_PLANT else {"kind": self.kind})
            | self.plant.to_dict(),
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
        """A new scenario with dotted-key changes, e.g. ``{"model.J_eps": 0.8}``, validated."""
        data = self.to_dict()
        for dotted, value in changes.items():
            _set_dotted(data, dotted, value, source or self.source)
        return scenario_from_dict(data, source=source or self.source)

    def quanta(self) -> np.ndarray:
        """Encoder resolution per angle in radians (0 where quantization is off)."""
        if not self.sensors.quantization:
            return np.zeros(len(self.spec.outputs))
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


def _kind(raw, source: str) -> str:
    """The plant's kind, from the ``[plant]`` table (the helicopter by default)."""
    if not isinstance(raw, dict):
        return DEFAULT_PLANT  # none given; _params reports a table of the wrong type
    return TableReader(raw, source, "plant").string("kind", DEFAULT_PLANT, allowed=plant_kinds())


def _params(data, source, path, system: Plant, own: tuple[str, ...] = ()):
    r = TableReader(data, source, path)
    base = system.params()
    names = param_names(system.params)
    values = {name: r.number(name, getattr(base, name), low=0.0, low_open=True) for name in names}
    r.finish((*own, *names))
    return system.params(**values)


def _gains(raw, source, system: Plant) -> tuple[str, Any]:
    sets = system.gain_sets
    default = system.default_gain_set
    if isinstance(raw, str) or raw is None:
        name = raw or default
        if name not in sets:
            raise ScenarioError(
                source,
                "gains",
                f"unknown gain set {name!r}; allowed: "
                f"{', '.join(sets)}" + did_you_mean(name, sets),
            )
        return name, sets[name]
    r = TableReader(raw, source, "gains")
    name = r.string("set", default, allowed=tuple(sets))
    base = sets[name]
    names = [f.name for f in fields(base)]
    values = {n: r.number(n, getattr(base, n), low=0.0) for n in names}
    r.finish(["set", *names])
    gains = type(base)(**values)
    bad = system.check_gains(gains)
    if bad is not None:
        r.fail(*bad)
    return name, gains


def _faults(raw, source, duration, motors: tuple[str, ...]) -> tuple[Fault, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise ScenarioError(source, "faults", "must be an array of tables ([[faults]])")
    out = []
    for i, item in enumerate(raw):
        r = TableReader(item, source, f"faults[{i}]")
        if "motor" not in r.data:
            r.fail("motor", f"is required; allowed: {', '.join(motors)}")
        motor = r.string("motor", None, allowed=motors)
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
    _check_overlaps(out, source, motors)
    return tuple(out)


def _check_overlaps(faults: list[Fault], source: str, motors: tuple[str, ...]) -> None:
    """Faults on one motor must not overlap in time."""
    for motor in motors:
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


def _initial_state(r: TableReader, system: Plant) -> tuple[float, ...]:
    default = system.initial_state_deg
    x0 = r.number_list("initial_state_deg", default, len(default))
    why = system.check_initial_state(x0)
    if why is not None:
        r.fail("initial_state_deg", why)
    return tuple(x0)


def _plants(r: TableReader, source: str, system: Plant) -> dict[str, Any]:
    plant = _params(r.raw("plant", {}), source, "plant", system, own=("kind",))
    model = _params(r.raw("model", {}), source, "model", system)
    why = system.check_params(plant) or system.check_params(model)
    if why is not None:
        r.fail("plant", why)
    return {"plant": plant, "model": model}


def _actuator(raw, source: str, system: Plant) -> Actuator:
    ra = TableReader(raw, source, "actuator")
    base = system.actuator
    actuator = Actuator(
        mu=ra.number("mu", base.mu, low=0.0),
        V_max=ra.number("V_max", base.V_max, low=0.0, low_open=True),
    )
    ra.finish(("mu", "V_max"))
    return actuator


def _sensors(raw, source: str, system: Plant) -> Sensors:
    rs = TableReader(raw, source, "sensors")
    pulses = rs.number_list("pulses", system.pulses, len(system.pulses), low=1, integer=True)
    sensors = Sensors(
        noise=rs.number("noise", 3e-4, low=0.0, high=1.0),
        quantization=rs.boolean("quantization", False),
        pulses=tuple(int(p) for p in pulses),
        gyros=rs.boolean("gyros", False),
        gyro_noise=rs.number("gyro_noise", 1e-3, low=0.0, high=100.0),
    )
    rs.finish(("noise", "quantization", "pulses", "gyros", "gyro_noise"))
    return sensors


def _differentiator(raw, source: str, n_outputs: int) -> DifferentiatorConfig:
    rd = TableReader(raw, source, "differentiator")
    order = rd.number("order", 3, low=1, high=5, integer=True)
    if isinstance(rd.raw("L", 300.0), list):
        L = rd.number_list("L", None, n_outputs, low=0.0, low_open=True)
    else:
        L = (rd.number("L", 300.0, low=0.0, low_open=True),) * n_outputs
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
    kind = _kind(r.raw("plant"), source)
    system = get_plant(kind)
    timing = _timing(r)
    integrator = r.string("plant_integrator", "euler", allowed=PLANT_INTEGRATORS)
    x0 = _initial_state(r, system)
    gain_set, gains = _gains(r.raw("gains"), source, system)
    feedback = r.string("feedback", "estimated", allowed=("estimated", "truth"))
    plants = _plants(r, source, system)
    actuator = _actuator(r.raw("actuator", {}), source, system)
    sensors = _sensors(r.raw("sensors", {}), source, system)
    differentiator = _differentiator(r.raw("differentiator", {}), source, len(system.spec.outputs))
    faults = _faults(r.raw("faults"), source, timing["duration"], system.spec.motors)
    r.finish(_SCENARIO_KEYS)
    return Scenario(
        id=sid,
        description=description,
        kind=kind,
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
