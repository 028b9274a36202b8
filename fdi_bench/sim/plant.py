"""A plant as one object: :class:`Plant`, and the registry that finds one by its kind.

A plant holds what fdi-bench simulates and what its detectors are told: the signal spec
(outputs, rates, actuator channels and their names), the parameters with their defaults,
the dynamics written once, the workspace, the actuators, the sensors' defaults, the
controller family with its gain sets, and the closed loop that runs them. A scenario names
its plant in its ``[plant]`` table (``kind = "helicopter"``, the default); everything
downstream asks the plant, never a plant's name, for shapes and names.

The built-in plants live in ``fdi_bench/plants/<kind>/``, one folder each; another is
registered with :func:`register_plant` (in the module that defines it, or a module the
workers import), or named in the environment variable :data:`PLANTS_ENV`
(``FDI_BENCH_PLANTS``): entries ``module:attr`` separated by commas, each an importable
module and its :class:`Plant` (an instance, or a subclass made with no arguments).
:func:`get_plant` imports them, in order, on the first request for a kind it does not
know, so that every process that inherits the variable (the pool's workers, the
contestants) finds a plant the harness's process registered. A contestant process reads
only the package, the installed packages and the drop-in folders: the module must live
there.

A plant with a linear design model gives it as :meth:`Plant.linear_channels`, a tuple of
:class:`LinearChannel`: the model-based baselines (``kalman``, ``pi-observer``) run on any
such plant.
"""

from __future__ import annotations

import importlib
import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Protocol

import numpy as np

from fdi_bench.sim.signals import SignalSpec

__all__ = [
    "Actuator",
    "LinearChannel",
    "Plant",
    "PlantRun",
    "DEFAULT_PLANT",
    "register_plant",
    "get_plant",
    "plant_kinds",
    "import_plant_kernels",
    "param_names",
    "PLANTS_ENV",
]

DEFAULT_PLANT = "helicopter"
PLANTS_ENV = "FDI_BENCH_PLANTS"  # more plants: ``module:attr`` entries, comma-separated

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


@dataclass(frozen=True)
class LinearChannel:
    """One channel of a plant's linear design model, for the linear observers.

    The channel is ``x' = A x + B u``, ``y = C x`` (``system``, a python-control
    ``StateSpace`` with one input), linearized about an operating point. Its input is
    formed from the plant's inputs ``v`` (the spec's ``input_columns``) as
    ``u = mixing . v - offset`` (``offset``: the operating point's input), its outputs
    are the measured outputs at positions ``outputs`` of the spec's outputs (the rows of
    C, in order). An output whose row of C is a unit vector starts that state at the first
    measurement.

    An observer estimates one fault ``f`` per channel, an unknown input that adds to u;
    ``scores`` and ``estimates`` say how it adds into each actuator channel's score
    ``r_<channel>`` and estimate ``dV_<channel>`` (one entry per actuator channel: the
    channel's column of the score and estimate matrices).

    Attributes
    ----------
    name : str
        The channel's name (its state-space model's name).
    system : control.StateSpace
        ``A, B, C, D`` with one input; the state labels name the states.
    outputs : tuple of int
        Positions of the measured outputs the channel sees (C's rows).
    mixing : tuple of float
        One weight per plant input.
    offset : float
        Subtracted from the mixed input (the operating point).
    scores : tuple of float
        Weight of this channel's fault in each actuator channel's score.
    estimates : tuple of float
        Weight of this channel's fault in each actuator channel's estimate.
    """

    name: str
    system: Any
    outputs: tuple[int, ...]
    mixing: tuple[float, ...]
    offset: float
    scores: tuple[float, ...]
    estimates: tuple[float, ...]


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
    check_scenario : mapping, optional
        A short scenario (a scenario file's tables as a dict) with a fault, on which the
        detector conformance checks run for this plant (None: the plant has none).
    kernels : tuple of str
        The modules that define the plant's numba kernels (its closed loop), imported by
        :func:`import_plant_kernels` before a contestant process points numba at a
        plug-in's own cache; imported later, they would compile anew in every such
        process (a plug-in may not write the package's cache).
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
    check_scenario: ClassVar[Mapping[str, Any] | None] = None
    kernels: ClassVar[tuple[str, ...]] = ()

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

    def linear_channels(self, model) -> tuple[LinearChannel, ...]:
        """The linear design model of ``model`` (the plant's ``params``) as decoupled
        channels, for the linear observers; NotImplementedError for a plant without one."""
        raise NotImplementedError(
            f"plant {self.kind!r} has no linear design model (Plant.linear_channels)"
        )

    def __repr__(self) -> str:
        return f"<plant {self.kind}: {self.spec.plant}>"

    def trim_input(self, params) -> float | None:
        """The input every actuator channel holds at the operating point for the plant
        parameters ``params`` (in the spec's input unit): the closed-loop quality measures
        the control effort's deviation from it. Default None: the plant names none, and
        that field is left out of its closed-loop rows."""
        return None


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
    """The kinds a scenario may name: the built-in plants, then those registered (with
    those :data:`PLANTS_ENV` names)."""
    if os.environ.get(PLANTS_ENV):
        _env_plants()
    return (*_BUILT_IN, *(k for k in _REGISTRY if k not in _BUILT_IN))


def _env_plants() -> None:
    """Register the plants named in :data:`PLANTS_ENV` that are not registered yet."""
    for entry in filter(None, (e.strip() for e in os.environ.get(PLANTS_ENV, "").split(","))):
        modname, _, attr = entry.partition(":")
        try:
            plant = getattr(importlib.import_module(modname), attr or "PLANT")
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"{PLANTS_ENV}: cannot load plant {entry!r}: {exc}") from None
        if isinstance(plant, type) and issubclass(plant, Plant):
            plant = plant()
        if not isinstance(plant, Plant):
            raise ValueError(f"{PLANTS_ENV}: {entry!r} is not a Plant")
        if _REGISTRY.get(plant.kind) is None:
            register_plant(plant)


def get_plant(kind: str = DEFAULT_PLANT) -> Plant:
    """The plant of ``kind``; ValueError naming the kinds there are.

    A kind neither built in nor registered is looked for in the plants that
    :data:`PLANTS_ENV` names (imported then)."""
    plant = _REGISTRY.get(kind)
    if plant is not None:
        return plant
    if kind in _BUILT_IN:
        plant = importlib.import_module(_BUILT_IN[kind]).PLANT
        return _REGISTRY.setdefault(kind, plant)
    if os.environ.get(PLANTS_ENV):
        _env_plants()
        plant = _REGISTRY.get(kind)
        if plant is not None:
            return plant
    raise ValueError(f"unknown plant kind {kind!r}; allowed: {', '.join(plant_kinds())}")


def import_plant_kernels() -> None:
    """Import every registered plant's kernel modules (:attr:`Plant.kernels`), so that
    their kernels are bound to the numba cache numba points at now."""
    for kind in plant_kinds():
        for module in get_plant(kind).kernels:
            importlib.import_module(module)


def params_array(params) -> np.ndarray:
    """A parameter dataclass's fields as float64, in field order."""
    return np.array([getattr(params, n) for n in param_names(type(params))], dtype=np.float64)
