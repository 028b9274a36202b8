"""The common evaluator interface: residual evaluation, the second half of an FDI scheme.

A detector generates residuals (scores, one per fault channel of the plant); an
evaluator turns them into alarms. It is calibrated on fault-free score records (n, k),
then runs causally, sample by sample (``reset``/``update``) or on a whole record
(``run``), and the two must agree. It sees only scores and the sample period, never the
truth or the plant: the number of channels k is the records' width, the same in the
calibration and the run. Channels are evaluated independently.

Subclasses declare keyword-only parameters (stored unchanged, see
:class:`~fdi_bench.parameters.Parameterized`) and implement ``_calibrate``, ``_reset``,
``_update`` and, optionally, a compiled ``_run`` equal to stepping ``_update``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Self

import numpy as np

from fdi_bench.evaluate.calibration import CalibrationData, stream_levels
from fdi_bench.parameters import Parameterized
from fdi_bench.validation import check_number

__all__ = ["Evaluator", "Evaluation", "NotCalibratedError", "as_score_records"]


class NotCalibratedError(RuntimeError):
    """``reset``, ``update`` or ``run`` before ``calibrate``."""


@dataclass
class Evaluation:
    """What an evaluator made of one record: per sample and channel, the alarm and the
    decision statistic it was compared with."""

    evaluator: str
    alarms: np.ndarray  # (n, channels) bool
    statistic: np.ndarray  # (n, channels) float
    info: dict[str, Any] = field(default_factory=dict)


def _widths_checked(shapes, what: str, width: int | None) -> None:
    """ValueError unless every shape is (n, k) with one k >= 1 (``width`` if given)."""
    for i, shape in enumerate(shapes):
        if len(shape) != 2 or shape[1] < 1:
            raise ValueError(f"{what}[{i}] must have shape (n, channels), got {tuple(shape)}")
        if width is None:
            width = int(shape[1])
        elif shape[1] != width:
            raise ValueError(
                f"{what}[{i}] has {shape[1]} channels (columns), expected {width}: "
                f"shape {tuple(shape)}"
            )


def as_score_records(records, what: str = "scores", width: int | None = None) -> list[np.ndarray]:
    """Score records as a list of finite float arrays of shape (n, k), one k for all.

    Parameters
    ----------
    records : array or sequence of arrays
        One record (n, k) or several.
    what : str
        What they are, for the error messages.
    width : int, optional
        The number of channels k they must have (default: that of the first).

    Raises
    ------
    ValueError
        If a record is not 2-D, has no column, another width, or NaN/inf values.
    """
    if isinstance(records, np.ndarray):
        records = [records]
    out = [np.ascontiguousarray(r, dtype=np.float64) for r in records]
    _widths_checked([a.shape for a in out], what, width)
    for i, a in enumerate(out):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{what}[{i}] has NaN or infinite values")
    return out


class Evaluator(Parameterized):
    """Base class of every evaluator.

    Fitted attributes (after ``calibrate``) end in ``_``: ``dt_``, ``thresholds_`` (per
    channel, the level the statistic is compared with: one per column of the calibration
    records, whose number the evaluator runs on from then on) and ``calibration_`` (a
    dict: method, calibration hours, alarms on the calibration data, ...).

    An evaluator calibrated for a false-alarm rate takes it as the parameter ``per_hour``;
    the report then sets the rate achieved on the suite's healthy time beside it.

    ``clear`` is the level of the statistic at which a raised alarm falls (CUSUM: 0), or
    None when it falls as soon as the statistic is back under the threshold; the
    trade-off sweep of the leaderboard uses it. ``level_free`` says that the statistic
    does not depend on the level (False for one that restarts at its level, like a
    restarted CUSUM): only then does the sweep scale the level on it.

    The harness sets every row to the suite's false-alarm budget by this parameter: a
    copy with ``per_hour`` set to half the budget (per channel) is fitted on the same
    fault-free records. An evaluator with no ``per_hour`` has no row at the budget.
    """

    clear: float | None = None
    level_free: bool = True

    def calibrate(
        self, records: CalibrationData | Sequence[np.ndarray] | np.ndarray, dt: float
    ) -> Self:
        """Fit on fault-free score records (each (n, k), one k: the channels); returns
        ``self``.

        ``records`` may be a :class:`~fdi_bench.evaluate.calibration.CalibrationData`
        (records too long for memory, handed out in pieces; the harness checked them).

        Raises
        ------
        ValueError
            If the records differ in width, hold no sample, or ``_calibrate`` gives other
            than one level per channel.
        """
        dt = float(check_number(dt, low=0.0, low_open=True))
        if isinstance(records, CalibrationData):
            data = records
            _widths_checked([r.shape for r in data.records], "calibration records", None)
        else:
            data = CalibrationData(as_score_records(records, "calibration records"))
        if not len(data) or data.n == 0:
            raise ValueError(f"{self.display_name}: no calibration samples")
        self.dt_ = dt
        self.calibration_: dict[str, Any] = {"hours": data.n * dt / 3600.0}
        levels = np.asarray(self._calibrate(data, dt), dtype=np.float64)
        if levels.shape != (data.width,):
            raise ValueError(
                f"{self.display_name}: _calibrate gave levels of shape {levels.shape}, "
                f"expected one per channel ({data.width},)"
            )
        self.thresholds_ = levels
        self._state = None
        return self

    @property
    def calibrated(self) -> bool:
        return getattr(self, "thresholds_", None) is not None

    @property
    def channels(self) -> int:
        """The number of channels (score columns) it was calibrated on, and runs on."""
        self._need_calibration()
        return int(np.shape(self.thresholds_)[0])

    def _levels_for_rate(self, records: CalibrationData, dt: float, fresh, statistic):
        """For evaluators with a ``per_hour`` target: the per-channel levels at which
        ``statistic(piece, state)`` (from ``fresh()`` at each record's start) gives that
        many false alarms on the calibration records, alarms clearing at ``clear``
        (:func:`~fdi_bench.evaluate.calibration.stream_levels`); the parameter ``h`` for
        every channel instead, where the evaluator has one and it is given. How the levels
        were set goes into ``calibration_``."""
        rate = self._check_number("per_hour", strict=True)
        if getattr(self, "h", None) is not None:
            self.calibration_["method"] = "given"
            return [self._check_number("h", strict=True)] * records.width
        levels, info = stream_levels(records, dt, rate, fresh, statistic, clear=self.clear)
        self.calibration_.update(info)
        return levels

    def _need_calibration(self) -> None:
        if not self.calibrated:
            raise NotCalibratedError(f"{self.display_name}: call calibrate() first")

    def reset(self) -> None:
        """Start a new record: clears the streaming state."""
        self._need_calibration()
        self._reset()

    def update(self, scores) -> np.ndarray:
        """One sample's scores (one per channel) in; the alarms (bool, per channel) out."""
        self._need_calibration()
        if getattr(self, "_state", None) is None:
            raise NotCalibratedError(f"{self.display_name}: call reset() before update()")
        row = np.asarray(scores, dtype=np.float64)
        if row.shape != (self.channels,):
            raise ValueError(
                f"{self.display_name}: a sample of shape {row.shape}, calibrated on "
                f"{self.channels} channels"
            )
        return self._update(row)

    def _record(self, scores) -> np.ndarray:
        """``scores`` checked: one record (n, k) of the calibration's k channels."""
        try:
            (a,) = as_score_records([scores], width=self.channels)
        except ValueError as exc:
            raise ValueError(f"{self.display_name}: {exc} (its calibration's)") from None
        return a

    def run(self, scores) -> Evaluation:
        """A whole record from reset: alarms and statistic, shape (n, channels)."""
        self._need_calibration()
        a = self._record(scores)
        self._reset()
        alarms, stat = self._run(a)
        return Evaluation(self.display_name, alarms, stat, dict(self.calibration_))

    def resume(self, scores) -> Evaluation:
        """The next piece of the record the last ``run`` or ``resume`` went over, from the
        state it left (a long record in pieces): joined, the pieces' alarms and statistic
        equal one ``run`` over the whole record (``_run`` continues the state)."""
        self._need_calibration()
        if getattr(self, "_state", None) is None:
            raise NotCalibratedError(f"{self.display_name}: call run() before resume()")
        a = self._record(scores)
        alarms, stat = self._run(a)
        return Evaluation(self.display_name, alarms, stat, dict(self.calibration_))

    # -- to implement ------------------------------------------------------------------

    def _calibrate(self, records: CalibrationData, dt: float) -> np.ndarray:
        """The levels, one per channel (``records.width`` of them). ``records`` is a
        sequence of (n, channels) arrays (indexing gives a whole record); long ones are
        best read with ``records.pieces(i)``."""
        raise NotImplementedError

    def _reset(self) -> None:
        raise NotImplementedError

    def _update(self, row: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _run(self, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Default batch path: step ``_update``. Override with a compiled one."""
        n, channels = scores.shape
        alarms = np.zeros((n, channels), dtype=np.bool_)
        stat = np.zeros((n, channels))
        for k in range(n):
            alarms[k] = self._update(scores[k])
            stat[k] = self.last_statistic()
        return alarms, stat

    def last_statistic(self) -> np.ndarray:
        """The decision statistic after the last ``update`` (per channel)."""
        raise NotImplementedError
