"""What a detector reads: :class:`Measurements`, built from a trace or a rig's log.

Only what a rig gives: time, measured angles, rates where gyros exist, commanded voltages,
the sample period and the *model* parameters. Column names come from the plant's signal
spec (:data:`fdi_bench.sim.signals.HELICOPTER`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from fdi_bench.plants.helicopter.model import WORKSPACE, PlantParams
from fdi_bench.plants.helicopter.spec import HELICOPTER
from fdi_bench.sim.plant import Actuator

__all__ = ["StreamInfo", "Measurements", "MeasurementError", "as_measurements", "OPAQUE_SOURCE"]

# The ``source`` of every record a contestant is scored or checked on: it names nothing.
OPAQUE_SOURCE = "<record>"

RIG_COLUMNS = HELICOPTER.rig_columns
RATE_COLUMNS = HELICOPTER.rate_columns


class MeasurementError(ValueError):
    """The measurement table is unusable; the message names the column and the problem."""


@dataclass(frozen=True)
class StreamInfo:
    """What a detector is told before the first sample."""

    dt: float
    model: PlantParams
    has_rates: bool = False


@dataclass(frozen=True)
class Measurements:
    """A record of rig signals: the only thing a detector reads.

    ``angles`` (n, 3) are eps, rho, theta in rad; ``inputs`` (n, 2) the commanded V_f, V_b;
    ``rates`` (n, 3) measured angular rates or None.
    """

    t: np.ndarray
    angles: np.ndarray
    inputs: np.ndarray
    dt: float
    model: PlantParams
    rates: np.ndarray | None = None
    source: str = "<table>"

    def __len__(self) -> int:
        return self.t.shape[0]

    @property
    def info(self) -> StreamInfo:
        return StreamInfo(dt=self.dt, model=self.model, has_rates=self.rates is not None)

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
        )


# What a log of this rig can hold (Table 1's workspace, the supply), with room to spare:
# beyond it, the column is in other units (degrees, milliseconds) or not this rig's.
STEP_RANGE = (1e-6, 0.1)  # seconds per sample
_PEAKS = {
    "eps_meas": (2 * WORKSPACE["eps"], "rad", "twice the workspace of Table 1: degrees?"),
    "rho_meas": (2 * WORKSPACE["rho"], "rad", "twice the workspace of Table 1: degrees?"),
    "V_f": (1.5 * Actuator().V_max, "V", "1.5 x the 12 V supply"),
    "V_b": (1.5 * Actuator().V_max, "V", "1.5 x the 12 V supply"),
}


def _plausible(arrays: dict[str, np.ndarray], source: str) -> None:
    for col, (limit, unit, why) in _PEAKS.items():
        peak = float(np.max(np.abs(arrays[col]))) if arrays[col].size else 0.0
        if peak > limit:
            raise MeasurementError(
                f"{source}: column {col}: values up to {peak:.4g} {unit} are beyond "
                f"{limit:.3g} {unit} ({why}); the columns are in seconds, radians and volts"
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


def as_measurements(data: Any, model: PlantParams | None = None) -> Measurements:
    """Turn a simulator ``Trace`` or a rig table into :class:`Measurements`.

    Parameters
    ----------
    data : Trace, pandas.DataFrame or Measurements
        A DataFrame needs the columns ``t, eps_meas, rho_meas, theta_meas, V_f, V_b``
        (seconds, radians, volts), and may have ``eps_dot_meas, rho_dot_meas,
        theta_dot_meas``.
    model : PlantParams, optional
        The design model; default: the scenario's ``[model]`` for a Trace, Table 2 for a
        table.
    """
    from fdi_bench.sim.trace import Trace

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
        )
    if isinstance(data, pd.DataFrame):
        source = data.attrs.get("source", "<table>")
        missing = [c for c in RIG_COLUMNS if c not in data.columns]
        if missing:
            raise MeasurementError(
                f"{source}: missing column(s) {', '.join(missing)}; a measurement table "
                f"needs {', '.join(RIG_COLUMNS)}"
            )
        arrays = {}
        for col in (*RIG_COLUMNS, *[c for c in RATE_COLUMNS if c in data.columns]):
            try:
                arr = np.ascontiguousarray(data[col].to_numpy(dtype=np.float64))
            except (TypeError, ValueError):
                raise MeasurementError(f"{source}: column {col}: must be numeric") from None
            if not np.all(np.isfinite(arr)):
                i = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise MeasurementError(f"{source}: column {col}: non-finite value at row {i}")
            arrays[col] = arr
        _plausible(arrays, source)
        has_rates = all(c in arrays for c in RATE_COLUMNS)
        t = arrays["t"]
        return Measurements(
            t=t,
            angles=np.column_stack([arrays[c] for c in HELICOPTER.measured_columns]),
            inputs=np.column_stack([arrays[c] for c in HELICOPTER.input_columns]),
            dt=_uniform_dt(t, source),
            model=model or PlantParams(),
            rates=np.column_stack([arrays[c] for c in RATE_COLUMNS]) if has_rates else None,
            source=source,
        )
    raise TypeError(
        f"a detector runs on a Trace, a pandas DataFrame or Measurements, not "
        f"{type(data).__name__}"
    )
