"""The common detector interface: what every FDI scheme in fdi-bench implements.

A detector is a *residual generator*: per sample it gives one score per actuator channel
of the plant (``r_<channel>``, named by the plant's signal spec) and optionally fault
estimates. Turning scores into alarms is the harness's job. It sees only what a rig gives
it (:class:`Measurements`): time, measured outputs, rates where gyros exist, commanded
inputs, the sample period, the plant's kind and the *model* parameters. A detector written
for some plants only says so in :attr:`Detector.plants`.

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
from fdi_bench.sim.plant import DEFAULT_PLANT, get_plant, param_names
from fdi_bench.sim.signals import SignalSpec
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

    ``values`` has one row per sample: the scores, one per actuator channel of the plant
    (``r_<channel>``, the first ``channels`` columns), then the estimates named in
    ``names[channels:]``. ``channels`` None: the default plant's number.
    """

    detector: str
    t: np.ndarray
    values: np.ndarray
    names: tuple[str, ...]
    channels: int | None = None

    @property
    def n_scores(self) -> int:
        """How many of the columns are scores (the plant's actuator channels)."""
        if self.channels is not None:
            return self.channels
        return len(get_plant(DEFAULT_PLANT).spec.channels)

    @property
    def scores(self) -> np.ndarray:
        """Residual per actuator channel, shape (n, channels), in the spec's order."""
        return self.values[:, : self.n_scores]

    @property
    def estimates(self) -> dict[str, np.ndarray]:
        k = self.n_scores
        return {n: self.values[:, k + i] for i, n in enumerate(self.names[k:])}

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
        Extra per-sample outputs after the scores (a detector whose estimates are named
        by the plant overrides :meth:`_estimate_names` instead).
    plants : tuple of str, optional
        The plants' kinds the detector is written for; None (the default): any plant.
        ``reset`` on a stream of another plant raises ValueError.
    model_overrides : tuple of str
        Parameters that, when not None, override the design model's parameter of the
        same name (as the ``model`` dict parameter does), e.g. a force constant.
    """

    name: ClassVar[str] = ""
    estimate_names: ClassVar[tuple[str, ...]] = ()
    plants: ClassVar[tuple[str, ...] | None] = None
    model_overrides: ClassVar[tuple[str, ...]] = ()

    # -- streaming ---------------------------------------------------------------------

    @property
    def stream_spec(self) -> SignalSpec:
        """The signal spec of the stream the detector was last reset on (the default
        plant's before any reset)."""
        info = getattr(self, "_info", None)
        return get_plant(DEFAULT_PLANT if info is None else info.plant).spec

    @property
    def output_names(self) -> tuple[str, ...]:
        """The scores ``r_<channel>`` of the stream's plant, then the estimates."""
        spec = self.stream_spec
        return (*spec.score_names, *self._estimate_names(spec))

    def _estimate_names(self, spec: SignalSpec) -> tuple[str, ...]:
        """The estimates' names on a stream of ``spec``: :attr:`estimate_names`."""
        return self.estimate_names

    def supports(self, plant: str) -> bool:
        """Whether the detector runs on streams of the plant of kind ``plant``."""
        return self.plants is None or plant in self.plants

    def reset(self, info: StreamInfo) -> None:
        """Prepare for a new record: clears all state. Must precede ``update``.

        ValueError if the stream's plant is not one of :attr:`plants`."""
        if not self.supports(info.plant):
            raise ValueError(
                f"{self.display_name}: written for plant(s) {', '.join(self.plants)}, "
                f"not for plant {info.plant!r}"
            )
        self._info = info
        self._reset(info)

    def update(self, t: float, y, u) -> np.ndarray:
        """Consume one sample and return ``[*scores, *estimates]`` (:attr:`output_names`).

        Parameters
        ----------
        t : float
            Time in seconds.
        y : array of floats
            The measured outputs (the spec's ``measured_columns``), then their rates where
            the stream has them.
        u : array of floats
            The commanded inputs (the spec's ``input_columns``).
        """
        if getattr(self, "_info", None) is None:
            raise NotResetError(f"{self.display_name}: call reset() before update()")
        return self._update(
            float(t), np.asarray(y, dtype=np.float64), np.asarray(u, dtype=np.float64)
        )

    def _result(self, meas: Measurements, values: np.ndarray) -> DetectorResult:
        channels = len(self.stream_spec.channels)
        return DetectorResult(self.display_name, meas.t, values, self.output_names, channels)

    def run(self, data: Any, model: Any | None = None) -> DetectorResult:
        """Process a whole record (a Trace, a rig DataFrame or Measurements) from reset."""
        meas = as_measurements(data, model)
        self.reset(meas.info)
        values = self._run(meas)
        return self._result(meas, values)

    def resume(self, data: Any, model: Any | None = None) -> DetectorResult:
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
            or new.plant != info.plant
            or new.has_rates != info.has_rates
            or abs(new.dt - info.dt) > 1e-9 * info.dt
        ):
            raise ValueError(
                f"{self.display_name}: resume() needs the record it continues: another "
                "sample period, plant, model or set of sensors"
            )
        values = self._run(meas)
        return self._result(meas, values)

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

    def _kept_design(self, model: Any, info: StreamInfo, design: Callable[[], T]) -> T:
        """``design()``, or what it returned before for the same plant, design ``model``,
        sample period and parameters (it must depend on those alone, and its arrays must
        not be written): a detector reset for record after record of a few models (a
        suite's mismatched-model cases among nominal ones) designs each once, not at every
        change of model. The last :attr:`DESIGNS_KEPT` designs are kept."""
        key = (info.plant, model, info.dt, repr(sorted(self.get_params().items())))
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

    def _design_model(self, info: StreamInfo) -> Any:
        """The model to design with: the stream's, overridden by the ``model`` dict
        parameter and the parameters named in :attr:`model_overrides` (those not None)."""
        m = info.model
        overrides = dict(getattr(self, "model", None) or {})
        for name in self.model_overrides:
            if getattr(self, name, None) is not None:
                overrides[name] = getattr(self, name)
        allowed = param_names(type(m))
        bad = [k for k in overrides if k not in allowed]
        if bad:
            raise ValueError(
                f"{self.display_name}: unknown model parameter(s) {', '.join(bad)} of plant "
                f"{info.plant!r}; allowed: {', '.join(allowed)}"
            )
        for k, v in overrides.items():
            try:
                check_number(v, low=0.0, low_open=True)
            except ValueError:
                raise ValueError(f"{self.display_name}: model {k} must be a number > 0") from None
        return m.replace(**{k: float(v) for k, v in overrides.items()}) if overrides else m
