import pandas as pd

from fdi_bench.cli import main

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
