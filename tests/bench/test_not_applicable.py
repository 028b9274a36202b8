"""A detector that declares the plants it supports is not run on another plant's suite:
its rows there are ``not-applicable`` (naming the plant and the ones it supports), it is
not ranked, and the other detectors' records are those of a run without it. A suite's
scenarios name one plant, ``Results.meta["plant"]``."""

import dataclasses

import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import Case, Suite, load_suite
from fdi_bench.bench.tasks import TIMING_FIELDS
from fdi_bench.sandbox.entrants import NOT_APPLICABLE, Contestant, not_applicable, supports
from fdi_bench.sandbox.server import _plants
from fdi_bench.score.results import Results
from fdi_bench.sim import plant as plant_registry
from fdi_bench.sim.plant import DEFAULT_PLANT, get_plant
from fdi_bench.sim.scenario import load_scenario
from fdi_bench.tomlfile import ScenarioError

from .test_sandbox import SCEN  # the same short back-motor fault

PLUGINS = """
import numpy as np

from fdi_bench.detect.detector import Detector


class _Angles(Detector):
    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return 10.0 * np.asarray(y[:2], dtype=float)

    def _run(self, meas):
        return 10.0 * np.array(meas.angles[:, :2], dtype=float)


class OtherPlantOnly(_Angles):
    name = "other-plant-only"
    plants = ("some-other",)


class DefaultPlantToo(_Angles):
    name = "default-plant-too"
    plants = ("some-other", "{default}")
""".replace("{default}", DEFAULT_PLANT)

SUITE = """
seeds = 1
calibration_seeds = 1
settling = 8.0
transition = 1.0
evaluators = ["cusum"]

[[cases]]
scenario = "back.toml"
"""
_WHO = set(TIMING_FIELDS)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """(a run with the plug-ins and diff-residual, one with diff-residual alone)."""
    d = tmp_path_factory.mktemp("not-applicable")
    (d / "back.toml").write_text(SCEN)
    (d / "suite.toml").write_text(SUITE)
    plugins = tmp_path_factory.mktemp("plugins")
    (plugins / "plants_declared.py").write_text(PLUGINS)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FDI_BENCH_DETECTOR_PATH", str(plugins))
        suite = load_suite(d / "suite.toml")
        specs = ["other-plant-only", "default-plant-too", "diff-residual"]
        both = run_suite(suite, detectors=specs, timeout=5.0, progress=False)
        alone = run_suite(suite, detectors=["diff-residual"], timeout=5.0, progress=False)
    return both, alone


def _rows(records, name):
    return [{k: v for k, v in r.items() if k not in _WHO}
            for r in records if r["detector"].split(" + ")[0] == name]  # fmt: skip


def test_a_detector_for_another_plant_gets_not_applicable_rows(runs):
    both, _ = runs
    rows = _rows(both.runs, "other-plant-only")
    assert rows and {r["status"] for r in rows} == {NOT_APPLICABLE}
    for r in rows:  # its own rows and its evaluator's
        assert "some-other" in r["reason"] and DEFAULT_PLANT in r["reason"]
    assert {r["detector"] for r in rows} >= {"other-plant-only", "other-plant-only + cusum"}
    assert not _rows(both.events, "other-plant-only")  # never run: no event scored
    assert not [t for t in both.thresholds if t["detector"] == "other-plant-only"]
    # Not a failure of the contestant: the run's failures do not list it.
    assert "other-plant-only" not in {f["detector"] for f in both.meta["failures"]}
    assert both.meta["records_failed"] == 0


def test_a_detector_that_lists_the_suites_plant_is_scored(runs):
    both, _ = runs
    rows = _rows(both.runs, "default-plant-too")
    assert rows and {r["status"] for r in rows} == {"ok"}
    assert _rows(both.events, "default-plant-too")


def test_the_other_detectors_records_do_not_change(runs):
    both, alone = runs
    for name in ("diff-residual", "oracle", "no-alarm"):
        for table in ("runs", "events", "thresholds"):
            expected = _rows(getattr(alone, table), name)
            assert expected, (name, table)
            assert _rows(getattr(both, table), name) == expected, (name, table)


def test_the_results_name_their_plant(runs):
    both, _ = runs
    assert both.meta["plant"] == DEFAULT_PLANT == both.plant
    # Results that name none (an old folder) are the default plant's.
    assert Results("old", {}).meta["plant"] == DEFAULT_PLANT
    assert Results("x", {"plant": "some-other"}).plant == "some-other"


def test_supports_and_not_applicable():
    any_plant = Contestant("a", "m:A", (), "a")
    other = dataclasses.replace(any_plant, plants=("some-other",))
    assert supports(any_plant, DEFAULT_PLANT) and not supports(other, DEFAULT_PLANT)
    assert not_applicable(any_plant, DEFAULT_PLANT) is any_plant
    u = not_applicable(other, DEFAULT_PLANT)
    assert (u.name, u.status) == ("a", NOT_APPLICABLE)
    assert "some-other" in u.reason and DEFAULT_PLANT in u.reason


class _Declares:
    def __init__(self, plants):
        self.plants = plants


@pytest.mark.parametrize(
    "plants, expected",
    [(None, None), (("a", "b"), ["a", "b"]), (["a"], ["a"]), ((), [])],
)
def test_declared_plants_are_reported(plants, expected):
    assert _plants(_Declares(plants)) == expected


@pytest.mark.parametrize("plants", ["helicopter", ("a", 1), ("x" * 101,), 3, ("",)])
def test_malformed_plants_are_refused(plants):
    assert isinstance(_plants(_Declares(plants)), str)


class _Other(type(get_plant())):
    kind = "h2-other"


def test_a_suite_of_two_plants_fails_to_load_naming_them(monkeypatch):
    monkeypatch.setitem(plant_registry._REGISTRY, "h2-other", _Other())
    paper = load_scenario("paper")
    other = dataclasses.replace(paper, id="paper-elsewhere", kind="h2-other")
    one = Suite("s", "", (Case("paper", paper, "g"),), source="suite.toml")
    assert one.plant == DEFAULT_PLANT
    with pytest.raises(ScenarioError) as e:
        Suite("s", "", (Case("paper", paper, "g"), Case("x", other, "g")), source="suite.toml")
    msg = str(e.value)
    assert msg.startswith("suite.toml: cases:")
    assert f"{DEFAULT_PLANT}: paper" in msg and "h2-other: paper-elsewhere" in msg
    assert Suite("s", "", (Case("x", other, "g"),)).plant == "h2-other"
