"""Plug-in evaluators (tests/hostile_evaluators/) run in contestant processes that see
scores only: an honest copy of ``far`` scores exactly like the built-in, each broken one
ends as status rows saying why, and the built-in's rows do not change beside them."""

from pathlib import Path

import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import load_suite
from fdi_bench.bench.tasks import TIMING_FIELDS

from .test_sandbox import SCEN  # the same short back-motor fault

HOSTILE = Path(__file__).parents[1] / "hostile_evaluators"

SUITE = """
seeds = 1
calibration_seeds = 1
settling = 8.0
transition = 1.0
detectors = ["diff-residual"]

[[cases]]
scenario = "back.toml"
"""

FAR = "far[per_hour=100]"
WRITER = "plugins:WritesTheScores[per_hour=100]"  # tries to write into the scores it gets
TAKES_FAR = "plugins:TakesFarsName[per_hour=100]"  # reports the label far[per_hour=100]
# spec -> (row label, status, a fragment of the reason)
BREAKERS = {
    "plugins:ExitsInCalibrate": ("exits-in-calibrate", "crashed", "exit code 3"),
    "plugins:HangsInRun": ("hangs-in-run", "timeout", "2 s limit"),
    "plugins:NaNStatistic": ("nan-statistic", "non-finite", "statistic"),
    "plugins:TextState": ("text-state", "wrong-type", "notes_ is not numeric"),
    "plugins:RaisesInInit": ("plugins:RaisesInInit", "failed-to-load", "refuses to be built"),
}
_WHO = {"detector", "evaluator", *TIMING_FIELDS}


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    d = tmp_path_factory.mktemp("plugin-evaluators")
    (d / "back.toml").write_text(SCEN)
    (d / "suite.toml").write_text(SUITE)
    return load_suite(d / "suite.toml")


def _with(suite, evaluators):
    import dataclasses

    return dataclasses.replace(suite, evaluators=tuple(evaluators))


@pytest.fixture(scope="module")
def runs(suite):
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(HOSTILE))
        alone = run_suite(_with(suite, [FAR]), timeout=2.0, progress=False)
        # The plug-in reporting far's own label is listed first: the built-in keeps it.
        specs = [TAKES_FAR, FAR, "plugins:CopyOfFar[per_hour=100]", WRITER, *BREAKERS]
        beside = run_suite(_with(suite, specs), timeout=2.0, progress=False, checks=False)
    return alone, beside


def _rows(results, name):
    return [{k: v for k, v in r.items() if k not in _WHO}
            for r in results.runs if r["detector"] == name]  # fmt: skip


@pytest.mark.slow
def test_an_honest_plugin_evaluator_scores_exactly_like_the_builtin_it_copies(runs):
    alone, beside = runs
    expected = _rows(alone, f"diff-residual + {FAR}")
    assert expected and expected[0]["status"] == "ok" and expected[0]["detected"] == 1
    assert _rows(beside, "diff-residual + far-copy[per_hour=100]") == expected
    copy = next(c for c in beside.curves if c["detector"].endswith("far-copy[per_hour=100]"))
    ref = next(c for c in alone.curves if c["detector"].endswith(FAR))
    assert {k: v for k, v in copy.items() if k != "detector"} == {
        k: v for k, v in ref.items() if k != "detector"
    }


@pytest.mark.slow
def test_an_evaluator_writing_into_its_sealed_scores_changes_nothing_and_scores_honestly(runs):
    # The calibration scores are a sealed memory file: the writes are refused, so the
    # writer fits and scores exactly like the built-in it derives from.
    alone, beside = runs
    expected = _rows(alone, f"diff-residual + {FAR}")
    assert _rows(beside, "diff-residual + writes-scores[per_hour=100]") == expected


@pytest.mark.slow
def test_where_blocks_cannot_be_sealed_an_evaluator_writing_into_them_is_caught(
    suite, monkeypatch
):
    from fdi_bench.sandbox import transport

    monkeypatch.setattr(transport, "SEAL_RECORDS", False)  # named blocks, checked after use
    monkeypatch.syspath_prepend(str(HOSTILE))
    res = run_suite(_with(suite, [WRITER]), timeout=2.0, progress=False, checks=False)
    (row,) = [
        r
        for r in res.runs
        if r["detector"] == "diff-residual + writes-scores[per_hour=100]" and r["level"] == "own"
    ]
    assert row["status"] == "error" and "wrote into the shared" in row["reason"]


@pytest.mark.slow
def test_broken_plugin_evaluators_end_as_status_rows_with_their_reason(runs):
    _, beside = runs
    for spec, (label, status, fragment) in BREAKERS.items():
        rows = [
            r
            for r in beside.runs
            if r["detector"] == f"diff-residual + {label}" and r["level"] == "own"
        ]
        assert len(rows) == 1, spec
        assert rows[0]["status"] == status, (spec, rows[0]["reason"])
        assert fragment in rows[0]["reason"], (spec, rows[0]["reason"])


@pytest.mark.slow
def test_the_builtin_rows_are_identical_with_the_plugins_beside_them(runs):
    alone, beside = runs
    for name in ("diff-residual", f"diff-residual + {FAR}", "oracle", "no-alarm"):
        assert _rows(beside, name) == _rows(alone, name), name


@pytest.mark.slow
def test_a_plugin_reporting_a_builtins_label_is_renamed_and_the_run_goes_on(runs):
    _, beside = runs
    rows = _rows(beside, f"diff-residual + {FAR}~2")
    assert {r["level"] for r in rows} == {"own", "budget"}  # its copy at the budget too
    assert all(r["status"] == "ok" for r in rows)


@pytest.mark.slow
def test_with_the_checks_on_a_plugin_that_breaks_the_contract_is_not_run(suite, monkeypatch):
    monkeypatch.syspath_prepend(str(HOSTILE))
    res = run_suite(_with(suite, ["plugins:NaNStatistic"]), timeout=2.0, progress=False)
    (row,) = [
        r
        for r in res.runs
        if r["detector"] == "diff-residual + nan-statistic" and r["level"] == "own"
    ]
    assert row["status"] == "non-conformant"
    assert "check_output_shape_and_type" in row["reason"]
