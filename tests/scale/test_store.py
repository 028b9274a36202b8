"""The record store never serves a corrupt entry, and never disturbs another live run.

Each corruption below is applied to one entry of a finished run's folder; the rerun must
report it in one line, recompute it, and end with results identical to a clean run.
"""

import io
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import load_suite
from fdi_bench.bench.tasks import TIMING_FIELDS
from fdi_bench.scale.store import RecordStore, _arrays_sum

SCEN = """
duration = 20.0
sample_period = 1e-3
[[faults]]
motor = "front"
gamma = 0.7
start = 12.0
"""

SUITE = """
seeds = 2
calibration_seeds = 1
settling = 8.0
transition = 1.0
detectors = ["diff-residual"]

[[cases]]
scenario = "front.toml"
"""


def _strip(rows):
    return json.dumps(
        [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows], sort_keys=True
    )


def _same(a, b):
    assert _strip(a.runs) == _strip(b.runs)
    assert _strip(a.events) == _strip(b.events)
    assert _strip(a.closed_loop) == _strip(b.closed_loop)
    assert _strip(a.thresholds) == _strip(b.thresholds)
    assert sorted(map(str, a.series)) == sorted(map(str, b.series))
    for k, v in a.series.items():
        assert np.array_equal(v, b.series[k]), k


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    d = tmp_path_factory.mktemp("store")
    (d / "front.toml").write_text(SCEN)
    (d / "suite.toml").write_text(SUITE)
    out = d / "pristine"
    clean = run_suite(load_suite(d / "suite.toml"), out=str(out), progress=False)
    return d / "suite.toml", out, clean


def _entry(folder: Path, kind: str, n: int = 0) -> Path:
    files = sorted(p for p in (folder / "cache" / kind).iterdir() if not p.name.startswith("."))
    if kind == "series":  # the case's own series: a detector's is rewritten with its record
        evals = {p.stem for p in (folder / "cache" / "eval").iterdir()}
        files = [p for p in files if p.stem not in evals]
    return files[n]


def _json_record(path: Path) -> tuple[dict, dict]:
    head, _, body = path.read_bytes().partition(b"\n")
    return json.loads(head), json.loads(body)


def _rewrite_json(path: Path, body: dict, *, fix_checksum: bool) -> None:
    import hashlib

    head, _ = _json_record(path)
    text = json.dumps(body).encode()
    if fix_checksum:
        head["sha256"] = hashlib.sha256(text).hexdigest()
    path.write_bytes(json.dumps(head).encode() + b"\n" + text + b"\n")


def _rewrite_npz(path: Path, arrays: dict, *, fix_checksum: bool) -> None:
    with np.load(path) as z:
        stored = z["__sha256__"]
    buf = io.BytesIO()
    total = _arrays_sum(arrays) if fix_checksum else str(stored)
    np.savez(buf, **arrays, __sha256__=np.array(total))
    path.write_bytes(buf.getvalue())


def _load_npz(path: Path) -> dict:
    with np.load(path) as z:
        return {k: z[k] for k in z.files if k != "__sha256__"}


def _tamper_detected(p):
    _, body = _json_record(p)
    body["run"]["detected"] = body["run"]["detected"] + 1
    _rewrite_json(p, body, fix_checksum=False)


def _wrong_shape_eval(p):
    _, body = _json_record(p)
    body["events"] = body["events"][:-1] or [{}] * 3  # the run's count no longer matches
    _rewrite_json(p, body, fix_checksum=True)


def _wrong_type_eval(p):
    _, body = _json_record(p)
    body["run"]["status"] = 7
    _rewrite_json(p, body, fix_checksum=True)


def _short_curve(p):
    _, body = _json_record(p)
    body["curve"] = {"healthy_hours": 0.01, "false_alarms": [1, 2]}  # 2 of 81 levels
    _rewrite_json(p, body, fix_checksum=True)


def _symlink_outside(p):
    outside = p.parent.parent.parent.parent / "elsewhere.json"
    shutil.copy(p, outside)
    p.unlink()
    p.symlink_to(outside)


def _fifo(p):
    p.unlink()
    os.mkfifo(p)


def _dev_zero(p):
    p.unlink()
    p.symlink_to("/dev/zero")


def _scaled_thresholds(p):
    arrays = _load_npz(p)
    arrays = {k: (v + 1e9 if v.dtype.kind == "f" else v) for k, v in arrays.items()}
    _rewrite_npz(p, arrays, fix_checksum=False)


def _missing_motor(p):
    arrays = _load_npz(p)
    arrays.pop("front")
    _rewrite_npz(p, arrays, fix_checksum=True)


def _object_array(p):
    buf = io.BytesIO()
    np.save(buf, np.array([{"x": 1}], dtype=object), allow_pickle=True)
    p.write_bytes(buf.getvalue())


CORRUPTIONS = {
    "eval-truncated": ("eval", lambda p: p.write_bytes(p.read_bytes()[:40])),
    "eval-empty": ("eval", lambda p: p.write_bytes(b"")),
    "eval-old-format": ("eval", lambda p: p.write_text('{"run":{},"events":[]}')),
    "eval-tampered-value": ("eval", _tamper_detected),
    "eval-wrong-shape": ("eval", _wrong_shape_eval),
    "eval-wrong-type": ("eval", _wrong_type_eval),
    "eval-short-curve": ("eval", _short_curve),
    "eval-symlink-outside": ("eval", _symlink_outside),
    "eval-fifo": ("eval", _fifo),
    "eval-dev-zero": ("eval", _dev_zero),
    "eval-directory": ("eval", lambda p: (p.unlink(), p.mkdir())),
    "cl-empty-object": ("cl", lambda p: p.write_text("{}")),
    "cl-wrong-type": (
        "cl",
        lambda p: _rewrite_json(p, {**_json_record(p)[1], "seed": "0"}, fix_checksum=True),
    ),
    "cal-garbage": ("cal", lambda p: p.write_bytes(b"PK\x03\x04 not a zip")),
    "cal-truncated": ("cal", lambda p: p.write_bytes(p.read_bytes()[:100])),
    "cal-tampered-thresholds": ("cal", _scaled_thresholds),
    "cal-missing-motor": ("cal", _missing_motor),
    "cal-pickled-object": ("cal", _object_array),
    "series-garbage": ("series", lambda p: p.write_bytes(os.urandom(500))),
}


# Each group corrupts distinct entries of one folder at once (one rerun per group).
GROUPS = {
    "contents": [
        "eval-truncated",
        "eval-empty",
        "eval-old-format",
        "eval-tampered-value",
        "eval-wrong-shape",
        "eval-wrong-type",
        "cl-empty-object",
        "cal-garbage",
        "cal-pickled-object",
        "series-garbage",
    ],
    "files": [
        "eval-symlink-outside",
        "eval-fifo",
        "eval-dev-zero",
        "eval-directory",
        "cl-wrong-type",
        "eval-short-curve",
        "cal-truncated",
        "cal-tampered-thresholds",
        "cal-missing-motor",
    ],
}


def test_every_corruption_is_in_a_group():
    assert sorted(n for g in GROUPS.values() for n in g) == sorted(CORRUPTIONS)


@pytest.mark.parametrize("group", list(GROUPS))
def test_corrupt_entries_are_reported_recomputed_and_the_results_unchanged(
    group, pristine, tmp_path, capsys
):
    suite_path, out, clean = pristine
    folder = tmp_path / "run"
    shutil.copytree(out, folder, symlinks=True)
    used: dict[str, int] = {}
    targets = []
    for name in GROUPS[group]:
        kind, corrupt = CORRUPTIONS[name]
        target = _entry(folder, kind, used.get(kind, 0))
        used[kind] = used.get(kind, 0) + 1
        corrupt(target)
        targets.append((name, kind, target))
    capsys.readouterr()
    again = run_suite(load_suite(suite_path), out=str(folder), progress=False)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "is corrupt" in ln]
    assert len(lines) == len(targets), err
    for name, kind, target in targets:
        mine = [ln for ln in lines if f"record cache/{kind}/{target.name} is corrupt (" in ln]
        assert len(mine) == 1 and mine[0].endswith(": recomputing"), (name, err)
    assert again.meta["records_corrupt"] == len(targets)
    _same(again, clean)
    # Each entry is a sound record again, and a third run computes nothing.
    store = RecordStore(folder / "cache")
    for name, kind, target in targets:
        assert target.is_file() and not target.is_symlink(), name
        assert store.load(kind, target.stem) is not None, name
    third = run_suite(load_suite(suite_path), out=str(folder), progress=False)
    assert third.meta["records_computed"] == 0 and third.meta["records_corrupt"] == 0


def test_a_symlinked_cache_folder_is_replaced_not_written_through(pristine, tmp_path, capsys):
    suite_path, _, clean = pristine
    outside = tmp_path / "outside"
    outside.mkdir()
    (tmp_path / "run" / "cache").mkdir(parents=True)
    (tmp_path / "run" / "cache" / "eval").symlink_to(outside)
    again = run_suite(load_suite(suite_path), out=str(tmp_path / "run"), progress=False)
    assert "cache/eval is corrupt (is a symbolic link)" in capsys.readouterr().err
    assert list(outside.iterdir()) == []
    _same(again, clean)


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_temporaries_of_a_live_writer_are_kept_and_those_of_a_dead_one_removed(tmp_path):
    store = RecordStore(tmp_path)
    live = store.root / "eval" / f".a.json.{os.getpid()}.x1.tmp"
    dead = store.root / "eval" / f".b.json.{_dead_pid()}.x2.tmp"
    old = store.root / "cal" / f".c.npz.{os.getpid()}.x3.tmp"
    for p in (live, dead, old):
        p.write_text("partial")
    week = time.time() - 7 * 86400
    os.utime(old, (week, week))
    RecordStore(tmp_path)
    assert live.exists()
    assert not dead.exists() and not old.exists()


@pytest.mark.slow
def test_two_runs_started_on_one_store_both_finish_with_the_clean_results(pristine, tmp_path):
    # Two results folders (one run at a time writes a folder: tests/test_interrupts.py),
    # one record store written by both at once.
    suite_path, _, clean = pristine
    folder = tmp_path / "shared"
    cmd = [
        sys.executable,
        "-m",
        "fdi_bench.cli",
        "run",
        str(suite_path),
        "--cache-dir",
        str(folder / "cache"),
        "--jobs",
        "1",
        "--no-figures",
        "--no-progress",
        "--format",
        "json",
    ]
    first = subprocess.Popen([*cmd, "--out", str(tmp_path / "one")], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.time() + 120
    while time.time() < deadline and first.poll() is None:
        if any((folder / "cache" / "cal").glob("*.npz")):
            break
        time.sleep(0.02)
    second = subprocess.run([*cmd, "--out", str(tmp_path / "two")], capture_output=True,
                            text=True, timeout=300)  # fmt: skip
    out1, err1 = first.communicate(timeout=300)
    assert first.returncode == 0, err1[-2000:]
    assert second.returncode == 0, second.stderr[-2000:]
    assert "corrupt" not in err1 + second.stderr
    board1, board2 = json.loads(out1)["leaderboard"], json.loads(second.stdout)["leaderboard"]
    drop = {"us_per_sample", "us_per_sample_ci_low", "us_per_sample_ci_high",
            "evaluator_us_per_sample"}  # fmt: skip
    assert [{k: v for k, v in r.items() if k not in drop} for r in board1] == [
        {k: v for k, v in r.items() if k not in drop} for r in board2
    ]
    final = run_suite(load_suite(suite_path), out=str(folder), progress=False)
    assert final.meta["records_computed"] == 0
    _same(final, clean)
