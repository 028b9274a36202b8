"""What a detector reads: :class:`Measurements`, built from a trace or a rig's log.

Only what a rig gives: time, measured outputs, rates where gyros exist, commanded inputs,
the sample period, the plant's kind and the *model* parameters. Column names and shapes
come from the plant's signal spec (:attr:`fdi_bench.sim.plant.Plant.spec`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from fdi_bench.sim.plant import DEFAULT_PLANT, get_plant
from fdi_bench.sim.signals import SignalSpec

__all__ = ["StreamInfo", "Measurements", "MeasurementError", "as_measurements", "OPAQUE_SOURCE"]

# The ``source`` of every record a contestant is scored or checked on: it names nothing.
OPAQUE_SOURCE = "<record>"


class MeasurementError(ValueError):
    """The measurement table is unusable; the message names the column and the problem."""


@dataclass(frozen=True)
class StreamInfo:
    """What a detector is told before the first sample: the sample period, the design
    model (the plant's ``params``), whether rates are measured, and the plant's kind."""

    dt: float
    model: Any
    has_rates: bool = False
    plant: str = DEFAULT_PLANT

    @property
    def spec(self) -> SignalSpec:
        """The plant's signal spec: the stream's outputs, inputs and channels."""
        return get_plant(self.plant).spec


@dataclass(frozen=True)
class Measurements:
    """A record of rig signals: the only thing a detector reads.

    ``angles`` (n, outputs) are the plant's measured outputs (its spec's
    ``measured_columns``, in radians for angles); ``inputs`` (n, channels) the commanded
    inputs (``input_columns``); ``rates`` (n, rates) the measured rates or None. ``plant``
    is the plant's kind, ``model`` its design parameters.
    """

    t: np.ndarray
    angles: np.ndarray
    inputs: np.ndarray
    dt: float
    model: Any
    rates: np.ndarray | None = None
    source: str = "<table>"
    plant: str = DEFAULT_PLANT

    def __len__(self) -> int:
        return self.t.shape[0]

    @property
    def info(self) -> StreamInfo:
        return StreamInfo(
            dt=self.dt, model=self.model, has_rates=self.rates is not None, plant=self.plant
        )

    @property
    def spec(self) -> SignalSpec:
        """The plant's signal spec."""
        return get_plant(self.plant).spec

    @property
    def outputs(self) -> np.ndarray:
        """Per-sample ``y`` as passed to ``update``: angles, then rates where present."""
        if self.rates is None:
            return self.angles
        return np.hstack([self.angles, self.rates])

    def slice(self, stop: int) -> Measurements:
        """The first ``stop`` samples."""
        return self.piece(0, stop)

    def piece(self, start: int, stop: int) -> Measurements:
        """Samples ``start`` to ``stop`` (a piece of the record, for ``resume``)."""
        s = slice(start, stop)
        return Measurements(
            self.t[s],
            self.angles[s],
            self.inputs[s],
            self.dt,
            self.model,
            None if self.rates is None else self.rates[s],
            self.source,
            self.plant,
        )

    def replace_from(self, start: int, other: Measurements) -> Measurements:
        """These samples up to ``start``, then ``other``'s (for causality checks)."""

        def cat(a, b):
            return np.concatenate([a[:start], b[start:]])

        rates = None if self.rates is None else cat(self.rates, other.rates)
        return Measurements(
            self.t,
            cat(self.angles, other.angles),
            cat(self.inputs, other.inputs),
            self.dt,
            self.model,
            rates,
            self.source,
            self.plant,
        )


STEP_RANGE = (1e-6, 0.1)  # seconds per sample


def _peaks(plant) -> dict[str, tuple[float, str, str]]:
    """What a log of this plant can hold (its workspace, its actuators' bound), with room
    to spare: beyond it, the column is in other units (degrees, milliseconds) or not this
    plant's. Column: (limit, unit, why)."""
    spec = plant.spec
    units = {s.name: s.unit for s in spec.outputs}
    out = {}
    for name, bound in plant.workspace.items():
        unit = units[name]
        hint = ": degrees?" if unit == "rad" else ""
        out[f"{name}_meas"] = (2 * bound, unit, f"twice the plant's workspace{hint}")
    v_max, unit = plant.actuator.V_max, spec.input_unit
    for col in spec.input_columns:
        out[col] = (1.5 * v_max, unit, f"1.5 x the {v_max:g} {unit} supply")
    return out


def _plausible(arrays: dict[str, np.ndarray], source: str, plant) -> None:
    for col, (limit, unit, why) in _peaks(plant).items():
        peak = float(np.max(np.abs(arrays[col]))) if arrays[col].size else 0.0
        if peak > limit:
            units = sorted({s.unit for s in plant.spec.outputs} | {plant.spec.input_unit})
            raise MeasurementError(
                f"{source}: column {col}: values up to {peak:.4g} {unit} are beyond "
                f"{limit:.3g} {unit} ({why}); the columns are in seconds and "
                f"{', '.join(units)}"
            )


def _uniform_dt(t: np.ndarray, source: str) -> float:
    if t.size < 2:
        raise MeasurementError(f"{source}: column t: needs at least 2 samples")
    d = np.diff(t)
    dt = float(np.median(d))
    if not dt > 0:
        raise MeasurementError(f"{source}: column t: must increase, got step {dt}")
    low, high = STEP_RANGE
    if not low <= dt <= high:
        raise MeasurementError(
            f"{source}: column t: a step of {dt:.3g} s is outside [{low:g}, {high:g}] s "
            "(is t in milliseconds? it is in seconds)"
        )
    # Spacing within a tolerance relative to the step, and to what float64 can resolve
    # at these times (Unix-epoch timestamps are spaced as finely as 1e9 allows).
    tol = 1e-6 * dt + 4 * float(np.spacing(np.max(np.abs(t))))
    if np.max(np.abs(d - dt)) > tol:
        bad = int(np.argmax(np.abs(d - dt)))
        raise MeasurementError(
            f"{source}: column t: samples must be evenly spaced (step {dt:g} s), but "
            f"t[{bad + 1}] - t[{bad}] = {d[bad]:g} s"
        )
    return dt


def as_measurements(data: Any, model: Any | None = None, plant: str | None = None) -> Measurements:
    """Turn a simulator ``Trace`` or a rig table into :class:`Measurements`.

    Parameters
    ----------
    data : Trace, pandas.DataFrame or Measurements
        A DataFrame needs the plant's ``rig_columns`` (``t``, the measured outputs, the
        inputs; seconds and the spec's units) and may have its ``rate_columns``.
    model : the plant's params, optional
        The design model; default: the scenario's ``[model]`` for a Trace, the plant's
        defaults for a table.
    plant : str, optional
        The plant's kind, for a table (default the helicopter); a Trace and Measurements
        name their own (ValueError if another is given).
    """
    from fdi_bench.sim.trace import Trace

    if isinstance(data, (Measurements, Trace)) and plant is not None and plant != data.plant:
        raise ValueError(f"the record is of plant {data.plant!r}, not {plant!r}")
    if isinstance(data, Measurements):
        return data if model is None else Measurements(**{**data.__dict__, "model": model})
    if isinstance(data, Trace):
        return Measurements(
            t=data.time,
            angles=data.measurements,
            inputs=data.inputs,
            dt=data.dt,
            model=model or data.scenario.model,
            rates=data.gyros,
            source=f"trace {data.scenario.id} seed {data.seed}",
            plant=data.plant,
        )
    if isinstance(data, pd.DataFrame):
        kind = plant or DEFAULT_PLANT
        system = get_plant(kind)
        spec = system.spec
        rig_columns, rate_columns = spec.rig_columns, spec.rate_columns
        source = data.attrs.get("source", "<table>")
        missing = [c for c in rig_columns if c not in data.columns]
        if missing:
            raise MeasurementError(
                f"{source}: missing column(s) {', '.join(missing)}; a measurement table "
                f"needs {', '.join(rig_columns)}"
            )
        arrays = {}
        for col in (*rig_columns, *[c for c in rate_columns if c in data.columns]):
            try:
                arr = np.ascontiguousarray(data[col].to_numpy(dtype=np.float64))
            except (TypeError, ValueError):
                raise MeasurementError(f"{source}: column {col}: must be numeric") from None
            if not np.all(np.isfinite(arr)):
                i = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise MeasurementError(f"{source}: column {col}: non-finite value at row {i}")
            arrays[col] = arr
        _plausible(arrays, source, system)
        has_rates = all(c in arrays for c in rate_columns)
        t = arrays["t"]
        return Measurements(
            t=t,
            angles=np.column_stack([arrays[c] for c in spec.measured_columns]),
            inputs=np.column_stack([arrays[c] for c in spec.input_columns]),
            dt=_uniform_dt(t, source),
            model=model or system.params(),
            rates=np.column_stack([arrays[c] for c in rate_columns]) if has_rates else None,
            source=source,
            plant=kind,
        )
    raise TypeError(
        f"a detector runs on a Trace, a pandas DataFrame or Measurements, not "
        f"{type(data).__name__}"
    )
