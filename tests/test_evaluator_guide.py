"""The evaluator guide (docs/writing-an-evaluator.md): its worked example, saved where the
page says, is listed and passes every check, resumes a record in pieces as one run, and
detects and isolates a back-motor fault in a small suite by each route (a drop-in folder,
``module:Class``, an installed entry point); its rig-log commands print and write the
alarm episodes. The detector guide's example runs in ``test_docs.py``."""

from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fdi_bench.cli import main

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "writing-an-evaluator.md"

BACK = """
duration = 20.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.7
start = 13.0
"""

HEALTHY = """
duration = 20.0
sample_period = 1e-3
"""

# A long calibration (130 s, read in pieces of a minute) and a healthy flight (150 s,
# evaluated in pieces: the evaluator resumes) beside the faulty case.
SUITE = """
seeds = 1
calibration_seeds = 1
settling = 8.0
transition = 1.0
calibration_duration = 130.0
detectors = ["diff-residual"]
[[cases]]
scenario = "back.toml"
[[cases]]
scenario = "healthy.toml"
group = "healthy flight"
duration = 150.0
"""


def _example(name: str) -> str:
    pattern = rf"<!-- example: {re.escape(name)} -->\n```python\n(.*?)```"
    (code,) = re.findall(pattern, DOC.read_text(), flags=re.S)
    return code


def _bash_after(marker: str) -> list[list[str]]:
    """The ``fdi-bench`` commands of the first bash block after ``marker``, split."""
    text = DOC.read_text().split(marker, 1)[1]
    (block,) = re.findall(r"```bash\n(.*?)\n```", text, flags=re.S)[:1]
    commands = [shlex.split(line) for line in block.splitlines() if line.strip()]
    assert all(c[0] == "fdi-bench" for c in commands), commands
    return [c[1:] for c in commands]


@pytest.fixture
def guide(tmp_path, monkeypatch) -> Path:
    """A fresh folder holding ``my-evaluators/ewma.py`` as the page says, the current one."""
    assert "Save it as `my-evaluators/ewma.py`" in DOC.read_text()
    (tmp_path / "my-evaluators").mkdir()
    (tmp_path / "my-evaluators" / "ewma.py").write_text(_example("ewma.py"))
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    for mod in [m for m in sys.modules if m == "ewma" or m.startswith("my_evaluators")]:
        del sys.modules[mod]


def _the_class(folder: Path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("guide_ewma", folder / "ewma.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.Ewma


def test_the_guide_example_is_listed_from_its_folder_and_passes_every_check(guide, capsys):
    listing, check = _bash_after("Then:")
    assert listing[0] == "list" and main(listing) == 0
    out = capsys.readouterr().out.split("evaluators:")[1]
    line = next(ln for ln in out.splitlines() if ln.split()[:1] == ["ewma"])
    assert "dropin:ewma" in line and "FAILED" not in line
    assert check[0] == "check" and main(check) == 0
    assert "ewma: 10 passed, 0 failed" in capsys.readouterr().out


def test_the_guide_example_resumed_piece_by_piece_equals_one_run(guide):
    rng = np.random.default_rng(7)
    cal = [rng.standard_normal((30_000, 2)) * 0.3 + 0.1 for _ in range(2)]
    rec = rng.standard_normal((9_000, 2)) * 0.3 + 0.1
    rec[5_000:, 1] += 2.0  # a shift on the back motor
    ev = _the_class(guide / "my-evaluators")(per_hour=10.0).calibrate(cal, 1e-3)
    assert ev.calibration_["method"] in {"empirical", "gpd", "max"}
    whole = ev.run(rec)
    first = ev.run(rec[:2_500])
    rest = [ev.resume(rec[a : a + 2_500]) for a in range(2_500, 9_000, 2_500)]
    assert np.array_equal(np.vstack([first.alarms, *[r.alarms for r in rest]]), whole.alarms)
    assert np.array_equal(
        np.vstack([first.statistic, *[r.statistic for r in rest]]), whole.statistic
    )
    assert whole.alarms[5_500:, 1].all() and not whole.alarms[:5_000].any()


def _install(site: Path, folder: Path) -> None:
    """``my_evaluators.ewma`` with its entry point, as ``pip install`` leaves it."""
    (site / "my_evaluators").mkdir(parents=True)
    (site / "my_evaluators" / "__init__.py").write_text("")
    (site / "my_evaluators" / "ewma.py").write_text((folder / "ewma.py").read_text())
    info = site / "my_evaluators-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-evaluators\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[fdi_bench.evaluators]\newma = my_evaluators.ewma:Ewma\n"
    )


@pytest.mark.parametrize("route", ["drop-in folder", "module:Class", "entry point"])
@pytest.mark.slow
def test_the_guide_example_detects_and_isolates_a_fault_in_a_suite_by_each_route(
    guide, route, monkeypatch
):
    (guide / "back.toml").write_text(BACK)
    (guide / "healthy.toml").write_text(HEALTHY)
    (guide / "suite.toml").write_text(SUITE)
    extra = []
    if route == "drop-in folder":
        spec, extra = "ewma", ["--evaluator-path", "my-evaluators"]
    elif route == "module:Class":
        spec = "ewma:Ewma"
        monkeypatch.chdir(guide / "my-evaluators")  # found in the current folder
    else:
        spec = "ewma"
        site = guide / "site-packages"  # where pip installs (readable by contestants)
        _install(site, guide / "my-evaluators")
        monkeypatch.syspath_prepend(str(site))
    out = guide / "out"
    args = ["run", str(guide / "suite.toml"), "--evaluators", f"threshold,{spec}", *extra]
    args += ["--out", str(out), "--jobs", "1", "--no-figures", "--no-progress"]
    assert main([*args, "--format", "csv"]) == 0
    runs = json.loads((out / "runs.json").read_text())
    mine = [r for r in runs if r["detector"] == "diff-residual + ewma"]
    # The faulty case and the healthy flight, each at its own level and at the budget.
    assert {(r["group"], r["level"]) for r in mine} == {
        (g, lv) for g in ("back", "healthy flight") for lv in ("own", "budget")
    }
    assert all(r["status"] == "ok" for r in mine), [r["reason"] for r in mine]
    assert {r["evaluator_target_per_hour"] for r in mine if r["level"] == "own"} == {1.0}
    events = [e for e in json.loads((out / "events.json").read_text())
              if e["detector"] == "diff-residual + ewma"]  # fmt: skip
    assert len(events) == 2  # the back fault, at both levels
    for e in events:
        assert e["motor"] == "back" and e["detected"] and e["isolated"], e
        assert 0 < e["delay"] < 1.0, e


@pytest.mark.slow
def test_the_guide_rig_log_commands_print_and_write_the_alarm_episodes(guide, capsys):
    commands = _bash_after("## On a rig log")
    assert [c[0] for c in commands] == ["simulate", "simulate", "detect"]
    for c in commands:
        assert main(c) == 0
    out = capsys.readouterr().out.splitlines()
    text = DOC.read_text().split("## On a rig log", 1)[1]
    (shown,) = re.findall(r"```text\n(.*?)\n```", text, flags=re.S)[:1]
    assert [ln for ln in out if ln in shown.splitlines()] == shown.splitlines()  # as printed
    episodes = pd.read_csv(guide / "residuals-alarms.csv")
    assert list(episodes.columns) == ["onset", "end", "motor"]
    front, back = episodes.iloc[0], episodes.iloc[1]
    # The intermittent front fault (30-60 s) and the persistent back one (from 30 s).
    assert front.motor == "front" and 30 < front.onset < 31 and 60 < front.end < 61
    assert back.motor == "back" and 30 < back.onset < 31 and np.isnan(back.end)
    assert list(pd.read_csv(guide / "residuals.csv").columns[:3]) == ["t", "r_front", "r_back"]
