import pandas as pd
import pytest

from fdi_bench.cli import main
from fdi_bench.detect.checks import CHECKS

SHORT = """
description = "short"
duration = 3.0
[[faults]]
motor = "back"
gamma = 0.7
start = 1.0
"""


def test_simulate_prints_a_summary_and_writes_csv_and_plot(tmp_path, capsys):
    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    out, png = tmp_path / "t.csv", tmp_path / "t.png"
    assert main(["simulate", str(sc), "--out", str(out), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "real-time factor" in text and "settled angles" in text and "back" in text
    df = pd.read_csv(out)
    assert len(df) == 30_000 and {"V_f_applied", "gamma_b"} <= set(df.columns)
    assert png.stat().st_size > 10_000
    assert not list(tmp_path.glob(".*.tmp"))


def test_bad_scenario_exits_2_with_one_line_and_no_traceback(tmp_path, capsys):
    sc = tmp_path / "bad.toml"
    sc.write_text("duration = 'long'\n")
    assert main(["simulate", str(sc)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "duration" in err and "Traceback" not in err


def test_unwritable_out_is_refused_before_simulating(tmp_path, capsys):
    (tmp_path / "ro").mkdir()
    assert main(["simulate", "fault-free", "--out", str(tmp_path / "ro")]) == 2
    assert "--out" in capsys.readouterr().err


def test_list_shows_the_scenarios(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "paper" in out and "kf-model-0.4" in out
    assert "suites:" in out and "21 cases x 3 seeds" in out
    assert "diff-residual" in out and "sm-uio" in out


def test_detect_runs_on_a_rig_log_and_writes_residuals(tmp_path, capsys):
    import fdi_bench

    sc = fdi_bench.load_scenario("back-persistent").with_changes(
        {"duration": 40.0, "sample_period": 1e-3}
    )
    log = tmp_path / "rig.csv"
    fdi_bench.simulate(sc).measured_frame().to_csv(log, index=False)
    out, png = tmp_path / "r.csv", tmp_path / "r.png"
    code = main(["detect", "diff-residual", str(log), "--out", str(out), "--plot", str(png)])
    assert code == 0
    assert "r_back" in capsys.readouterr().out
    r = pd.read_csv(out)
    assert list(r.columns[:3]) == ["t", "r_front", "r_back"]
    late = r.t >= 35
    assert r.r_back[late].mean() > 4.0 and abs(r.r_front[late].mean()) < 1.0
    assert png.stat().st_size > 10_000


def test_detect_with_a_bad_log_or_detector_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,eps_meas\n0,0\n")
    assert main(["detect", "diff-residual", str(bad)]) == 2
    assert "missing column" in capsys.readouterr().err
    assert main(["detect", "nope", str(bad)]) == 2
    assert "unknown detector" in capsys.readouterr().err
    assert main(["detect", "diff-residual", str(tmp_path / "none.csv")]) == 2
    capsys.readouterr()
    assert main(["detect", "diff-residual", str(bad), "--plant", "quadrotor"]) == 2
    err = capsys.readouterr().err
    assert "--plant: unknown plant kind 'quadrotor'; allowed: helicopter" in err


def test_check_reports_each_check(capsys):
    assert main(["check", "diff-residual"]) == 0
    out = capsys.readouterr().out
    assert "PASS  check_causal" in out and f"{len(CHECKS)} passed, 0 failed" in out


def test_detector_lists_split_only_at_top_level_commas():
    from fdi_bench.cli_args import csv_list

    got = csv_list("diff-residual, sto[f_plus=[1,5],mu=0.2],x[name='a,b'] ,kalman")
    assert got == ["diff-residual", "sto[f_plus=[1,5],mu=0.2]", "x[name='a,b']", "kalman"]


def test_check_and_list_cover_evaluators(capsys):
    assert main(["check", "cusum[k=0.25]"]) == 0
    assert "cusum[k=0.25]: 10 passed, 0 failed" in capsys.readouterr().out
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "evaluators:" in out and "glr" in out.split("evaluators:")[1]


def test_run_with_an_unknown_evaluator_is_refused_in_one_line(capsys):
    assert main(["run", "--evaluators", "cusm", "--scenarios", "paper"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--evaluators" in err and "did you mean 'cusum'" in err


def test_a_misspelt_sort_key_is_refused_with_the_closest_metric(capsys):
    assert main(["run", "--sort", "median_delay", "--scenarios", "paper"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "did you mean 'median_delay_s'?" in err[0]


@pytest.mark.slow
def test_python_m_fdi_bench_is_the_command():
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "fdi_bench", "list"], capture_output=True, text=True, check=True
    )
    assert "suites:" in out.stdout and "evaluators:" in out.stdout


def test_simulate_out_takes_compressed_csv_npz_and_every_nth_sample(tmp_path, capsys):
    import numpy as np

    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    gz, npz = tmp_path / "t.csv.gz", tmp_path / "t.npz"
    assert main(["simulate", str(sc), "--out", str(gz), "--every", "7"]) == 0
    assert "rows x" in capsys.readouterr().out
    df = pd.read_csv(gz)
    assert len(df) == -(-30_000 // 7) and df["t"].iloc[1] == pytest.approx(7e-4)
    assert main(["simulate", str(sc), "--out", str(npz)]) == 0
    with np.load(npz) as z:
        assert len(z["t"]) == 30_000 and {"V_f_applied", "gamma_b"} <= set(z.files)


def test_simulate_out_refuses_an_unknown_format_and_parquet_without_its_library(
    tmp_path, capsys, monkeypatch
):
    import importlib.util

    assert main(["simulate", "fault-free", "--out", str(tmp_path / "t.txt")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ".csv.gz" in err and ".npz" in err
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec",
        lambda name, *a: None if name in ("pyarrow", "fastparquet") else real(name, *a),
    )  # fmt: skip
    assert main(["simulate", "fault-free", "--out", str(tmp_path / "t.parquet")]) == 2
    assert "needs pyarrow" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # refused before simulating or writing


def test_limit_flags_count_in_bytes_processes_and_seconds_and_none_lifts_one():
    from fdi_bench.cli import build_parser

    args = build_parser().parse_args(["run", "paper", "--memory-limit", "0.5",
                                      "--process-limit", "64", "--file-size-limit", "none",
                                      "--cpu-limit", "90"])  # fmt: skip
    assert (args.memory_limit, args.process_limit) == (2**29, 64)
    assert (args.file_size_limit, args.cpu_limit) == (None, 90)
    default = build_parser().parse_args(["run", "paper"])
    assert default.memory_limit == 4 * 2**30 and default.sandbox == "best"


SALT = "0123456789abcdef" * 2  # 128 bits


@pytest.mark.parametrize("argv", [["run", "--held-out", "4242"], ["run", "--held-out=4242"],
                                  ["run", "paper", "--held-out", "0x1f2e"]])  # fmt: skip
def test_a_salt_on_the_command_line_is_refused_with_a_pointer_to_a_file(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own refusal, in one line too
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "readable by every process" in err and "--held-out-salt-file" in err


def test_a_short_a_doubled_or_a_stray_salt_is_refused_in_one_line(tmp_path, capsys,
                                                                 monkeypatch):  # fmt: skip
    short = tmp_path / "short"
    short.write_text("f" * 31 + "\n")
    full = tmp_path / "full"
    full.write_text(SALT)
    cases = [
        ({}, ["--held-out-salt-file", str(short)], "at least 128 bits"),
        ({}, ["--held-out-salt-file", str(tmp_path / "none")], "not a regular file"),
        ({"FDI_BENCH_HELD_OUT_SALT": SALT}, ["--held-out-salt-file", str(full)], "give one"),
        ({"FDI_BENCH_HELD_OUT_SALT": SALT}, [], "but not --held-out"),
        ({"FDI_BENCH_HELD_OUT_SALT": "beef"}, ["--held-out"], "FDI_BENCH_HELD_OUT_SALT: the"),
    ]
    for env, flags, why in cases:
        monkeypatch.delenv("FDI_BENCH_HELD_OUT_SALT", raising=False)
        for k, v in env.items():
            monkeypatch.setenv(k, v)
        assert main(["run", "paper", *flags, "--out", str(tmp_path / "o")]) == 2, flags
        err = capsys.readouterr().err
        assert why in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()  # refused before any work


def _drawn(folder):
    import json

    return [json.loads(d) for d in pd.read_csv(folder / "closed_loop.csv")["drawn"]]


@pytest.mark.slow
def test_paper_held_out_draws_from_the_salt_and_its_salt_file_reproduces_the_run(
    tmp_path, capsys, monkeypatch
):
    import json
    import os

    from fdi_bench.bench.suite import load_suite

    small = ["--scenarios", "held-out-front-persistent", "--seeds", "1", "--detectors",
             "diff-residual", "--evaluators", "threshold", "--no-figures"]  # fmt: skip
    monkeypatch.setenv("FDI_BENCH_HELD_OUT_SALT", SALT)
    one, two = tmp_path / "one", tmp_path / "two"
    assert main(["run", "paper-held-out", "--held-out", "--out", str(one), *small]) == 0
    err = capsys.readouterr().err
    assert err.index("held out, from the given salt") < err.index("wrote")
    assert "FDI_BENCH_HELD_OUT_SALT" not in os.environ  # taken out before any child
    salt_file = one / "held-out-salt"
    assert salt_file.read_text().strip() == SALT
    assert salt_file.stat().st_mode & 0o777 == 0o600
    assert json.loads((one / "meta.json").read_text())["held_out_salt"] == SALT

    case = load_suite("paper-held-out").select(scenarios=["held-out-front-persistent"])
    sc = case.cases[0].scenario
    drawn = _drawn(one)
    assert drawn[0] != sc.drawn(0).drawn_values(sc.ranges)  # not the public draw
    assert drawn[0] == sc.drawn(0, int(SALT, 16)).drawn_values(sc.ranges)

    argv = ["run", "paper-held-out", "--held-out-salt-file", str(salt_file), "--no-cache"]
    assert main([*argv, "--out", str(two), *small]) == 0
    assert _drawn(two) == drawn
    events = [json.loads((d / "events.json").read_text()) for d in (one, two)]
    assert events[0] == events[1] and events[0]


@pytest.fixture(scope="module")
def rig_logs(tmp_path_factory):
    """A rig log with a back-motor fault from 30 s and two fault-free ones, 40 s at 1 kHz."""
    import fdi_bench

    d = tmp_path_factory.mktemp("rig-logs")
    short = {"duration": 40.0, "sample_period": 1e-3}
    logs = (("rig", "back-persistent", 0), ("healthy", "fault-free", 1), ("more", "fault-free", 2))
    for name, scenario, seed in logs:
        sc = fdi_bench.load_scenario(scenario).with_changes(short)
        fdi_bench.simulate(sc, seed=seed).measured_frame().to_csv(d / f"{name}.csv", index=False)
    return d / "rig.csv", d / "healthy.csv", d / "more.csv"


def test_detect_with_an_evaluator_prints_the_alarm_episodes_and_writes_them_beside_out(
    rig_logs, tmp_path, capsys
):
    rig, healthy, more = rig_logs
    out = tmp_path / "r.csv"
    args = ["detect", "diff-residual", str(rig), "--evaluator", "far[hold=0.5]", "--out", str(out)]
    assert main([*args, "--calibrate-on", str(healthy), "--calibrate-on", str(more)]) == 0
    text = capsys.readouterr().out
    assert "far[hold=0.5]: calibrated on 2 fault-free logs (40 s after --settling 20 s)" in text
    assert "alarm episodes from t = 20 s on: 1" in text
    line = next(ln for ln in text.splitlines() if ln.rstrip().endswith("back"))
    assert "(still on)" in line and 30 < float(line.split()[0]) < 31
    assert f"wrote {tmp_path / 'r-alarms.csv'}" in text
    episodes = pd.read_csv(tmp_path / "r-alarms.csv")
    assert list(episodes.columns) == ["onset", "end", "motor"]
    assert episodes.motor.tolist() == ["back"] and episodes.end.isna().all()
    assert list(pd.read_csv(out).columns[:3]) == ["t", "r_front", "r_back"]  # as before


def test_detect_calibrated_without_an_evaluator_uses_the_threshold_rule(rig_logs, capsys):
    rig, healthy, _ = rig_logs
    assert main(["detect", "diff-residual", str(rig), "--calibrate-on", str(healthy)]) == 0
    text = capsys.readouterr().out
    assert "threshold: calibrated on 1 fault-free log" in text and "(max)" in text
    rows = [ln.split() for ln in text.split("alarm episodes")[1].splitlines()]
    motors = {r[-1] for r in rows if len(r) >= 3 and r[-1] in ("front", "back")}
    assert motors == {"back"}  # the back fault, on the back motor only


def test_detect_refuses_an_evaluator_it_cannot_calibrate_in_one_line(rig_logs, tmp_path, capsys):
    import fdi_bench

    rig, healthy, _ = rig_logs
    assert main(["detect", "diff-residual", str(rig), "--evaluator", "cusum"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--calibrate-on" in err
    other = tmp_path / "other-rate.csv"  # the same flight at 500 Hz
    sc = fdi_bench.load_scenario("fault-free").with_changes(
        {"duration": 25.0, "sample_period": 2e-3}
    )
    fdi_bench.simulate(sc).measured_frame().to_csv(other, index=False)
    assert main(["detect", "diff-residual", str(rig), "--calibrate-on", str(other)]) == 2
    assert "sample period" in capsys.readouterr().err
    args = ["detect", "diff-residual", str(rig), "--calibrate-on", str(healthy)]
    assert main([*args, "--settling", "40"]) == 2
    assert "--settling 40" in capsys.readouterr().err
    assert main([*args, "--evaluator", "cusm"]) == 2
    assert "did you mean 'cusum'" in capsys.readouterr().err


def test_run_and_detect_help_name_every_route_to_an_evaluator(capsys):
    for command in ("run", "detect"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "built-in" in text and "--evaluator-path DIR" in text, command
        assert "package.module:Class" in text and "entry point" in text, command
        assert "$FDI_BENCH_EVALUATOR_PATH" in text, command


def test_run_takes_a_drop_in_evaluator_by_name_only_with_its_folder(tmp_path, monkeypatch, capsys):
    from fdi_bench.bench.suite import check_evaluators

    assert main(["run", "--evaluators", "ewma", "--scenarios", "paper"]) == 2
    err = capsys.readouterr().err
    assert "unknown evaluator 'ewma'" in err and "--evaluator-path DIR" in err
    (tmp_path / "ewma.py").write_text("")
    monkeypatch.setenv("FDI_BENCH_EVALUATOR_PATH", str(tmp_path))
    # Found by name when the run loads its drop-ins (each in a contestant process).
    assert check_evaluators(["threshold", "ewma[tau=0.1]"]) == ("threshold", "ewma[tau=0.1]")


def test_version_prints_the_package_version(capsys):
    import fdi_bench

    with pytest.raises(SystemExit) as ended:
        main(["--version"])
    assert ended.value.code == 0
    assert capsys.readouterr().out.strip() == f"fdi-bench {fdi_bench.__version__}"


def test_plus_names_add_to_the_suites_detectors_and_without_leaves_some_out():
    from fdi_bench.bench.suite import load_suite
    from fdi_bench.cli_args import UsageError
    from fdi_bench.cli_run import _detector_list

    listed = list(load_suite("paper").detectors)
    assert _detector_list(["+my-det"], None, listed) == [*listed, "my-det"]
    assert _detector_list(None, ["sto"], ["sto", "kalman"]) == ["kalman"]
    assert _detector_list(["a", "b"], ["b"], listed) == ["a"]
    assert _detector_list(None, None, listed) is None  # the suite's own
    for given, without, fragment in [
        (["+a", "b"], None, "not both"),
        (None, ["stoo"], "did you mean 'sto'"),
        (["a"], ["a"], "no detector would be left"),
    ]:
        with pytest.raises(UsageError, match=fragment):
            _detector_list(given, without, ["sto", "kalman"])
