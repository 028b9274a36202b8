"""The common detector interface: what every FDI scheme in fdi-bench implements.

A detector is a *residual generator*: per sample it gives one score per motor (``front``,
``back``) and optionally fault estimates. Turning scores into alarms is the harness's job.
It sees only what a rig gives it (:class:`Measurements`): time, measured angles, rates
where gyros exist, commanded voltages, the sample period and the *model* parameters.

Subclasses declare keyword-only parameters in ``__init__`` and store them unchanged
(scikit-learn style), and implement ``_reset`` and ``_update``; a compiled ``_run`` fast
path is optional and must equal stepping ``update`` from the current state (so that
``resume`` continues a record scored in pieces).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np
import pandas as pd

from fdi_bench.detect.measurements import (
    MeasurementError,
    Measurements,
    StreamInfo,
    as_measurements,
)
from fdi_bench.parameters import Parameterized
from fdi_bench.plants.helicopter.model import PlantParams
from fdi_bench.plants.helicopter.spec import HELICOPTER
from fdi_bench.validation import check_number

T = TypeVar("T")

__all__ = [
    "Detector",
    "DetectorResult",
    "Measurements",
    "StreamInfo",
    "NotResetError",
    "MeasurementError",
    "as_measurements",
]


class NotResetError(RuntimeError):
    """``update`` was called before ``reset``."""


@dataclass
class DetectorResult:
    """What a detector produced on one record.

    ``values`` has one row per sample: ``r_front, r_back`` (the scores), then the
    estimates named in ``names[2:]``.
    """

    detector: str
    t: np.ndarray
    values: np.ndarray
    names: tuple[str, ...]

    @property
    def scores(self) -> np.ndarray:
        """Residual per motor, shape (n, 2): front, back."""
        return self.values[:, :2]

    @property
    def estimates(self) -> dict[str, np.ndarray]:
        return {n: self.values[:, 2 + i] for i, n in enumerate(self.names[2:])}

    def to_frame(self) -> pd.DataFrame:
        cols = {"t": self.t}
        cols.update({n: self.values[:, i] for i, n in enumerate(self.names)})
        return pd.DataFrame(cols)


class Detector(Parameterized):
    """Base class of every detector.

    Class attributes
    ----------------
    name : str
        Registry name, e.g. ``"diff-residual"``.
    estimate_names : tuple of str
        Extra per-sample outputs after the two scores.
    """

    name: ClassVar[str] = ""
    estimate_names: ClassVar[tuple[str, ...]] = ()

    # -- streaming ---------------------------------------------------------------------

    @property
    def output_names(self) -> tuple[str, ...]:
        return (*HELICOPTER.score_names, *self.estimate_names)

    def reset(self, info: StreamInfo) -> None:
        """Prepare for a new record: clears all state. Must precede ``update``."""
        self._info = info
        self._reset(info)

    def update(self, t: float, y, u) -> np.ndarray:
        """Consume one sample and return ``[r_front, r_back, *estimates]``.

        Parameters
        ----------
        t : float
            Time in seconds.
        y : array of 3 (or 6) floats
            Measured eps, rho, theta in rad (then their rates, where the stream has gyros).
        u : array of 2 floats
            Commanded V_f, V_b in volts.
        """
        if getattr(self, "_info", None) is None:
            raise NotResetError(f"{self.display_name}: call reset() before update()")
        return self._update(
            float(t), np.asarray(y, dtype=np.float64), np.asarray(u, dtype=np.float64)
        )

    def run(self, data: Any, model: PlantParams | None = None) -> DetectorResult:
        """Process a whole record (a Trace, a rig DataFrame or Measurements) from reset."""
        meas = as_measurements(data, model)
        self.reset(meas.info)
        values = self._run(meas)
        return DetectorResult(self.display_name, meas.t, values, self.output_names)

    def resume(self, data: Any, model: PlantParams | None = None) -> DetectorResult:
        """Process the next piece of the record, from the state the last ``run``,
        ``resume`` or ``update`` left: a long record scored in pieces. Joined, the pieces'
        values equal one ``run`` over the whole record (``_run`` continues the state)."""
        meas = as_measurements(data, model)
        info = getattr(self, "_info", None)
        if info is None:
            raise NotResetError(f"{self.display_name}: call run() or reset() before resume()")
        new = meas.info
        if (
            new.model != info.model
            or new.has_rates != info.has_rates
            or abs(new.dt - info.dt) > 1e-9 * info.dt
        ):
            raise ValueError(
                f"{self.display_name}: resume() needs the record it continues: another "
                "sample period, model or set of sensors"
            )
        values = self._run(meas)
        return DetectorResult(self.display_name, meas.t, values, self.output_names)

    # -- to implement ------------------------------------------------------------------

    def _reset(self, info: StreamInfo) -> None:
        raise NotImplementedError

    def _update(self, t: float, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _run(self, meas: Measurements) -> np.ndarray:
        """Default batch path: step ``update`` over the record. Override with a fast one."""
        out = np.empty((len(meas), len(self.output_names)))
        y = meas.outputs
        for k in range(len(meas)):
            out[k] = self._update(float(meas.t[k]), y[k], meas.inputs[k])
        return out

    # -- helpers for subclasses ----------------------------------------------------------

    #: How many designs :meth:`_kept_design` keeps (the last ones used).
    DESIGNS_KEPT: ClassVar[int] = 8

    def _kept_design(self, model: PlantParams, info: StreamInfo, design: Callable[[], T]) -> T:
        """``design()``, or what it returned before for the same design ``model``, sample
        period and parameters (it must depend on those alone, and its arrays must not be
        written): a detector reset for record after record of a few models (a suite's
        K_f cases among nominal ones) designs each once, not at every change of model.
        The last :attr:`DESIGNS_KEPT` designs are kept."""
        key = (model, info.dt, repr(sorted(self.get_params().items())))
        kept = self.__dict__.setdefault("_designs", [])
        for i, (k, value) in enumerate(kept):
            if k == key:
                kept.append(kept.pop(i))  # the most recently used last
                return value
        value = design()
        kept.append((key, value))
        del kept[: -self.DESIGNS_KEPT]
        return value

    def __getstate__(self):
        state = super().__getstate__()  # the instance dict, or (dict, slots) with slots
        own = state[0] if isinstance(state, tuple) else state
        if isinstance(own, dict) and "_designs" in own:  # kept designs: made again
            own = {k: v for k, v in own.items() if k != "_designs"}
            state = (own, *state[1:]) if isinstance(state, tuple) else own
        return state

    def _design_model(self, info: StreamInfo) -> PlantParams:
        """The model to design with: the stream's, overridden by ``model`` / ``K_f`` params."""
        m = info.model
        overrides = dict(getattr(self, "model", None) or {})
        if getattr(self, "K_f", None) is not None:
            overrides["K_f"] = self.K_f
        bad = [k for k in overrides if k not in PlantParams.names()]
        if bad:
            raise ValueError(
                f"{self.display_name}: unknown model parameter(s) {', '.join(bad)}; "
                f"allowed: {', '.join(PlantParams.names())}"
            )
        for k, v in overrides.items():
            try:
                check_number(v, low=0.0, low_open=True)
            except ValueError:
                raise ValueError(f"{self.display_name}: model {k} must be a number > 0") from None
        return m.replace(**{k: float(v) for k, v in overrides.items()}) if overrides else m
