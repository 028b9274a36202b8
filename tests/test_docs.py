"""The code in docs/: the detector guide's worked example is a working drop-in detector and
its Python example runs a suite; every other Python example of the README and docs/ runs.

A Python block after a ``<!-- example: NAME.py -->`` line is a file its page's tests save
and run (here, and the README's plug-in in ``test_readme.py``); every other ``python``
block runs as it stands, in a fresh namespace."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from fdi_bench.cli import main

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "writing-a-detector.md"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

SCEN = """
duration = 8.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.7
start = 5.0
"""

SUITE = """
seeds = 2
calibration_seeds = 2
settling = 3.0
transition = 0.5
detectors = ["svf-residual"]
[[cases]]
scenario = "back.toml"
"""


def _blocks(text: str) -> list[tuple[str | None, str]]:
    """Every ``python`` block of a page: (the file it is an example of, or None; code)."""
    pattern = r"(?:<!-- example: (\S+) -->\n)?```python\n(.*?)```"
    return [(name or None, code) for name, code in re.findall(pattern, text, flags=re.S)]


def _example(text: str, name: str) -> str:
    (code,) = [c for n, c in _blocks(text) if n == name]
    return code


def _runnable() -> list[tuple[str, int, str]]:
    return [
        (str(page.relative_to(ROOT)), i, code)
        for page in PAGES
        for i, (name, code) in enumerate(_blocks(page.read_text()))
        if name is None
    ]


@pytest.fixture
def dropins(tmp_path) -> Path:
    code = _example(DOC.read_text(), "svf_residual.py")
    folder = tmp_path / "my-detectors"
    folder.mkdir()
    (folder / "svf_residual.py").write_text(code)
    return folder


def test_the_example_is_listed_from_its_folder_and_passes_every_check(dropins, capsys):
    assert main(["list", "--detector-path", str(dropins)]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if "svf-residual" in ln)
    assert "dropin:svf_residual" in line and "FAILED" not in line
    assert main(["check", "svf-residual", "--detector-path", str(dropins)]) == 0
    out = capsys.readouterr().out
    assert "0 failed" in out and "FAIL " not in out


def test_the_example_detects_and_isolates_a_back_fault_in_a_suite(dropins, tmp_path):
    (tmp_path / "back.toml").write_text(SCEN)
    (tmp_path / "suite.toml").write_text(SUITE)
    out = tmp_path / "out"
    args = ["run", str(tmp_path / "suite.toml"), "--detector-path", str(dropins)]
    args += ["--out", str(out), "--jobs", "1", "--no-figures", "--no-progress"]
    assert main([*args, "--format", "csv"]) == 0
    runs = [r for r in json.loads((out / "runs.json").read_text()) if not r["reference"]]
    assert {r["detector"] for r in runs} == {"svf-residual"}
    assert all(r["status"] == "ok" for r in runs)
    events = [e for e in json.loads((out / "events.json").read_text())
              if e["detector"] == "svf-residual"]  # fmt: skip
    # One per seed, at its own thresholds and at the false-alarm budget.
    assert len(events) == 2 * 2 * len({r["calibration"] for r in runs})
    for e in events:
        assert e["detected"] and e["isolated"], e
        assert 0 < e["delay"] < 1.5, e
    # After the fault, only the back motor's alarm: nothing in healthy time.
    assert all(r["false_alarms_per_min"] == 0 for r in runs)


def test_no_drop_in_is_found_without_its_folder(dropins, capsys):
    assert main(["check", "svf-residual"]) == 2
    assert "unknown detector 'svf-residual'" in capsys.readouterr().err
    assert "FDI_BENCH_DETECTOR_PATH" not in os.environ  # --detector-path did not leak


@pytest.mark.slow
def test_the_python_example_runs_a_suite_with_the_drop_in(dropins, tmp_path):
    script = _example(DOC.read_text(), "run_it.py")
    assert "run_suite" in script
    (tmp_path / "run_it.py").write_text(script)
    env = {**os.environ, "FDI_BENCH_DETECTOR_PATH": str(dropins)}
    proc = subprocess.run(
        [sys.executable, "run_it.py"], cwd=tmp_path, env=env, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "svf-residual" in proc.stdout and "diff-residual" in proc.stdout
    runs = json.loads((tmp_path / "results" / "from-python" / "runs.json").read_text())
    assert {r["detector"] for r in runs} >= {"svf-residual", "diff-residual"}
    assert all(r["status"] == "ok" for r in runs)


def test_the_docs_have_python_examples_to_run():
    pages = {page for page, _, _ in _runnable()}
    assert {"docs/scenarios.md", "docs/detectors.md", "docs/evaluators.md"} <= pages


@pytest.mark.parametrize(
    "page,index,code", _runnable(), ids=[f"{p}:{i}" for p, i, _ in _runnable()]
)
def test_every_python_example_runs(page, index, code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # whatever it writes goes here
    exec(compile(code, f"{page} block {index}", "exec"), {"__name__": "__doc_example__"})
