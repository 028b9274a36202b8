"""A plant's signals, named once: outputs, rates, inputs and fault channels.

Everything that spells a plant's signal (measurement columns, labels, confusion classes,
estimate names, axis labels with units) derives it from the plant's :class:`SignalSpec`
(:attr:`fdi_bench.sim.plant.Plant.spec`), so that a second plant is a second spec, not
edits across the package.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Signal", "Channel", "SignalSpec"]


@dataclass(frozen=True)
class Signal:
    """One named signal: its SI unit, a label for figures and the unit figures show it in."""

    name: str
    unit: str
    label: str = ""
    shown: str = ""

    def axis_label(self) -> str:
        """``label [unit]`` in the unit figures use."""
        return f"{self.label or self.name} [{self.shown or self.unit}]"


@dataclass(frozen=True)
class Channel:
    """A fault channel: one actuator that can fail, and the input that drives it."""

    name: str  # the channel's name in scores, classes and fault tables
    short: str  # its short form in truth columns (gamma_<short>)
    input: str  # the input's column name


@dataclass(frozen=True)
class SignalSpec:
    """Names, units and roles of a plant's signals; every column name derives from it.

    ``outputs`` are what sensors measure, ``rates`` their derivatives (rate gyros where
    fitted; the state is the outputs then the rates), ``channels`` the fault channels,
    one per input. A detector gives one score per channel, ``r_<channel>``, in
    ``score_unit``, and estimates ``dV_<channel>`` in the inputs' unit. ``classes`` names
    every subset of faulty channels by bit pattern (``none``, the channel names, joined
    with ``+``) unless the plant names them itself.
    """

    plant: str
    outputs: tuple[Signal, ...]
    rates: tuple[Signal, ...]
    channels: tuple[Channel, ...]
    input_unit: str = "V"
    score_unit: str = "V"
    classes: tuple[str, ...] = field(default=())

    def __post_init__(self):
        if not self.classes:  # every subset of faulty channels, by bit pattern
            names = [c.name for c in self.channels]
            out = []
            for bits in range(2 ** len(names)):
                on = [n for i, n in enumerate(names) if bits >> i & 1]
                out.append("+".join(on) or "none")
            object.__setattr__(self, "classes", tuple(out))

    # -- names derived from the spec ------------------------------------------------------

    @property
    def motors(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.channels)

    @property
    def states(self) -> tuple[str, ...]:
        return tuple(s.name for s in (*self.outputs, *self.rates))

    @property
    def measured_columns(self) -> tuple[str, ...]:
        return tuple(f"{s.name}_meas" for s in self.outputs)

    @property
    def rate_columns(self) -> tuple[str, ...]:
        return tuple(f"{s.name}_meas" for s in self.rates)

    @property
    def input_columns(self) -> tuple[str, ...]:
        return tuple(c.input for c in self.channels)

    @property
    def rig_columns(self) -> tuple[str, ...]:
        """What a rig logs and a detector may read: time, measured outputs, inputs."""
        return ("t", *self.measured_columns, *self.input_columns)

    @property
    def score_names(self) -> tuple[str, ...]:
        return tuple(f"r_{c.name}" for c in self.channels)

    @property
    def estimate_names(self) -> tuple[str, ...]:
        return tuple(f"dV_{c.name}" for c in self.channels)

    def index(self, channel: str) -> int:
        """Position of a channel by name; ValueError naming the allowed ones."""
        for i, c in enumerate(self.channels):
            if c.name == channel:
                return i
        raise ValueError(f"motor must be one of {', '.join(self.motors)}, got {channel!r}")

    def truth_columns(self, what: str) -> tuple[str, ...]:
        """Per-channel truth columns of a trace table: ``applied`` (the input reaching the
        actuator), ``gamma``, ``bias`` or ``fault``."""
        if what == "applied":
            return tuple(f"{c.input}_applied" for c in self.channels)
        return tuple(f"{what}_{c.short}" for c in self.channels)
