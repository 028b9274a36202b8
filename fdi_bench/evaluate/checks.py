"""Conformance checks for evaluators, the twin of :mod:`fdi_bench.detect.checks`.

On synthetic scores of two channels (fault-free noise to calibrate on; a record with a
step on each channel to evaluate), each check raises ``AssertionError`` when the evaluator
breaks the contract: keyword-only parameters stored as given, no run before calibration,
boolean alarms and a finite statistic of shape (n, channels) and one level per channel,
a clear ValueError for a record of other channels than the calibration's, determinism,
``reset`` clears state, ``run`` equals stepping ``update`` (streaming = batch),
causality, and pickling.
"""

from __future__ import annotations

import functools
import pickle
from collections.abc import Callable, Iterator

import numpy as np

from fdi_bench.detect.checks import (
    CheckResult,
    check_keyword_only_params,
    check_params_round_trip,
    check_params_stored_as_given,
    collect,
)
from fdi_bench.evaluate.evaluator import Evaluator, NotCalibratedError

__all__ = ["iter_checks", "run_checks", "check_evaluator"]

DT = 1e-3


@functools.cache
def _data() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(20201)
    cal = rng.standard_normal((20_000, 2))
    rec = rng.standard_normal((4_000, 2))
    rec[1_500:, 1] += 4.0  # a step on the second channel, then on the first one
    rec[2_500:3_000, 0] -= 5.0
    return cal, rec


def _calibrated(ev: Evaluator) -> Evaluator:
    return ev.clone().calibrate([_data()[0]], DT)


def check_run_before_calibrate_raises(ev: Evaluator) -> None:
    try:
        ev.clone().run(_data()[1])
    except NotCalibratedError:
        return
    raise AssertionError("run() before calibrate() must raise NotCalibratedError")


def check_output_shape_and_type(ev: Evaluator) -> None:
    res = _calibrated(ev).run(_data()[1])
    n, k = _data()[1].shape
    assert res.alarms.shape == (n, k) and res.alarms.dtype == np.bool_, (
        f"alarms must be bool of shape ({n}, {k}), got {res.alarms.dtype} {res.alarms.shape}"
    )
    assert res.statistic.shape == (n, k), (
        f"statistic must have shape ({n}, {k}), got {res.statistic.shape}"
    )
    assert np.all(np.isfinite(res.statistic)), "the statistic has NaN or infinite values"
    thr = np.asarray(_calibrated(ev).thresholds_)
    assert thr.shape == (k,), f"thresholds_ must hold one level per channel ({k}), got {thr.shape}"
    other = _data()[1][:, :1].copy()  # one channel where it was calibrated on two
    try:
        _calibrated(ev).run(other)
    except ValueError:
        pass
    else:
        raise AssertionError(
            f"run() on {other.shape[1]} channel(s) after calibrating on {k} must raise ValueError"
        )


def check_same_input_same_output(ev: Evaluator) -> None:
    a, b = _calibrated(ev).run(_data()[1]), _calibrated(ev).run(_data()[1])
    assert np.array_equal(a.alarms, b.alarms), "two runs on the same scores differ"


def check_reset_clears_state(ev: Evaluator) -> None:
    e = _calibrated(ev)
    first = e.run(_data()[1]).alarms
    e.run(_data()[1][::-1].copy())
    assert np.array_equal(e.run(_data()[1]).alarms, first), "run() depends on earlier runs"


def check_run_equals_update(ev: Evaluator) -> None:
    rec = _data()[1]
    batch = _calibrated(ev).run(rec)
    e = _calibrated(ev)
    e.reset()
    alarms = np.zeros_like(batch.alarms)
    stat = np.zeros_like(batch.statistic)
    for k, row in enumerate(rec):
        alarms[k] = e.update(row)
        stat[k] = e.last_statistic()
    bad = np.flatnonzero((alarms != batch.alarms).any(axis=1))
    assert not bad.size, f"update() and run() disagree from sample {bad[0]} on"
    assert np.array_equal(stat, batch.statistic), "update() and run() statistics differ"


def check_causal(ev: Evaluator) -> None:
    rec = _data()[1]
    full = _calibrated(ev).run(rec).alarms
    cut = 2_000
    part = _calibrated(ev).run(rec[:cut].copy()).alarms
    assert np.array_equal(full[:cut], part), "alarms before a sample depend on later samples"


def check_pickle(ev: Evaluator) -> None:
    e = _calibrated(ev)
    twin = pickle.loads(pickle.dumps(e))
    assert np.array_equal(twin.run(_data()[1]).alarms, e.run(_data()[1]).alarms), (
        "a pickled and restored evaluator gives other alarms"
    )


BASIC = ("check_keyword_only_params", "check_params_stored_as_given")

CHECKS: tuple[Callable[[Evaluator], None], ...] = (
    lambda ev: check_keyword_only_params(ev, None),
    lambda ev: check_params_stored_as_given(ev, None),
    lambda ev: check_params_round_trip(ev, None),
    check_run_before_calibrate_raises,
    check_output_shape_and_type,
    check_same_input_same_output,
    check_reset_clears_state,
    check_run_equals_update,
    check_causal,
    check_pickle,
)
NAMES = (*BASIC, "check_params_round_trip", *(fn.__name__ for fn in CHECKS[3:]))


def iter_checks(ev: Evaluator) -> Iterator[tuple[str, Callable[[], None]]]:
    """Yield ``(name, check)``; calling ``check()`` raises ``AssertionError`` on failure."""
    for name, fn in zip(NAMES, CHECKS, strict=True):
        yield name, functools.partial(fn, ev)


def run_checks(ev: Evaluator) -> list[CheckResult]:
    """Every check's outcome; after a failed basic check the rest are skipped."""
    return collect(iter_checks(ev), BASIC)


def check_evaluator(ev: Evaluator) -> None:
    """Raise ``AssertionError`` naming the first failed check; None if all pass."""
    for r in run_checks(ev):
        if r.failed:
            raise AssertionError(f"{ev.display_name}: {r.name}: {r.message}")
