"""A plant as one object: :class:`Plant`, and the registry that finds one by its kind.

A plant holds what fdi-bench simulates and what its detectors are told: the signal spec
(outputs, rates, actuator channels and their names), the parameters with their defaults,
the dynamics written once, the workspace, the actuators, the sensors' defaults, the
controller family with its gain sets, and the closed loop that runs them. A scenario names
its plant in its ``[plant]`` table (``kind = "helicopter"``, the default); everything
downstream asks the plant, never a plant's name, for shapes and names.

The built-in plants live in ``fdi_bench/plants/<kind>/``, one folder each; another is
registered with :func:`register_plant` (in the module that defines it, or a module the
workers import).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Protocol

import numpy as np

from fdi_bench.sim.signals import SignalSpec

__all__ = [
    "Actuator",
    "Plant",
    "PlantRun",
    "DEFAULT_PLANT",
    "register_plant",
    "get_plant",
    "plant_kinds",
    "param_names",
]

DEFAULT_PLANT = "helicopter"

# The plants that ship with fdi-bench: their kind and the module that defines ``PLANT``,
# imported on first use (so that importing the simulator loads no plant it does not run).
_BUILT_IN = {"helicopter": "fdi_bench.plants.helicopter.plant"}
_REGISTRY: dict[str, Plant] = {}


@dataclass(frozen=True)
class Actuator:
    """Every actuator channel's dynamics: a first-order lag and a saturation.

    ``mu`` is the lag's time constant in seconds (0 means ideal); ``V_max`` the bound on
    the input reaching the actuator, in the spec's input unit.
    """

    mu: float = 0.2
    V_max: float = 12.0


class PlantRun(Protocol):
    """One closed-loop run of a plant, advanced piece by piece."""

    def pieces(self, per: int) -> Iterator[Any]:
        """Consecutive :class:`~fdi_bench.sim.trace.Trace` pieces of ``per`` plant steps
        (the last may be shorter), ending early at a divergence."""


def param_names(params_type) -> tuple[str, ...]:
    """The fields of a plant's parameter dataclass."""
    return tuple(f.name for f in fields(params_type))


class Plant:
    """One plant: subclass it, set the class attributes, and implement :meth:`start`.

    Class attributes
    ----------------
    kind : str
        The name a scenario's ``[plant] kind`` gives, e.g. ``"helicopter"``.
    spec : SignalSpec
        Outputs, rates (the state is the outputs then the rates), actuator channels.
    params : type
        A frozen dataclass of positive floats with ``replace(**changes)``: the plant's
        physical parameters; its defaults are the plant's. Scenarios give the true
        plant's (``[plant]``) and the design model's (``[model]``) as overrides of them.
    gain_sets : mapping of str to a frozen dataclass of floats
        The controller family's gain sets by name, the first the default.
    initial_state_deg : tuple of float
        The default initial state (angles in degrees; the state's other entries as they
        are), one value per state.
    workspace : mapping of output name to float
        Where a run stays, ``|output| <= bound`` (radians); a run that leaves it stops.
    actuator : Actuator
        The actuators' default lag and saturation.
    pulses : tuple of int
        Encoder pulses per revolution of each output, where quantization is on.
    report : str
        The module that registers the plant's own tables and findings with the report
        (``""``: none).
    """

    kind: ClassVar[str] = ""
    spec: ClassVar[SignalSpec]
    params: ClassVar[type]
    gain_sets: ClassVar[Mapping[str, Any]] = {}
    initial_state_deg: ClassVar[tuple[float, ...]] = ()
    workspace: ClassVar[Mapping[str, float]] = {}
    actuator: ClassVar[Actuator] = Actuator()
    pulses: ClassVar[tuple[int, ...]] = ()
    report: ClassVar[str] = ""

    # -- the parts a scenario is checked against -----------------------------------------

    @property
    def default_gain_set(self) -> str:
        return next(iter(self.gain_sets))

    @property
    def n_states(self) -> int:
        return len(self.spec.states)

    def check_params(self, params) -> str | None:
        """Why ``params`` cannot be simulated or designed with (None: they can)."""
        return None

    def check_gains(self, gains) -> tuple[str, str] | None:
        """``(field, why)`` if ``gains`` are unusable (None: they are usable)."""
        return None

    def check_initial_state(self, x0_deg) -> str | None:
        """Why the initial state (degrees) lies outside the workspace (None: inside)."""
        names = [s.name for s in self.spec.outputs]
        for name, bound in self.workspace.items():
            if abs(math.radians(x0_deg[names.index(name)])) > bound:
                limits = ", ".join(
                    f"|{n}| <= {math.degrees(b):g} deg" for n, b in self.workspace.items()
                )
                return f"must lie within the workspace ({limits}), got {list(x0_deg)}"
        return None

    # -- the closed loop ------------------------------------------------------------------

    def start(self, scenario, seed: int, salt: int | None = None) -> PlantRun:
        """A closed-loop run of ``scenario`` (drawn), measurement noise from ``seed``
        (and ``salt``, for held-out runs)."""
        raise NotImplementedError

    def study(self, scenario) -> dict[str, float]:
        """Numbers every run's record keeps about its scenario's true plant and design
        model, for the plant's own tables (the helicopter's: its force constant study,
        Section 5.1 of the paper). Default: none."""
        return {}

    def __repr__(self) -> str:
        return f"<plant {self.kind}: {self.spec.plant}>"


def register_plant(plant: Plant, replace: bool = False) -> Plant:
    """Make ``plant`` available to scenarios as ``[plant] kind = plant.kind``."""
    kind = plant.kind
    if not kind or not isinstance(kind, str):
        raise ValueError(f"a plant needs a kind (a non-empty name), got {kind!r}")
    if (
        not replace
        and (kind in _REGISTRY or kind in _BUILT_IN)
        and _REGISTRY.get(kind) is not plant
    ):
        raise ValueError(f"a plant of kind {kind!r} is registered already")
    _REGISTRY[kind] = plant
    return plant


def plant_kinds() -> tuple[str, ...]:
    """The kinds a scenario may name: the built-in plants, then those registered."""
    return (*_BUILT_IN, *(k for k in _REGISTRY if k not in _BUILT_IN))


def get_plant(kind: str = DEFAULT_PLANT) -> Plant:
    """The plant of ``kind``; ValueError naming the kinds there are."""
    plant = _REGISTRY.get(kind)
    if plant is not None:
        return plant
    if kind in _BUILT_IN:
        plant = importlib.import_module(_BUILT_IN[kind]).PLANT
        return _REGISTRY.setdefault(kind, plant)
    raise ValueError(f"unknown plant kind {kind!r}; allowed: {', '.join(plant_kinds())}")


def params_array(params) -> np.ndarray:
    """A parameter dataclass's fields as float64, in field order."""
    return np.array([getattr(params, n) for n in param_names(type(params))], dtype=np.float64)
