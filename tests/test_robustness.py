"""Broken plug-ins are contained, diverging runs are scored, bad CLI input gets one line."""

import json
from pathlib import Path

import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import load_suite
from fdi_bench.bench.tasks import TIMING_FIELDS
from fdi_bench.cli import main
from fdi_bench.report import display_frame, format_table, leaderboard

BROKEN = Path(__file__).parent / "broken_detectors"

SCEN = """
duration = 25.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.7
start = 15.0
"""

SUITE = """
seeds = 2
calibration_seeds = 1
settling = 10.0
transition = 1.0

[[cases]]
scenario = "back.toml"
"""

# spec -> (row name, status, a fragment of the reason)
EXPECTED = {
    "broken_raises:Raises": ("raises", "error", "boom"),
    "broken_raises:RaisesLate": ("raises-late", "error", "ValueError: too many samples"),
    "broken_shape:WrongShape": ("wrong-shape", "wrong-shape", "expected"),
    "broken_nan:NaNs": ("nans", "non-finite", "NaN or inf"),
    "broken_slow:Slow": ("slow", "timeout", "2 s"),
    "broken_noncausal:Peeks": ("peeks", "non-conformant", "check_causal"),
    "broken_import:NeverLoads": (
        "broken_import:NeverLoads",
        "failed-to-load",
        "ModuleNotFoundError",
    ),
}


@pytest.fixture(scope="module")
def suite_path(tmp_path_factory):
    d = tmp_path_factory.mktemp("robust")
    (d / "back.toml").write_text(SCEN)
    (d / "suite.toml").write_text(SUITE)
    return d / "suite.toml"


@pytest.fixture
def broken_path(monkeypatch):
    monkeypatch.syspath_prepend(str(BROKEN))


def _strip(rows):
    return json.dumps(
        [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows], sort_keys=True
    )


@pytest.mark.slow
def test_broken_detectors_are_marked_and_the_good_ones_unchanged(suite_path, broken_path):
    specs = ["diff-residual", *EXPECTED]
    mixed = run_suite(load_suite(suite_path), detectors=specs, timeout=2.0, progress=False)
    alone = run_suite(load_suite(suite_path), detectors=["diff-residual"], progress=False)
    for spec, (name, status, fragment) in EXPECTED.items():
        rows = [r for r in mixed.runs if r["detector"] == name and r["level"] == "own"]
        assert len(rows) == 2, spec  # one per seed: the row is there, not hidden
        assert {r["status"] for r in rows} == {status}, (spec, rows[0]["reason"])
        assert fragment in rows[0]["reason"], (spec, rows[0]["reason"])
    good = [r for r in mixed.runs if r["detector"] in ("diff-residual", "oracle", "no-alarm")]
    assert _strip(good) == _strip(alone.runs)
    assert mixed.meta["records_failed"] > 0
    assert {f["detector"] for f in mixed.meta["failures"]} == {v[0] for v in EXPECTED.values()}
    # The leaderboard shows the failures instead of hiding them.
    board = display_frame(leaderboard(mixed))
    shown = dict(zip(board["detector"], board["status"], strict=True))
    for name, status, _ in EXPECTED.values():
        assert shown[name].startswith(status)
    assert shown["diff-residual"] == "ok"


@pytest.mark.slow
def test_strict_makes_a_failure_a_non_zero_exit(suite_path, broken_path, tmp_path, capsys):
    args = [
        "run",
        str(suite_path),
        "--jobs",
        "1",
        "--no-figures",
        "--no-progress",
        "--format",
        "csv",
        "--detectors",
        "diff-residual,broken_nan:NaNs",
    ]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert "detector nans non-finite" in capsys.readouterr().err
    assert main([*args, "--out", str(tmp_path / "b"), "--strict"]) == 1


DIVERGING = """
duration = 40.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.3
start = 12.0
[[faults]]
motor = "front"
gamma = 0.7
start = 30.0
"""


def test_a_diverging_run_is_reported_with_its_time_and_scored_as_missed(tmp_path):
    (tmp_path / "div.toml").write_text(DIVERGING)
    (tmp_path / "suite.toml").write_text(SUITE.replace("back.toml", "div.toml"))
    res = run_suite(
        load_suite(tmp_path / "suite.toml"), detectors=["diff-residual"], progress=False
    )
    runs = [r for r in res.runs if r["detector"] == "diff-residual"]
    assert all(r["diverged"] and 12.0 < r["diverged_at"] < 30.0 for r in runs)
    lost = [e for e in res.events if e["detector"] == "diff-residual" and e["motor"] == "front"]
    assert len(lost) == 2 * 2  # one per seed, at each level
    assert all(e["lost_to_divergence"] and not e["detected"] for e in lost)
    row = leaderboard(res).set_index("detector").loc["diff-residual"]
    assert row["diverged_runs"] == 2 and row["events"] == 4
    text = format_table(res, "table")
    assert "nan" not in text.lower() and "2 (2 diverged)" in text


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["run", "paper", "--seeds", "0"], "--seeds: must be a whole number >= 1"),
        (["run", "paper", "--seeds", "many"], "--seeds: must be a whole number"),
        (["run", "paper", "--timeout", "-1"], "--timeout: must be a number of seconds"),
        (["run", "paper", "--jobs", "0"], "--jobs: must be a whole number"),
        (["run", "paper", "--format", "xml"], "--format: invalid choice"),
        (["run", "paper", "--sandbox", "docker"], "--sandbox: invalid choice"),
        (["run", "paper", "--memory-limit", "abc"], "--memory-limit: must be a number of GiB"),
        (["run", "paper", "--process-limit", "0"], "--process-limit: must be a number of"),
        (["run", "paper", "--cpu-limit", "-5"], "--cpu-limit: must be a number of seconds"),
        (["run", "paper", "--file-size-limit", "1e9"], "--file-size-limit: must be a number"),
        (["run", "paper", "--detectors", "nope"], "unknown detector 'nope'"),
        (["run", "paper", "--detectors", "diff-residual[mu_F=x]"], "literal"),
        (
            ["run", "paper", "--scenarios", "nothere"],
            "neither a case of this suite nor a scenario",
        ),
        (["run", "paper", "--out", "/proc/forbidden/x"], "--out"),
        (["simulate", "paper", "--seed", "-3"], "--seed: must be a non-negative integer"),
        (["simulate", "fault-free", "--out", "/proc/forbidden/t.csv"], "--out"),
        (["detect", "diff-residual", "log.csv", "--plot", "/proc/forbidden/r.png"], "--plot"),
        (["detect", "nope", "log.csv"], "unknown detector"),
        (["detect", "diff-residual[order=9]", "log.csv"], "order must be"),
        (["detect", "diff-residual[mu_F='a']", "log.csv"], "mu_F must be a number >= 0"),
        (["detect", "sm-uio[rho_1=(0,)]", "log.csv"], "injection gains must be"),
        (["detect", "sm-uio[A22s_1=(1.0,)]", "log.csv"], "Hurwitz"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_cli_arguments_exit_2_with_one_line(argv, fragment, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    import fdi_bench

    fdi_bench.simulate(
        fdi_bench.load_scenario("fault-free").with_changes(
            {"duration": 1.0, "sample_period": 1e-3}
        )
    ).measured_frame().to_csv("log.csv", index=False)
    with pytest.raises(SystemExit) as info:
        raise SystemExit(main(argv))
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err
    assert err.strip().count("\n") == 0, err
