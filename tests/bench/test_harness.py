import json
from pathlib import Path

import numpy as np
import pytest

import fdi_bench.bench.harness as harness
import fdi_bench.bench.tasks as tasks
from fdi_bench.bench.suite import load_suite
from fdi_bench.cli import main
from fdi_bench.plants.helicopter.report import kf_table
from fdi_bench.report import (
    format_table,
    leaderboard,
    load_results,
    markdown_report,
    save_results,
)
from fdi_bench.score.results import SeriesKey

SCEN = """
duration = 30.0
sample_period = 1e-3
{extra}
"""

SUITE = """
description = "small test suite"
seeds = 2
calibration_seeds = 1
settling = 10.0
transition = 3.0
detectors = ["diff-residual"]

[[cases]]
scenario = "back.toml"
group = "back"

[[cases]]
scenario = "kf.toml"
group = "kf"
calibration = ["recalibrated", "nominal"]
"""


@pytest.fixture(scope="module")
def suite_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("suite")
    (d / "back.toml").write_text(
        SCEN.format(extra='[[faults]]\nmotor = "back"\ngamma = 0.7\nstart = 15.0')
    )
    (d / "kf.toml").write_text(SCEN.format(extra="[plant]\nK_f = 0.2\n[model]\nK_f = 0.3"))
    (d / "small.toml").write_text(SUITE)
    return d / "small.toml"


@pytest.fixture(scope="module")
def results(suite_file):
    return harness.run_suite(load_suite(suite_file), progress=False)


def test_each_case_and_seed_is_simulated_once_and_shared(suite_file, monkeypatch):
    calls = []
    real = tasks.simulate

    def counting(sc, seed, salt=None):
        calls.append((sc.id, seed))
        return real(sc, seed, salt)

    monkeypatch.setattr(tasks, "simulate", counting)
    res = harness.run_suite(load_suite(suite_file), progress=False)
    cal = [c for c in calls if "~" in c[0]]
    ev = [c for c in calls if "~" not in c[0]]
    # 2 cases x 2 seeds; calibration: back (shared base), kf recalibrated, kf nominal.
    assert sorted(ev) == [("back", 0), ("back", 1), ("kf", 0), ("kf", 1)]
    assert len(cal) == 3
    assert not {s for _, s in cal} & {s for _, s in ev}
    own = [r for r in res.runs if r["level"] == "own"]
    assert len(own) == 2 * 3 * 1 + 2 * 3 * 2  # (back: 3 rows/seed, kf: 3 x 2 cals)
    assert len(res.runs) == 2 * len(own)  # and each row again at the false-alarm budget


def test_with_evaluators_each_calibration_run_is_still_simulated_once(suite_file, monkeypatch):
    # The rule's thresholds and the evaluators' fit are computed on one simulation of
    # each fault-free run, not one each.
    import dataclasses

    calls = []
    real, real_chunks = tasks.simulate, tasks.simulate_chunks

    def counting(sc, seed, salt=None):
        calls.append((sc.id, seed))
        return real(sc, seed, salt)

    def counting_chunks(sc, seed, chunk=60.0, salt=None):
        calls.append((sc.id, seed))
        return real_chunks(sc, seed, chunk, salt)

    monkeypatch.setattr(tasks, "simulate", counting)
    monkeypatch.setattr(tasks, "simulate_chunks", counting_chunks)
    suite = dataclasses.replace(load_suite(suite_file), evaluators=("threshold", "cusum"))
    res = harness.run_suite(suite, progress=False)
    cal = [c for c in calls if "~" in c[0]]
    assert len(cal) == len(set(cal)) == 3
    cusum = [r for r in res.runs if r["detector"] == "diff-residual + cusum"]
    assert cusum and all(r["status"] == "ok" for r in cusum)  # fitted on those runs
    assert list(res.meta["phases_s"])[1] == "calibrate and fit"


def test_a_calibration_split_by_entrants_gives_the_records_of_the_whole(suite_file, monkeypatch):
    # 3 calibration scenarios on 2 workers: the last is split in two, each part scoring
    # some of the entrants on the same runs. Every record is the same as unsplit.
    import dataclasses

    from fdi_bench.bench import plan
    from fdi_bench.bench.tasks import TIMING_FIELDS

    suite = dataclasses.replace(load_suite(suite_file), evaluators=("threshold", "cusum"))
    whole = harness.run_suite(suite, progress=False, cache=False)
    made = []

    def for_two_workers(tasks_, jobs):  # in this process, as a pool of 2 would get them
        out = plan.balanced(tasks_, 2)
        made.append([len(t.fit.entrants) for t in out])
        return out

    monkeypatch.setattr(harness, "balanced", for_two_workers)
    split = harness.run_suite(suite, progress=False, cache=False)
    # Every entrant is fitted (the references for the rule at the budget); the last task
    # in two parts: the detector and no-alarm in one, the oracle in the other.
    assert made == [[3, 3, 2, 1]]

    def strip(rows):
        return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]

    assert strip(split.runs) == strip(whole.runs)
    assert split.events == whole.events
    assert split.thresholds == whole.thresholds


class _Entrant:
    def __init__(self, name):
        self.display_name = name


def _runs_task(names, seeds=2):
    from fdi_bench.bench.tasks import CalibrationRunsTask, CalibrationTask, FitTask

    ents = [_Entrant(n) for n in names]
    cals = [CalibrationTask(None, s, list(ents), "max", 1.0, keys=[f"c{s}-{n}" for n in names])
            for s in range(seeds)]  # fmt: skip
    fit = FitTask(None, list(range(seeds)), list(ents[:-1]), [], 1.0,
                  keys=[[f"f-{n}"] for n in names[:-1]])  # fmt: skip
    return CalibrationRunsTask(cals, fit)


@pytest.mark.parametrize(
    ("n_tasks", "jobs", "want"),
    [(7, 2, 8), (6, 2, 6), (7, 1, 7), (5, 4, 8), (6, 4, 8), (7, 4, 7), (1, 2, 2)],
)
def test_only_a_last_round_short_of_workers_is_split(n_tasks, jobs, want):
    from fdi_bench.bench.plan import balanced

    tasks_ = [_runs_task(["a", "b", "c", "d", "ref"]) for _ in range(n_tasks)]
    assert len(balanced(tasks_, jobs)) == want


def test_a_split_keeps_every_entrant_with_its_own_keys_once():
    from fdi_bench.bench.plan import split_by_entrants

    task = _runs_task(["a", "b", "c", "ref"], seeds=3)
    parts = split_by_entrants(task, 3)
    assert len(parts) == 3

    def pairs(tasks_, of):
        return sorted((d.display_name, str(k)) for t in tasks_ for c in of(t)
                      for d, k in zip(c.entrants, c.keys, strict=True))  # fmt: skip

    for of in (lambda t: t.calibrations, lambda t: [t.fit]):
        assert pairs(parts, of) == pairs([task], of)
    assert [[d.display_name for d in p.calibrations[0].entrants] for p in parts] == [
        ["a", "ref"],
        ["b"],
        ["c"],
    ]
    assert all(p.calibrations[i].seed == i for p in parts for i in range(3))
    assert split_by_entrants(task, 9)[-1].calibrations[0].entrants[0].display_name == "ref"
    assert len(split_by_entrants(_runs_task(["a"]), 2)) == 1


def test_references_bound_the_table(results):
    board = leaderboard(results)
    back = board[board["group"] == "back"].set_index("detector")
    assert back.loc["oracle", "detection_rate"] == 1.0
    assert back.loc["oracle", "median_delay_s"] == pytest.approx(0.0, abs=1e-3)
    assert back.loc["no-alarm", "detection_rate"] == 0.0
    assert back.loc["no-alarm", "false_alarms_per_min"] == 0.0
    assert back.loc["diff-residual", "rank"] == 1
    assert back.loc["oracle", "rank"] is None and bool(back.loc["oracle", "reference"])


def test_diff_residual_detects_and_isolates_the_back_fault(results):
    ev = [e for e in results.events if e["detector"] == "diff-residual" and e["case"] == "back"]
    assert {e["level"] for e in ev} == {"own", "budget"}
    assert len(ev) == 2 * 2 and all(e["detected"] and e["isolated"] for e in ev)
    assert all(0 < e["delay"] < 3.0 for e in ev)


def test_kf_mismatch_nominal_alarms_recalibrated_does_not(results):
    kf = kf_table(results).set_index(["detector", "calibration"])
    nominal = kf.loc[("diff-residual", "nominal")]
    recal = kf.loc[("diff-residual", "recalibrated")]
    assert nominal["false_alarm_fraction"] > 0.5  # the 2.97 V offset sits over the threshold
    assert recal["false_alarm_fraction"] < 0.05
    # offset (tau_g/L_a)(1/0.2 - 1/0.3) implies the true K_f back
    assert recal["implied_K_f"] == pytest.approx(0.2, rel=0.03)


def test_records_round_trip_and_report_re_renders_identically(results, tmp_path):
    save_results(results, tmp_path)
    again = load_results(tmp_path)
    for fmt in ("table", "markdown", "csv", "json"):
        assert format_table(again, fmt) == format_table(results, fmt)
    assert markdown_report(again) == markdown_report(results)
    assert again.curves == results.curves and len(results.curves) > 0
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.slow
def test_cli_run_json_prints_only_json_and_report_matches(suite_file, tmp_path, capsys):
    out = tmp_path / "res"
    assert (
        main(
            [
                "run",
                str(suite_file),
                "--out",
                str(out),
                "--format",
                "json",
                "--seeds",
                "1",
                "--no-progress",
                "--profile",
            ]
        )
        == 0
    )
    cap = capsys.readouterr()
    payload = json.loads(cap.out)
    # --profile: every phase's wall time on stderr, as the run's meta records them
    phases = payload["meta"]["phases_s"]
    assert list(phases)[:2] == ["load and check", "calibrate and fit"]
    for name in [*phases, "write records and tables", "draw figures", "total"]:
        line = next(ln for ln in cap.err.splitlines() if ln.startswith(name + " "))
        assert float(line[len(name) :].split()[0]) >= 0.0
    # and where the tasks' time went: a breakdown of the workers' time in the two phases
    parts = payload["meta"]["parts_s"]
    assert {"simulate the closed loop", "detector diff-residual",
            "score and record (harness)"} <= set(parts)  # fmt: skip
    assert all(v > 0 for v in parts.values())
    jobs = payload["meta"]["jobs"]
    assert sum(parts.values()) <= jobs * (phases["calibrate and fit"]
                                          + phases["simulate and score"])  # fmt: skip
    for name in [*parts, "draw figures (CPU)"]:
        line = next(ln for ln in cap.err.splitlines() if ln.startswith(name + " "))
        assert float(line[len(name) :].split()[0]) >= 0.0
    names = {r["detector"] for r in payload["leaderboard"]}
    assert names == {"diff-residual", "oracle", "no-alarm"}
    assert "fdi-bench run" in cap.err  # the summary line: on stderr, never in the JSON
    assert not any(ln.startswith("fdi-bench run") for ln in cap.out.splitlines())
    assert payload["meta"]["command"].startswith("fdi-bench run ")
    md = (out / "leaderboard.md").read_text()
    for name in (
        "runs.csv",
        "runs.json",
        "events.csv",
        "events.json",
        "leaderboard.csv",
        "leaderboard.json",
        "residuals_back.png",
        "closed_loop_back.png",
        "roc.png",
        "curves.json",
        "tradeoff.csv",
        "tradeoff.png",
    ):
        assert (out / name).exists(), name
    (out / "leaderboard.md").unlink()
    assert main(["report", str(out), "--format", "markdown"]) == 0
    assert (out / "leaderboard.md").read_text() == md


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["run", "nosuch"], "unknown suite"),
        (["run", "paper", "--sort", "speed"], "--sort"),
        (["run", "paper", "--scenarios", "papr"], "did you mean 'paper'"),
        (["run", "paper", "--detectors", "nope"], "unknown detector"),
        (["report", "/nonexistent/folder"], "no such results folder"),
    ],
)
def test_cli_run_errors_exit_2_with_one_line(argv, fragment, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path / "x")] if argv[0] == "run" else argv) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err


def test_cases_with_the_same_content_keep_their_own_group(tmp_path):
    (tmp_path / "back.toml").write_text(
        SCEN.format(extra='[[faults]]\nmotor = "back"\ngamma = 0.7\nstart = 15.0')
    )
    (tmp_path / "s.toml").write_text(
        'seeds = 2\ncalibration_seeds = 1\nsettling = 10.0\ndetectors = ["diff-residual"]\n'
        '[[cases]]\nscenario = "back.toml"\ngroup = "plain"\n'
        '[[sweeps]]\nname = "size"\nscenario = "back.toml"\n'
        'set = { "faults[0].gamma" = [0.7, 0.8] }\n'
    )
    res = harness.run_suite(load_suite(tmp_path / "s.toml"), progress=False)
    by_group = {}
    for r in res.runs:
        if r["level"] == "own":
            by_group.setdefault(r["group"], []).append(r)
    assert len(by_group["plain"]) == 2 * 3 and len(by_group["sweep: size"]) == 2 * 2 * 3
    assert all("sweep:faults[0].gamma" not in r for r in by_group["plain"])
    assert {r["sweep:faults[0].gamma"] for r in by_group["sweep: size"]} == {0.7, 0.8}
    assert len(res.closed_loop) == 3 * 2
    board = leaderboard(res)
    assert board.groupby("group")["runs"].max().to_dict() == {"plain": 2, "sweep: size": 4}


def test_a_case_of_the_same_content_shares_the_runs_and_has_the_records_of_its_own(
    tmp_path, monkeypatch
):
    (tmp_path / "back.toml").write_text(
        SCEN.format(extra='[[faults]]\nmotor = "back"\ngamma = 0.7\nstart = 15.0')
    )
    head = 'seeds = 2\ncalibration_seeds = 1\nsettling = 10.0\ndetectors = ["diff-residual"]\n'
    sweep = (
        '[[sweeps]]\nname = "size"\nscenario = "back.toml"\n'
        'set = { "faults[0].gamma" = [0.7, 0.8] }\n'
    )
    (tmp_path / "both.toml").write_text(
        head + '[[cases]]\nscenario = "back.toml"\ngroup = "plain"\n' + sweep
    )
    (tmp_path / "sweep.toml").write_text(head + sweep)
    calls = []
    real = tasks.simulate

    def counting(sc, seed, salt=None):
        calls.append((sc.id, sc.faults[0].gamma if sc.faults else None, seed))
        return real(sc, seed, salt)

    monkeypatch.setattr(tasks, "simulate", counting)
    store = tmp_path / "store"
    both = harness.run_suite(load_suite(tmp_path / "both.toml"), progress=False, cache_dir=store)
    runs = [c[1:] for c in calls if "~" not in c[0]]
    # The sweep's gamma = 0.7 is the plain case: 2 contents x 2 seeds, not 3 x 2.
    assert len(runs) == 4 and len(set(runs)) == 4
    rows = 2 * 3 * 2  # 2 seeds x (diff-residual and the two references) x 2 levels
    assert both.meta["records_shared"] == rows
    alone = harness.run_suite(load_suite(tmp_path / "sweep.toml"), progress=False)
    assert alone.meta["records_shared"] == 0  # the sweep alone computes as many records
    assert alone.meta["records_computed"] == both.meta["records_computed"]
    again = harness.run_suite(load_suite(tmp_path / "both.toml"), progress=False, cache_dir=store)
    assert again.meta["records_computed"] == 0  # from the store: each record read once
    assert again.meta["records_cached"] == both.meta["records_computed"]
    assert again.meta["records_shared"] == rows and again.runs == both.runs

    def point(res, g):  # the sweep's rows at g, without what says which case they are
        drop = {*tasks.TIMING_FIELDS, "suite"}
        return [{k: v for k, v in r.items() if k not in drop} for r in res.runs
                if r.get("sweep:faults[0].gamma") == g]  # fmt: skip

    # The shared rows are those the same case computes on its own, stamped as its own.
    assert point(both, 0.7) == point(alone, 0.7) and len(point(both, 0.7)) == rows
    assert point(both, 0.8) == point(alone, 0.8)
    label = "back[faults[0].gamma=0.7]"
    assert {r["case"] for r in point(both, 0.7)} == {label}
    for kind in ("time", "states", "inputs", "events"):  # its own signals, for its figures
        key = SeriesKey(kind, label)
        assert np.array_equal(both.series[key], alone.series[key])
    assert np.array_equal(
        both.series[SeriesKey("scores", label, "diff-residual")],
        alone.series[SeriesKey("scores", label, "diff-residual")],
    )


def test_the_no_alarm_reference_is_text_to_a_plain_pandas_read_csv(results, tmp_path):
    import pandas as pd

    save_results(results, tmp_path)
    for name in ("runs", "thresholds"):
        names = pd.read_csv(tmp_path / f"{name}.csv")["detector"]  # pandas' defaults
        assert not names.isna().any() and "no-alarm" in set(names), name


def test_the_no_alarm_reference_survives_the_csv_files(results, tmp_path):
    save_results(results, tmp_path)
    (tmp_path / "runs.json").unlink()
    (tmp_path / "events.json").unlink()
    again = load_results(tmp_path)
    assert "no-alarm" in {r["detector"] for r in again.runs}
    assert "no-alarm" in {r["detector"] for r in again.thresholds}


def test_builtin_modules_are_listed_once_per_process_until_their_file_changes(monkeypatch):
    from fdi_bench.bench import contestants

    calls = []
    real = contestants.list_module
    monkeypatch.setattr(contestants, "_LISTED", {})

    def counted(module, limit, box=None):
        calls.append(module)
        return real(module, limit, box=box)

    monkeypatch.setattr(contestants, "list_module", counted)
    first = contestants.detector_registry(None)
    n_builtin = len(contestants.builtin_modules())
    assert len(calls) == n_builtin + 1  # each built-in module, then the entry points
    assert contestants.detector_registry(None) == first
    assert calls[n_builtin + 1 :] == [None]  # again: only the entry points
    monkeypatch.setattr(contestants, "_file_key", lambda m: (m, "edited"))
    contestants.detector_registry(None)
    assert len(calls) == 2 * n_builtin + 3  # an edited file is listed again


def test_the_harness_errors_cross_a_process_boundary_whole():
    """Raised in a worker, they are pickled back: a broken pickle would end the pool."""
    import pickle

    from fdi_bench.sandbox.entrants import DetectorFailure
    from fdi_bench.tomlfile import ScenarioError

    errors = (ScenarioError("a.toml", "duration", "too long"), DetectorFailure("timeout", "2 s"))
    for exc in errors:
        back = pickle.loads(pickle.dumps(exc))
        assert type(back) is type(exc) and str(back) == str(exc)
        assert vars(back) == vars(exc)


@pytest.mark.slow
def test_figures_drawn_in_two_processes_are_the_ones_drawn_in_one(results, tmp_path):
    from fdi_bench.report.figures import make_figures

    one = make_figures(results, tmp_path / "one", jobs=1, cache=False)
    two = make_figures(results, tmp_path / "two", jobs=2, cache=False)  # drawn, not copied
    assert len(one) >= 3 and [p.name for p in one] == [p.name for p in two]
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(one, two, strict=True))


def test_the_default_limit_is_the_longest_record_in_flight_time_and_at_least_a_minute(
    suite_file, tmp_path
):
    # 30 s records (and 60 s streamed pieces): the floor of 60 s.
    assert harness.default_timeout(load_suite(suite_file)) == harness.MIN_TIMEOUT == 60.0
    (tmp_path / "long.toml").write_text(SCEN.format(extra=""))
    text = (tmp_path / "long.toml").read_text().replace("duration = 30.0", "duration = 150.0")
    (tmp_path / "long.toml").write_text(text)
    (tmp_path / "s.toml").write_text('seeds = 1\n[[cases]]\nscenario = "long.toml"\n')
    assert harness.default_timeout(load_suite(tmp_path / "s.toml")) == 150.0
    # The paper's 100 s runs; its healthy flight is streamed in pieces shorter than that.
    assert harness.default_timeout(load_suite("paper")) == 100.0


def test_a_run_records_its_time_limit_and_the_page_states_it(results):
    assert results.meta["timeout_s"] == 60.0
    from fdi_bench.report.html import _facts

    assert ("time limit", "60 s per record or streamed piece") in _facts(results.meta, Path("out"))


@pytest.mark.parametrize("text, want", [("none", None), ("real-time", "real-time"), ("2.5", 2.5)])
def test_timeout_takes_seconds_none_or_real_time(text, want):
    from fdi_bench.cli_args import timeout

    assert timeout(text) == want


def test_a_bad_timeout_is_one_line_naming_it(capsys, tmp_path):
    with pytest.raises(SystemExit) as ended:
        main(["run", "paper", "--timeout", "soon", "--out", str(tmp_path / "x")])
    assert ended.value.code == 2
    err = capsys.readouterr().err
    assert (
        "--timeout: must be seconds > 0, 'none' or 'real-time', got 'soon'" in err
        and "Traceback" not in err
    )


def test_without_a_terminal_progress_is_a_line_every_few_seconds_on_stderr(
    suite_file, monkeypatch, capsys
):
    from fdi_bench.bench import progress

    monkeypatch.setattr(progress, "PROGRESS_EVERY", 0.0)  # a line at every unit
    harness.run_suite(load_suite(suite_file), progress=None, checks=False, jobs=1)
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "units done" in ln]
    assert lines and "\r" not in "".join(lines)
    done, total = lines[-1].split(": ", 1)[1].split(" units", 1)[0].split("/")
    assert done == total and "s elapsed, about" in lines[-1]
    harness.run_suite(load_suite(suite_file), progress=False, checks=False, jobs=1)
    assert "units done" not in capsys.readouterr().err
