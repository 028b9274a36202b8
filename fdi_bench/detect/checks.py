"""Conformance checks for detectors, in the spirit of scikit-learn's ``check_estimator``.

``check_detector(det)`` runs every check on a short closed-loop record with a fault and
raises ``AssertionError`` naming the first one that fails; ``iter_checks`` yields the
individual checks so that a test suite or ``fdi-bench check`` can report each one. The
record is the plant's :attr:`~fdi_bench.sim.plant.Plant.check_scenario`: the default
plant's, or the first of the plants a detector is written for.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import inspect
import pickle
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from fdi_bench.detect.detector import Detector, Measurements, NotResetError, as_measurements
from fdi_bench.detect.measurements import OPAQUE_SOURCE
from fdi_bench.sim.plant import DEFAULT_PLANT, get_plant

__all__ = [
    "CheckResult",
    "iter_checks",
    "check_detector",
    "run_checks",
    "check_trace",
    "check_scenario",
    "check_plant",
    "collect",
]


def check_scenario(plant: str = DEFAULT_PLANT) -> dict:
    """The plant's short check scenario as a scenario dict (its ``[plant] kind`` set)."""
    system = get_plant(plant)
    if system.check_scenario is None:
        raise ValueError(f"plant {plant!r} has no check scenario (Plant.check_scenario)")
    data = copy.deepcopy(dict(system.check_scenario))
    if plant != DEFAULT_PLANT:
        data["plant"] = {**data.get("plant", {}), "kind": plant}
    return data


def _simulate_check(gyros: bool, plant: str = DEFAULT_PLANT):
    from fdi_bench.sim.scenario import scenario_from_dict
    from fdi_bench.sim.simulation import simulate

    data = check_scenario(plant)
    data["sensors"] = {**data.get("sensors", {}), "gyros": gyros}
    return simulate(scenario_from_dict(data, source="<checks>"), seed=0)


@functools.cache
def check_trace(gyros: bool = False, plant: str = DEFAULT_PLANT):
    """The short simulated record the checks run on (cached per process)."""
    return _simulate_check(gyros, plant)


def check_plant(det: Detector) -> str:
    """The plant a detector is checked on: the default one if it runs on it, else the
    first of its :attr:`~Detector.plants`."""
    if det.supports(DEFAULT_PLANT):
        return DEFAULT_PLANT
    return det.plants[0]


@functools.cache
def _check_data(gyros: bool, plant: str = DEFAULT_PLANT) -> Measurements:
    # Measurements only, read-only, with an opaque source: where the checks run (in a
    # contestant's process) no trace is kept, and they look like any scored record.
    meas = as_measurements(_simulate_check(gyros, plant))
    arrays = {}
    for name in ("t", "angles", "inputs", "rates"):
        a = getattr(meas, name)
        if a is not None:
            a = a.copy()
            a.flags.writeable = False
        arrays[name] = a
    return dataclasses.replace(meas, **arrays, source=OPAQUE_SOURCE)


@dataclass(frozen=True)
class CheckResult:
    """One check's outcome; ``skipped`` when a check it builds on failed (one failure per
    cause, not a cascade)."""

    name: str
    passed: bool
    message: str = ""
    skipped: bool = False

    @property
    def failed(self) -> bool:
        return not self.passed and not self.skipped


def _values(det: Detector, meas: Measurements) -> np.ndarray:
    return det.run(meas).values


def _stepped(det: Detector, meas: Measurements) -> np.ndarray:
    det.reset(meas.info)
    y = meas.outputs
    return np.array([det.update(meas.t[k], y[k], meas.inputs[k]) for k in range(len(meas))])


def check_keyword_only_params(det: Detector, meas: Measurements) -> None:
    sig = inspect.signature(type(det).__init__)
    positional = [
        p.name
        for p in sig.parameters.values()
        if p.name != "self" and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
    ]
    assert not positional, (
        f"parameter(s) {', '.join(positional)} can be given by position; declare them "
        "after * in __init__ (keyword-only)"
    )


def check_params_stored_as_given(det: Detector, meas: Measurements) -> None:
    missing = [n for n in det._param_names() if not hasattr(det, n)]
    assert not missing, (
        f"__init__ does not store parameter(s) {', '.join(missing)} as attributes of the "
        "same name (get_params() reads them back)"
    )


def check_output_width(det: Detector, meas: Measurements) -> None:
    d = copy.deepcopy(det)  # not clone(): that needs the parameters checked above
    d.reset(meas.info)
    out = np.asarray(d.update(meas.t[0], meas.outputs[0], meas.inputs[0]))
    names = d.output_names
    assert out.ndim == 1 and out.shape[0] == len(names), (
        f"update() returned shape {out.shape}, expected ({len(names)},): {', '.join(names)}"
    )


def check_params_round_trip(det: Detector, meas: Measurements) -> None:
    params = det.get_params()
    twin = type(det)(**params)
    assert twin.get_params() == params, "get_params() does not round-trip through __init__"
    assert twin.display_name == det.display_name, "the name depends on more than the params"
    assert det.clone().get_params() == params


def check_update_before_reset_raises(det: Detector, meas: Measurements) -> None:
    fresh = det.clone()
    try:
        fresh.update(0.0, meas.outputs[0], meas.inputs[0])
    except NotResetError:
        return
    raise AssertionError("update() before reset() must raise NotResetError")


def check_output_shape_and_finite(det: Detector, meas: Measurements) -> None:
    res = det.run(meas)
    v = res.values
    k = len(det.output_names)
    assert isinstance(v, np.ndarray), f"values must be a numpy array, got {type(v).__name__}"
    assert v.shape == (len(meas), k), f"values shape {v.shape}, expected {(len(meas), k)}"
    assert v.dtype == np.float64, f"values dtype {v.dtype}, expected float64"
    assert np.all(np.isfinite(v)), "values contain NaN or inf"
    cols = list(res.to_frame().columns)
    want = ["t", *meas.spec.score_names]
    assert cols[: len(want)] == want, f"to_frame() columns start {cols[: len(want)]}"


def check_same_input_same_output(det: Detector, meas: Measurements) -> None:
    a, b = _values(det.clone(), meas), _values(det.clone(), meas)
    assert np.array_equal(a, b, equal_nan=True), "two runs on the same input differ"


def check_reset_clears_state(det: Detector, meas: Measurements) -> None:
    d = det.clone()
    d.run(meas.slice(len(meas) // 2))  # leave state behind
    again = _values(d, meas)
    fresh = _values(det.clone(), meas)
    assert np.array_equal(again, fresh, equal_nan=True), "reset() does not clear state"


def check_run_equals_update(det: Detector, meas: Measurements) -> None:
    ran = _values(det.clone(), meas)
    stepped = _stepped(det.clone(), meas)
    assert stepped.shape == ran.shape, f"update() rows {stepped.shape} vs run() {ran.shape}"
    close = np.isclose(ran, stepped, rtol=1e-9, atol=1e-9, equal_nan=True)
    if not close.all():
        k = int(np.argmax(np.any(~close, axis=1)))
        raise AssertionError(f"run() and stepping update() differ first at sample {k}")


def check_resume_continues_the_record(det: Detector, meas: Measurements) -> None:
    whole = _values(det.clone(), meas)
    d = det.clone()
    cuts = [len(meas) // 3, len(meas) // 2, len(meas)]
    parts = [d.run(meas.slice(cuts[0])).values]
    parts += [d.resume(meas.piece(a, b)).values for a, b in zip(cuts, cuts[1:], strict=False)]
    joined = np.concatenate(parts)
    assert joined.shape == whole.shape, f"pieces give {joined.shape} rows, run() {whole.shape}"
    close = np.isclose(whole, joined, rtol=1e-9, atol=1e-9, equal_nan=True)
    if not close.all():
        k = int(np.argmax(np.any(~close, axis=1)))
        raise AssertionError(
            f"run() then resume() differ from one run() first at sample {k}: _run() must "
            "continue the state that reset() and earlier samples left"
        )


def check_causal(det: Detector, meas: Measurements) -> None:
    cut = len(meas) // 2
    rng = np.random.default_rng(12345)
    future = Measurements(
        meas.t,
        meas.angles + rng.uniform(-0.05, 0.05, meas.angles.shape),
        meas.inputs + rng.uniform(-2.0, 2.0, meas.inputs.shape),
        meas.dt,
        meas.model,
        None if meas.rates is None else meas.rates + rng.uniform(-0.1, 0.1, meas.rates.shape),
        meas.source,
        meas.plant,
    )
    a = _values(det.clone(), meas)
    b = _values(det.clone(), meas.replace_from(cut, future))
    assert np.array_equal(a[:cut], b[:cut], equal_nan=True), (
        "changing future samples changed past outputs"
    )
    assert not np.array_equal(a[cut:], b[cut:], equal_nan=True), (
        "the outputs ignore the measurements"
    )


def check_pickle(det: Detector, meas: Measurements) -> None:
    fresh = pickle.loads(pickle.dumps(det.clone()))
    assert fresh.get_params() == det.get_params(), "params change through pickle"
    d = det.clone()
    d.reset(meas.info)
    y = meas.outputs
    half = len(meas) // 2
    for k in range(half):
        d.update(meas.t[k], y[k], meas.inputs[k])
    twin = pickle.loads(pickle.dumps(d))
    for k in range(half, min(len(meas), half + 200)):
        a = d.update(meas.t[k], y[k], meas.inputs[k])
        b = twin.update(meas.t[k], y[k], meas.inputs[k])
        assert np.array_equal(a, b, equal_nan=True), (
            "a pickled detector does not continue identically"
        )


# The others build on these: if one fails, they are skipped rather than failed.
BASIC = ("check_keyword_only_params", "check_params_stored_as_given", "check_output_width")

CHECKS: tuple[Callable[[Detector, Measurements], None], ...] = (
    check_keyword_only_params,
    check_params_stored_as_given,
    check_output_width,
    check_params_round_trip,
    check_update_before_reset_raises,
    check_output_shape_and_finite,
    check_same_input_same_output,
    check_reset_clears_state,
    check_run_equals_update,
    check_resume_continues_the_record,
    check_causal,
    check_pickle,
)


def iter_checks(
    det: Detector, *, gyros: bool = False, plant: str | None = None
) -> Iterator[tuple[str, Callable[[], None]]]:
    """Yield ``(name, check)``; calling ``check()`` raises ``AssertionError`` on failure.
    The record is ``plant``'s check scenario (default :func:`check_plant`)."""
    kind = plant or check_plant(det)
    for fn in CHECKS:
        yield fn.__name__, functools.partial(lambda f: f(det, _check_data(gyros, kind)), fn)


def run_checks(
    det: Detector, *, gyros: bool = False, plant: str | None = None
) -> list[CheckResult]:
    """Run every check and collect the outcomes (exceptions become failures). A check is
    skipped when a basic one (:data:`BASIC`) has failed, and when the outputs are not
    finite the comparisons are NaN-tolerant: one failure per cause."""
    return collect(iter_checks(det, gyros=gyros, plant=plant), BASIC)


def collect(checks, basic: tuple[str, ...]) -> list[CheckResult]:
    """Outcomes of ``(name, check)`` pairs; after a failed ``basic`` check the others
    are skipped."""
    out = []
    broken = ""
    for name, check in checks:
        if broken and name not in basic:
            out.append(CheckResult(name, False, f"not run: {broken} failed", skipped=True))
            continue
        try:
            check()
        except Exception as exc:
            msg = str(exc) if isinstance(exc, AssertionError) else f"{type(exc).__name__}: {exc}"
            out.append(CheckResult(name, False, msg[:600]))
            if name in basic:
                broken = broken or name
        else:
            out.append(CheckResult(name, True))
    return out


def check_detector(det: Detector, *, gyros: bool = False, plant: str | None = None) -> None:
    """Raise ``AssertionError`` naming the first failed check; return None if all pass."""
    for r in run_checks(det, gyros=gyros, plant=plant):
        if r.failed:
            raise AssertionError(f"{det.display_name}: {r.name}: {r.message}")
