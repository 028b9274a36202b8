"""Scenarios: one closed-loop experiment, loaded from a TOML file and validated.

A scenario holds everything :func:`fdi_bench.simulate` needs except the seed: timing,
initial state, gains, the *true* plant and the *model* the controllers (and detectors)
are designed with, actuators, sensors, differentiator and faults. See ``scenarios/`` for
the shipped files and the README for every key.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from fdi_bench.controllers import GAIN_SETS, CTAGains
from fdi_bench.faults import KINDS, MOTORS, Fault
from fdi_bench.plant import Actuator, PlantParams
from fdi_bench.resources import scenario_dirs

__all__ = [
    "Scenario",
    "Sensors",
    "DifferentiatorConfig",
    "ScenarioError",
    "load_scenario",
    "list_scenarios",
    "scenario_from_dict",
]


class ScenarioError(ValueError):
    """A scenario (or suite) file is malformed; the message names the file and key."""

    def __init__(self, source: str, key: str, message: str):
        self.source, self.key, self.detail = source, key, message
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {message}")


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
    """The controllers' differentiator (19): order and L per angle channel."""

    order: int = 3
    L: tuple[float, float, float] = (300.0, 300.0, 300.0)


@dataclass(frozen=True)
class Scenario:
    """A validated closed-loop experiment. Angles in radians, times in seconds."""

    id: str
    description: str = ""
    duration: float = 100.0
    dt: float = 1e-4
    sample_period: float = 1e-4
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

    def to_dict(self) -> dict[str, Any]:
        """The scenario in the TOML file's vocabulary, every value resolved."""
        faults = []
        for f in self.faults:
            d: dict[str, Any] = {"motor": f.motor, "kind": f.kind}
            if f.kind == "intermittent":
                d["intervals"] = [list(iv) for iv in f.intervals]
            else:
                d["start"] = f.start
                if math.isfinite(f.end):
                    d["end"] = f.end
            if f.kind == "bias":
                d["bias"] = f.bias
            else:
                d["gamma"] = f.gamma
            if f.kind == "incipient":
                d["ramp"] = f.ramp
            if f.kind == "oscillatory":
                d["frequency"] = f.frequency
            faults.append(d)
        return {
            "id": self.id,
            "description": self.description,
            "duration": self.duration,
            "dt": self.dt,
            "sample_period": self.sample_period,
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
            },
            "faults": faults,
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


def _did_you_mean(key: str, allowed) -> str:
    close = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


class _Reader:
    """Takes typed values out of one TOML table, naming the file and key path on error."""

    def __init__(self, data: Any, source: str, path: str):
        self.source, self.path = source, path
        if not isinstance(data, dict):
            self.fail("", f"must be a table, got {_typename(data)}")
        self.data = data
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def fail(self, name: str, message: str):
        raise ScenarioError(self.source, self.key(name) if name else self.path, message)

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default=None):
        self.used.add(name)
        return self.data.get(name, default)

    def number(self, name, default, *, low=None, high=None, low_open=False, integer=False):
        if name not in self.data:
            return default
        v = self.raw(name)
        return _check_number(v, self, name, low=low, high=high, low_open=low_open, integer=integer)

    def string(self, name, default, allowed=None):
        if name not in self.data:
            return default
        v = self.raw(name)
        if not isinstance(v, str):
            self.fail(name, f"must be a string, got {_typename(v)}")
        if allowed is not None and v not in allowed:
            self.fail(
                name, f"must be one of {', '.join(allowed)}, got {v!r}" + _did_you_mean(v, allowed)
            )
        return v

    def boolean(self, name, default):
        if name not in self.data:
            return default
        v = self.raw(name)
        if not isinstance(v, bool):
            self.fail(name, f"must be true or false, got {_typename(v)}")
        return v

    def number_list(self, name, default, length, **limits):
        if name not in self.data:
            return default
        v = self.raw(name)
        if not isinstance(v, list) or len(v) != length:
            self.fail(name, f"must be a list of {length} numbers, got {_show(v)}")
        return tuple(_check_number(x, self, f"{name}[{i}]", **limits) for i, x in enumerate(v))

    def finish(self, allowed=None):
        allowed = set(allowed) if allowed is not None else self.used
        for k in self.data:
            if k not in allowed:
                self.fail(
                    k,
                    "unknown key"
                    + _did_you_mean(k, allowed)
                    + f"; allowed: {', '.join(sorted(allowed))}",
                )


def _typename(v) -> str:
    return {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "a table",
    }.get(type(v), type(v).__name__)


def _show(v) -> str:
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


def _check_number(
    v, reader: _Reader, name: str, *, low=None, high=None, low_open=False, integer=False
):
    if isinstance(v, bool) or not isinstance(v, int | float):
        reader.fail(
            name,
            f"must be {'an integer' if integer else 'a number'}, got {_typename(v)} {_show(v)}",
        )
    if integer and not isinstance(v, int):
        reader.fail(name, f"must be an integer, got {v!r}")
    v = int(v) if integer else float(v)
    if not math.isfinite(v):
        reader.fail(name, f"must be a finite number, got {v!r}")
    if low is not None and (v <= low if low_open else v < low):
        reader.fail(name, f"must be {'>' if low_open else '>='} {low}, got {v!r}")
    if high is not None and v > high:
        reader.fail(name, f"must be <= {high}, got {v!r}")
    return v


_SCENARIO_KEYS = (
    "id",
    "description",
    "duration",
    "dt",
    "sample_period",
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
_FAULT_KEYS = {
    "persistent": ("motor", "kind", "gamma", "start", "end"),
    "intermittent": ("motor", "kind", "gamma", "intervals"),
    "incipient": ("motor", "kind", "gamma", "start", "end", "ramp"),
    "oscillatory": ("motor", "kind", "gamma", "start", "end", "frequency"),
    "bias": ("motor", "kind", "bias", "start", "end"),
}


def _params(data, source, path, base: PlantParams) -> PlantParams:
    r = _Reader(data, source, path)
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
                f"{', '.join(GAIN_SETS)}" + _did_you_mean(name, GAIN_SETS),
            )
        return name, GAIN_SETS[name]
    r = _Reader(raw, source, "gains")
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
        r = _Reader(item, source, f"faults[{i}]")
        if "motor" not in r.data:
            r.fail("motor", f"is required; allowed: {', '.join(MOTORS)}")
        motor = r.string("motor", None, allowed=MOTORS)
        kind = r.string("kind", "persistent", allowed=KINDS)
        r.finish(_FAULT_KEYS[kind])
        kw: dict[str, Any] = {"motor": motor, "kind": kind}
        if kind != "bias":
            if "gamma" not in r.data:
                r.fail("gamma", "is required: the remaining efficiency, in (0, 1]")
            kw["gamma"] = r.number("gamma", 1.0, low=0.0, low_open=True, high=1.0)
        else:
            if "bias" not in r.data:
                r.fail("bias", "is required: the additive voltage in volts")
            kw["bias"] = r.number("bias", 0.0)
        if kind == "intermittent":
            iv = r.raw("intervals")
            if not isinstance(iv, list) or not iv:
                r.fail("intervals", "must be a non-empty list of [on, off] pairs in seconds")
            pairs = []
            for j, pair in enumerate(iv):
                if not isinstance(pair, list) or len(pair) != 2:
                    r.fail(f"intervals[{j}]", f"must be an [on, off] pair, got {_show(pair)}")
                a = _check_number(pair[0], r, f"intervals[{j}][0]", low=0.0)
                b = _check_number(pair[1], r, f"intervals[{j}][1]", low=0.0)
                if b <= a:
                    r.fail(f"intervals[{j}]", f"must end after it starts, got [{a}, {b}]")
                if pairs and a < pairs[-1][1]:
                    r.fail(f"intervals[{j}]", "must start after the previous interval ends")
                pairs.append((a, b))
            kw["intervals"] = tuple(pairs)
        else:
            kw["start"] = r.number("start", 0.0, low=0.0)
            end = r.number("end", math.inf, low=0.0)
            if end <= kw["start"]:
                r.fail("end", f"must be after start ({kw['start']}), got {end}")
            kw["end"] = end
        if kind == "incipient":
            kw["ramp"] = r.number("ramp", 0.0, low=0.0)
        if kind == "oscillatory":
            if "frequency" not in r.data:
                r.fail("frequency", "is required: the oscillation frequency in Hz, > 0")
            kw["frequency"] = r.number("frequency", 0.0, low=0.0, low_open=True)
        fault = Fault(**kw)
        first = fault.segments()[0][0]
        if first >= duration:
            key = "intervals" if kind == "intermittent" else "start"
            r.fail(
                key,
                f"the fault starts at {first} s, after the end of the run "
                f"(duration = {duration} s)",
            )
        out.append(fault)
    # Faults on one motor must not overlap in time.
    for motor in MOTORS:
        segs = sorted(
            (a, b, i) for i, f in enumerate(out) if f.motor == motor for a, b in f.segments()
        )
        for (_, b0, i0), (a1, _, i1) in zip(segs, segs[1:], strict=False):
            if a1 < b0 and i0 != i1:
                raise ScenarioError(
                    source,
                    f"faults[{i1}]",
                    f"overlaps faults[{i0}] on the {motor} motor ({a1} s < {b0} s); "
                    "faults on one motor must not overlap",
                )
    return tuple(out)


def scenario_from_dict(
    data: dict[str, Any], source: str = "<memory>", default_id: str | None = None
) -> Scenario:
    """Validate a scenario given as the parsed contents of a TOML file."""
    r = _Reader(data, source, "")
    sid = r.string("id", default_id)
    if not sid:
        r.fail("id", "is required (a short name such as 'paper')")
    description = r.string("description", "")
    duration = r.number("duration", 100.0, low=0.0, low_open=True)
    dt = r.number("dt", 1e-4, low=0.0, low_open=True)
    if dt > duration:
        r.fail("dt", f"must not exceed the duration ({duration} s), got {dt}")
    sample_period = r.number("sample_period", dt, low=0.0, low_open=True)
    ratio = sample_period / dt
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        r.fail("sample_period", f"must be a whole multiple of dt ({dt}), got {sample_period}")
    x0 = r.number_list("initial_state_deg", (3.0, 5.0, -2.0, 0.0, 0.0, 0.0), 6)
    if abs(x0[0]) > 25.0 or abs(x0[1]) > 90.0:
        r.fail(
            "initial_state_deg",
            "elevation must be within +-25 deg and pitch within "
            f"+-90 deg (Table 1), got {list(x0)}",
        )
    gain_set, gains = _gains(r.raw("gains"), source)
    feedback = r.string("feedback", "estimated", allowed=("estimated", "truth"))
    plant = _params(r.raw("plant", {}), source, "plant", PlantParams())
    model = _params(r.raw("model", {}), source, "model", PlantParams())
    if plant.tau_g == 0 or model.tau_g == 0:
        r.fail(
            "plant",
            "masses and lengths give zero gravitational torque tau_g: the "
            "controller and residuals divide by it",
        )
    ra = _Reader(r.raw("actuator", {}), source, "actuator")
    actuator = Actuator(
        mu=ra.number("mu", 0.2, low=0.0), V_max=ra.number("V_max", 12.0, low=0.0, low_open=True)
    )
    ra.finish(("mu", "V_max"))
    rs = _Reader(r.raw("sensors", {}), source, "sensors")
    pulses = rs.number_list("pulses", (4096, 4096, 8192), 3, low=1, integer=True)
    sensors = Sensors(
        noise=rs.number("noise", 3e-4, low=0.0),
        quantization=rs.boolean("quantization", False),
        pulses=tuple(int(p) for p in pulses),
        gyros=rs.boolean("gyros", False),
        gyro_noise=rs.number("gyro_noise", 1e-3, low=0.0),
    )
    rs.finish(("noise", "quantization", "pulses", "gyros", "gyro_noise"))
    rd = _Reader(r.raw("differentiator", {}), source, "differentiator")
    order = rd.number("order", 3, low=1, high=5, integer=True)
    L_raw = rd.raw("L", 300.0)
    if isinstance(L_raw, list):
        L = rd.number_list("L", None, 3, low=0.0, low_open=True)
    else:
        L = (rd.number("L", 300.0, low=0.0, low_open=True),) * 3
    rd.finish(("order", "L"))
    faults = _faults(r.raw("faults"), source, duration)
    r.finish(_SCENARIO_KEYS)
    return Scenario(
        id=sid,
        description=description,
        duration=duration,
        dt=dt,
        sample_period=sample_period,
        initial_state_deg=tuple(x0),
        gain_set=gain_set,
        gains=gains,
        feedback=feedback,
        plant=plant,
        model=model,
        actuator=actuator,
        sensors=sensors,
        differentiator=DifferentiatorConfig(order=order, L=tuple(L)),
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
                "of the scenario" + _did_you_mean(part, node),
            )
        node = nxt
    node[parts[-1]] = value


def toml_index(dirs) -> dict[str, Path]:
    """``{stem: path}`` of the ``*.toml`` files in ``dirs``; the first folder wins."""
    found: dict[str, Path] = {}
    for d in dirs:
        if d.is_dir():
            for p in sorted(d.glob("*.toml")):
                found.setdefault(p.stem, p)
    return found


def read_toml(id_or_path: str | Path, index: dict[str, Path], what: str) -> tuple[Path, dict]:
    """Find a TOML file by id in ``index`` (or take the path) and parse it.

    Raises
    ------
    ScenarioError
        For an unknown id, an unreadable file, or a TOML syntax error.
    """
    text = str(id_or_path)
    path = Path(text)
    if not (text.endswith(".toml") or path.is_file()):
        if text not in index:
            raise ScenarioError(
                text,
                "",
                f"unknown {what}"
                + _did_you_mean(text, index)
                + f"; available: {', '.join(sorted(index)) or 'none'}",
            )
        path = index[text]
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(str(path), "", f"cannot read the file: {exc.strerror}") from None
    try:
        return path, tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ScenarioError(str(path), "", "is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "", f"TOML syntax error: {exc}") from None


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
