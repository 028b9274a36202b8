"""A simulated run: :class:`Trace`, the truth and the measurements, sample by sample."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from fdi_bench.sim.scenario import Scenario
from fdi_bench.sim.signals import SignalSpec

__all__ = ["Trace"]


@dataclass
class Trace:
    """One simulated run, recorded at the controller sample period.

    Attributes
    ----------
    Shapes and column names come from the plant's signal spec (:attr:`spec`): n samples,
    its outputs (then rates: the state), its channels.

    time : ndarray (n,)
    states : ndarray (n, outputs + rates)
        True state (for the helicopter: its three angles, then their rates), SI units.
    measurements : ndarray (n, outputs)
        Measured outputs (noise, quantization).
    gyros : ndarray (n, rates) or None
        Measured rates, where the scenario has rate gyros.
    inputs : ndarray (n, channels)
        Commanded inputs after saturation.
    applied : ndarray (n, channels)
        Inputs reaching the actuators, after the fault.
    gamma, bias : ndarray (n, channels)
        Fault truth: efficiency and additive bias per channel.
    fault_active : ndarray of bool (n, channels)
        Whether each channel is inside a fault interval.
    diverged : bool
        True if the run left the workspace or went non-finite; it then stops at
        ``diverged_at`` (seconds) and the arrays end there.
    """

    scenario: Scenario
    seed: int
    time: np.ndarray
    states: np.ndarray
    measurements: np.ndarray
    gyros: np.ndarray | None
    inputs: np.ndarray
    applied: np.ndarray
    gamma: np.ndarray
    bias: np.ndarray
    fault_active: np.ndarray
    diverged: bool = False
    diverged_at: float | None = None
    divergence: str = ""
    wall_time: float = field(default=0.0, compare=False)

    @property
    def spec(self) -> SignalSpec:
        """The plant's signal spec: what the columns are called."""
        return self.scenario.spec

    @property
    def plant(self) -> str:
        """The plant's kind (``[plant] kind`` of the scenario)."""
        return self.scenario.kind

    @property
    def dt(self) -> float:
        """Sample period of the record (the controller's)."""
        return self.scenario.sample_period

    def __len__(self) -> int:
        return self.time.shape[0]

    @property
    def nbytes(self) -> int:
        arrays = [
            self.time,
            self.states,
            self.measurements,
            self.inputs,
            self.applied,
            self.gamma,
            self.bias,
            self.fault_active,
        ]
        if self.gyros is not None:
            arrays.append(self.gyros)
        return int(sum(a.nbytes for a in arrays))

    def _measured_columns(self) -> dict[str, np.ndarray]:
        spec = self.spec
        cols = dict(zip(spec.measured_columns, self.measurements.T, strict=True))
        if self.gyros is not None:
            cols.update(zip(spec.rate_columns, self.gyros.T, strict=True))
        return cols

    def to_frame(self) -> pd.DataFrame:
        """All channels as a DataFrame (radians, volts), named by the plant's signal spec."""
        spec = self.spec
        cols = {"t": self.time, **dict(zip(spec.states, self.states.T, strict=True))}
        cols.update(self._measured_columns())
        cols.update(zip(spec.input_columns, self.inputs.T, strict=True))
        for what, arr in (
            ("applied", self.applied),
            ("gamma", self.gamma),
            ("bias", self.bias),
            ("fault", self.fault_active),
        ):
            cols.update(zip(spec.truth_columns(what), arr.T, strict=True))
        return pd.DataFrame(cols)

    def measured_frame(self) -> pd.DataFrame:
        """Only what a rig would log: time, measured outputs (and rates), commanded inputs."""
        cols = {"t": self.time, **self._measured_columns()}
        cols.update(zip(self.spec.input_columns, self.inputs.T, strict=True))
        return pd.DataFrame(cols)

    def window(self, t0: float, t1: float) -> slice:
        """Index slice of the samples with t0 <= t < t1."""
        i0, i1 = np.searchsorted(self.time, [t0, t1], side="left")
        return slice(int(i0), int(i1))

    def phases(self) -> list[tuple[float, float, tuple[bool, ...]]]:
        """Stretches of constant fault state: (start, end, (channel faulty, ...))."""
        act = self.fault_active
        if len(self) == 0:
            return []
        change = np.flatnonzero(np.any(act[1:] != act[:-1], axis=1)) + 1
        edges = [0, *change.tolist(), len(self)]
        end_t = self.time[-1] + self.dt
        out = []
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            t_end = self.time[b] if b < len(self) else end_t
            out.append((float(self.time[a]), float(t_end), tuple(bool(v) for v in act[a])))
        return out
