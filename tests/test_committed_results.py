"""What the committed `results/paper/` must show: the issue's bar for the baselines."""

import json
import re
import zipfile
from pathlib import Path

import pytest

RESULTS = Path(__file__).resolve().parent.parent / "results" / "paper"
PAPER_GROUP = "paper: intermittent front + persistent back"
ENCODERS_GROUP = "experimental gains, encoders"
PAPER_SCHEMES = ("diff-residual", "sm-uio")


def _rows():
    board = json.loads((RESULTS / "leaderboard.json").read_text())["leaderboard"]
    return {(r["group"], r["detector"]): r for r in board if not r["reference"]}


def test_a_baseline_is_as_fast_as_a_newcomers_luenberger_observer_and_detects_on_encoders():
    # A 100-line Luenberger observer with a motor-lag model reached 0.070 s on `paper`.
    rows = _rows()
    good = [
        det
        for (group, det), r in rows.items()
        if group == PAPER_GROUP
        and det.partition(" + ")[0].split("[")[0] not in PAPER_SCHEMES
        and r["median_delay_s"] is not None
        and r["median_delay_s"] <= 0.085
        and r["false_alarms_per_min"] == 0.0
        and r["detection_rate"] == 1.0
        and rows[(ENCODERS_GROUP, det)]["detection_rate"] == 1.0
    ]
    assert good, "no baseline reaches 0.085 s on paper and detects every encoder fault"


def test_every_shipped_baseline_is_in_the_committed_leaderboard():
    dets = {det.split("[")[0] for _, det in _rows()}
    assert {"kalman", "sto", "pi-observer", "diff-residual", "sm-uio"} <= dets


def test_every_detector_is_crossed_with_cusum_in_the_committed_leaderboard():
    labels = {det for _, det in _rows()}
    plain = {d for d in labels if " + " not in d}
    assert {f"{d} + cusum" for d in plain} <= labels


ENCODERS = Path(__file__).resolve().parent.parent / "results" / "encoders-long"


def test_on_encoders_a_pair_detects_every_fault_under_one_false_alarm_per_hour_of_calibration():
    """The issue's bar: on Section 7's encoder case, with levels calibrated on long
    fault-free runs, a detector x evaluator pair detects every fault while its level gives
    fewer than one false alarm per hour on those runs."""
    data = json.loads((ENCODERS / "leaderboard.json").read_text())
    targets = {t["detector"]: t for t in data["targets"]}
    assert min(t["calibration_hours"] for t in targets.values()) >= 1.0
    good = [
        r["detector"]
        for r in data["leaderboard"]
        if r["group"] == ENCODERS_GROUP
        and r["detector"] in targets
        and r["detection_rate"] == 1.0
        and targets[r["detector"]]["calibration_per_hour"] * 2 < 1.0  # either motor
    ]
    assert good, "no pair detects every encoder fault under 1 false alarm per hour"
    assert data["meta"]["calibration_duration"] >= 3600.0


def test_the_default_suites_terminal_output_fits_120_columns_headline_first():
    from fdi_bench.report import format_table, load_results

    text = format_table(load_results(RESULTS), "table", groups=False)
    lines = text.splitlines()
    assert lines[0].startswith("Headline at the false-alarm budget")
    assert max(len(ln) for ln in lines) <= 120, max(lines, key=len)
    # Every ranked row of the full headline is there (fewer columns, not fewer rows).
    board = json.loads((RESULTS / "leaderboard.json").read_text())
    assert all(f" {r['detector']} " in text for r in board["headline"])


# A path of the machine that wrote a file: from the root into a system or user folder.
_ABSOLUTE = re.compile(
    rb"(?<![\w.:/-])/(?:tmp|work|root|home|usr|opt|var|srv|mnt|private|Users|nix|etc)/"
)


@pytest.mark.slow
def test_no_committed_results_file_holds_an_absolute_path_of_a_machine():
    folders = RESULTS.parent
    files = [p for p in folders.rglob("*") if p.is_file()]
    assert len(files) > 50  # the three committed folders, figures and records
    found = []
    for path in files:
        if path.suffix == ".png":
            continue  # pixels; the page and the records name the paths
        data = path.read_bytes()
        if path.suffix == ".npz":
            data = b"".join(
                zipfile.ZipFile(path).read(n) for n in zipfile.ZipFile(path).namelist()
            )
        for m in _ABSOLUTE.finditer(data):
            found.append(f"{path.relative_to(folders)}: {data[m.start() : m.start() + 60]!r}")
    assert not found, "\n".join(found[:20])


def test_the_absolute_path_pattern_finds_what_the_old_folders_held():
    old = b'"source": "/work/main/scenarios/suites/paper.toml", --out /tmp/regen/paper'
    assert len(_ABSOLUTE.findall(old)) == 2
    assert not _ABSOLUTE.findall(b"<fdi-bench>/suites/paper.toml, 4096/4096/8192 pulses, 1/s")
