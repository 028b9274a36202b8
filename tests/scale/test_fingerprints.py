"""A changed detector or package file recomputes exactly the records that depend on it."""

import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import load_suite
from fdi_bench.scale import fingerprints

SCEN = """
duration = 20.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.7
start = 12.0
"""

SUITE = """
seeds = 2
calibration_seeds = 1
settling = 8.0
transition = 1.0

[[cases]]
scenario = "back.toml"
"""

PLUGIN = """
from fdi_bench.detectors.diff_residual import DiffResidual


class Scaled(DiffResidual):
    name = "scaled"

    def _update(self, t, y, u):
        return super()._update(t, y, u) * {factor}

    def _run(self, meas):
        return super()._run(meas) * {factor}
"""

# 1 case x 2 seeds x 4 entrants (diff-residual, scaled, oracle, no-alarm) x 2 levels (own,
# the false-alarm budget); 1 calibration seed: the rule's statistics and the fit of the rule
# at the budget, per entrant.
EVAL, CAL = 2 * 4 * 2, 4 + 4


@pytest.fixture
def folder(tmp_path, monkeypatch):
    (tmp_path / "back.toml").write_text(SCEN)
    (tmp_path / "suite.toml").write_text(SUITE)
    (tmp_path / "plug").mkdir()
    (tmp_path / "plug" / "scaled_plugin.py").write_text(PLUGIN.format(factor="1.0"))
    monkeypatch.syspath_prepend(str(tmp_path / "plug"))
    return tmp_path


def _run(folder):
    return run_suite(
        load_suite(folder / "suite.toml"),
        detectors=["diff-residual", "scaled_plugin:Scaled"],
        out=str(folder / "out"),
        progress=False,
    )


def _threshold(results, name):
    return next(r["threshold_back"] for r in results.thresholds if r["detector"] == name)


def _rows(results, name):
    return [r for r in results.runs if r["detector"] == name]


def test_editing_a_plugin_recomputes_its_records_only(folder):
    first = _run(folder)
    assert first.meta["records_computed"] == EVAL + CAL
    (folder / "plug" / "scaled_plugin.py").write_text(PLUGIN.format(factor="1000.0"))
    second = _run(folder)
    # Its calibration (1), fit at the budget (1) and evaluation (2 seeds x 2 levels)
    # records; the others come from the store.
    assert second.meta["records_computed"] == 1 + 1 + 2 * 2
    assert second.meta["records_cached"] == EVAL + CAL - 6
    assert _threshold(second, "scaled") == pytest.approx(1000 * _threshold(first, "scaled"))
    key = ("case", "seed", "detected", "isolated", "threshold_back", "auc_back")
    strip = [{k: r[k] for k in key} for r in _rows(first, "diff-residual")]
    assert strip == [{k: r[k] for k in key} for r in _rows(second, "diff-residual")]


def _edit(monkeypatch, rel: str):
    """Make the fingerprints see ``rel`` (a package source file) as edited."""
    read = fingerprints._read

    def edited(path):
        data = read(path)
        return data + b"\n# edited\n" if path.as_posix().endswith(rel) else data

    monkeypatch.setattr(fingerprints, "_read", edited)
    fingerprints.fingerprint.cache_clear()
    fingerprints.record_fingerprint.cache_clear()


@pytest.fixture
def restore_fingerprints():
    yield
    fingerprints.fingerprint.cache_clear()
    fingerprints.record_fingerprint.cache_clear()


def test_editing_the_scoring_code_recomputes_evaluations_but_not_calibrations(
    folder, monkeypatch, restore_fingerprints
):
    first = _run(folder)
    _edit(monkeypatch, "fdi_bench/score/scoring.py")
    second = _run(folder)
    assert second.meta["records_computed"] == EVAL
    assert second.meta["records_cached"] == CAL
    assert [r["detected"] for r in first.runs] == [r["detected"] for r in second.runs]


def test_editing_the_simulation_code_recomputes_everything(
    folder, monkeypatch, restore_fingerprints
):
    _run(folder)
    _edit(monkeypatch, "fdi_bench/sim/plant.py")
    second = _run(folder)
    assert second.meta["records_computed"] == EVAL + CAL
    assert second.meta["records_cached"] == 0


def test_editing_a_file_nothing_depends_on_recomputes_nothing(
    folder, monkeypatch, restore_fingerprints
):
    _run(folder)
    _edit(monkeypatch, "fdi_bench/report/text.py")
    assert _run(folder).meta["records_computed"] == 0


def test_every_group_names_existing_files():
    for group, patterns in fingerprints.GROUPS.items():
        for pattern in patterns:
            assert list(fingerprints._PKG.glob(pattern)), (group, pattern)


def test_every_module_a_worker_hands_a_task_to_is_in_the_records_fingerprint():
    # A record made by code outside its fingerprint would be served after that code
    # changed (bench/healthy.py, which scores the long healthy flights, was left out).
    import ast
    from pathlib import Path

    worker = Path(fingerprints._PKG, "bench", "worker.py")
    work = {
        f"bench/{alias.name}.py"
        for node in ast.walk(ast.parse(worker.read_text()))
        if isinstance(node, ast.ImportFrom) and node.module == "fdi_bench.bench"
        for alias in node.names
    }
    assert work >= {"bench/tasks.py", "bench/healthy.py"}
    hashed = {
        p.relative_to(fingerprints._PKG).as_posix()
        for pattern in fingerprints.GROUPS["tasks"]
        for p in fingerprints._PKG.glob(pattern)
    }
    assert work <= hashed, sorted(work - hashed)
    for kind in ("cal", "fit", "eval", "cl", "series"):
        assert "tasks" in fingerprints.RECORD_GROUPS[kind], kind
