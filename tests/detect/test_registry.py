import os
import subprocess
import sys
import textwrap

import pytest

import fdi_bench
from fdi_bench.detect.checks import check_detector
from fdi_bench.detect.registry import DetectorSpecError, get_detector, list_detectors, parse_spec

PLUGIN = '''
import numpy as np
from fdi_bench.detect.detector import Detector


class VoltageJump(Detector):
    """Third-party example: scores are the commanded voltages' deviation from -7.5 V."""

    name = "voltage-jump"

    def __init__(self, *, offset=7.5):
        self.offset = offset

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return np.array([u[0] + self.offset, u[1] + self.offset])
'''


def _install_plugin(root, dist, entries, module_name="fdibench_demo_plugin", body=PLUGIN):
    """A package plus a ``*.dist-info`` with ``entry_points.txt``: what pip would leave."""
    (root / f"{module_name}.py").write_text(body)
    info = root / f"{dist}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    lines = "\n".join(f"{k} = {v}" for k, v in entries.items())
    (info / "entry_points.txt").write_text(f"[fdi_bench.detectors]\n{lines}\n")


@pytest.fixture
def plugin_path(tmp_path, monkeypatch):
    _install_plugin(
        tmp_path,
        "fdibench-demo",
        {
            "voltage-jump": "fdibench_demo_plugin:VoltageJump",
            "broken-plugin": "fdibench_missing_module:Nothing",
            "diff-residual": "fdibench_demo_plugin:VoltageJump",
        },
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for mod in [m for m in sys.modules if m.startswith("fdibench_demo_plugin")]:
        del sys.modules[mod]


def test_builtins_are_found_by_scanning_the_detectors_folder():
    names = {e.name: e for e in list_detectors()}
    assert names["diff-residual"].origin == "builtin:diff_residual"
    assert names["sm-uio"].ok


def test_entry_point_plugin_is_listed_checked_and_run(plugin_path, paper_trace):
    entries = {(e.name, e.origin): e for e in list_detectors()}
    e = entries[("voltage-jump", "entry-point:fdibench-demo")]
    assert e.ok
    det = get_detector("voltage-jump[offset=7.0]")
    assert det.display_name == "voltage-jump[offset=7]"
    check_detector(det)
    res = det.run(paper_trace)
    assert res.scores[0, 0] == pytest.approx(paper_trace.inputs[0, 0] + 7.0)


def test_failed_plugin_is_listed_with_its_reason_and_breaks_nothing(plugin_path):
    entries = {e.name: e for e in list_detectors() if e.origin.startswith("entry-point")}
    broken = entries["broken-plugin"]
    assert broken.status == "failed" and "ModuleNotFoundError" in broken.error
    assert get_detector("diff-residual").name == "diff-residual"
    with pytest.raises(DetectorSpecError, match="failed to load.*ModuleNotFoundError"):
        get_detector("broken-plugin")


def test_duplicate_names_are_reported_and_the_builtin_wins(plugin_path):
    dups = [e for e in list_detectors() if e.status == "duplicate"]
    assert [(e.name, e.duplicate_of) for e in dups] == [("diff-residual", "builtin:diff_residual")]
    assert type(get_detector("diff-residual")).__name__ == "DiffResidual"


def test_module_colon_class_spec_loads_without_registration(plugin_path):
    det = get_detector("fdibench_demo_plugin:VoltageJump", offset=1.0)
    assert det.offset == 1.0


@pytest.mark.slow
def test_cli_list_shows_plugins_and_failures(plugin_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugin_path), *sys.path])}
    out = subprocess.run(
        [sys.executable, "-m", "fdi_bench.cli", "list"], env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert "voltage-jump" in out.stdout
    assert "broken-plugin" in out.stdout and "FAILED" in out.stdout
    assert "DUPLICATE" in out.stdout


def test_a_plugin_that_raises_on_import_is_contained(tmp_path, monkeypatch):
    _install_plugin(
        tmp_path,
        "fdibench-bad",
        {"explodes": "fdibench_bad_plugin:X"},
        module_name="fdibench_bad_plugin",
        body="raise RuntimeError('boom')\n",
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    e = {x.name: x for x in list_detectors()}["explodes"]
    assert e.status == "failed" and "RuntimeError: boom" in e.error


def test_spec_parsing_and_errors():
    assert parse_spec("diff-residual[mu_F=0.1,L=200]") == (
        "diff-residual",
        {"mu_F": 0.1, "L": 200},
    )
    assert parse_spec("sm-uio[rates='gyros']") == ("sm-uio", {"rates": "gyros"})
    with pytest.raises(DetectorSpecError, match="did you mean 'diff-residual'"):
        get_detector("diff-residal")
    with pytest.raises(DetectorSpecError, match="unknown parameter.*mu_X.*allowed: mu_F"):
        get_detector("diff-residual[mu_X=1]")
    with pytest.raises(DetectorSpecError, match="literal"):
        get_detector("diff-residual[mu_F=os.system]")


def test_get_detector_is_exported_at_top_level():
    assert fdi_bench.get_detector is get_detector


def test_builtin_detector_unpickles_in_a_fresh_process(tmp_path):
    import pickle

    path = tmp_path / "det.pkl"
    path.write_bytes(pickle.dumps(get_detector("sm-uio[mu_F=0.1]")))
    code = textwrap.dedent(f"""
        import pickle
        d = pickle.loads(open({str(path)!r}, "rb").read())
        print(d.display_name)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.strip() == "sm-uio[mu_F=0.1]", out.stderr


HOSTILE = __import__("pathlib").Path(__file__).parents[1] / "hostile_detectors"


def test_a_module_calling_sys_exit_at_import_is_a_failed_entry(monkeypatch):
    from fdi_bench.detect.registry import PluginLoadError, module_entries

    monkeypatch.syspath_prepend(str(HOSTILE))
    (entry,) = module_entries("exits_at_import")
    assert entry.status == "failed" and "called sys.exit(3) at import" in entry.error
    with pytest.raises(PluginLoadError, match=r"sys.exit\(3\)"):
        get_detector("exits_at_import:Anything")


def test_what_a_plugin_prints_at_import_goes_to_stderr(monkeypatch, capsys):
    from fdi_bench.detect.registry import module_entries

    monkeypatch.syspath_prepend(str(HOSTILE))
    sys.modules.pop("breakers", None)
    names = {e.name for e in module_entries("breakers")}
    assert {"sys-exit", "prints"} <= names
    out = capsys.readouterr()
    assert "hostile import" not in out.out and "hostile import" in out.err


# -- drop-in folders (--detector-path, $FDI_BENCH_DETECTOR_PATH) --------------------------

DROPIN_SUITE = """
seeds = 1
calibration_seeds = 1
settling = 1.0
transition = 0.5
detectors = ["voltage-jump", "diff-residual"]
[[cases]]
scenario = "short.toml"
"""


def _dropins(folder):
    folder.mkdir()
    (folder / "jump.py").write_text(PLUGIN)
    (folder / "exits.py").write_text("import sys\nsys.exit(3)\n")
    (folder / "raises.py").write_text("raise RuntimeError('broken on purpose')\n")
    (folder / "_private.py").write_text("raise RuntimeError('never imported')\n")
    return folder


def test_a_drop_in_folder_is_listed_with_its_failures_and_nothing_leaks(tmp_path, capsys):
    from fdi_bench.cli import main

    folder = _dropins(tmp_path / "mine")
    assert main(["list", "--detector-path", str(folder)]) == 0
    lines = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines() if "dropin:" in ln}
    assert "dropin:jump" in lines["voltage-jump"] and "FAILED" not in lines["voltage-jump"]
    assert "FAILED" in lines["exits"] and "sys.exit(3)" in lines["exits"]
    assert "FAILED" in lines["raises"] and "broken on purpose" in lines["raises"]
    assert "_private" not in lines
    assert "voltage-jump" not in {e.name for e in list_detectors()}  # the path was restored


@pytest.mark.slow
def test_a_drop_in_is_scored_in_a_suite_and_its_broken_neighbours_break_nothing(
    tmp_path, monkeypatch
):
    from fdi_bench.bench import contestants
    from fdi_bench.bench.suite import load_suite

    contestants.detector_registry(None)  # the fork server is up before the folder is named
    folder = _dropins(tmp_path / "mine")
    monkeypatch.setenv("FDI_BENCH_DETECTOR_PATH", str(folder))
    (tmp_path / "short.toml").write_text("duration = 3.0\nsample_period = 1e-3\n")
    (tmp_path / "suite.toml").write_text(DROPIN_SUITE)
    # Two jobs: the pool's workers and their contestant processes must see it too.
    res = fdi_bench.run_suite(load_suite(tmp_path / "suite.toml"), jobs=2, progress=False)
    status = {r["detector"]: r["status"] for r in res.runs}
    assert status["voltage-jump"] == "ok" and status["diff-residual"] == "ok"


def test_a_missing_detector_path_is_refused_in_one_line(tmp_path, capsys):
    from fdi_bench.cli import main

    assert main(["list", "--detector-path", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--detector-path" in err and "not a folder" in err


def test_module_colon_class_in_the_current_folder_loads_and_a_miss_says_where(
    tmp_path, monkeypatch, capsys
):
    from fdi_bench.cli import main

    (tmp_path / "here_plugin.py").write_text(PLUGIN)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    assert main(["check", "here_plugin:VoltageJump"]) == 0
    assert main(["check", "not_here:Thing"]) == 2
    err = capsys.readouterr().err
    assert "not_here" in err and "current folder" in err and "--detector-path" in err


def test_a_drop_in_or_a_current_folder_module_named_like_a_library_shadows_nothing(
    tmp_path, monkeypatch, capsys
):
    import json as real_json

    import numpy as real_numpy

    from fdi_bench.cli import main

    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "json.py").write_text("raise RuntimeError('I am not the json module')\n")
    assert main(["list", "--detector-path", str(folder)]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if "dropin:json" in ln)
    assert "FAILED" in line and "not the json module" in line
    assert sys.modules["json"] is real_json  # imported as fdi_bench.dropin_detectors.json
    # In the current folder a numpy.py loses to the real numpy: the folder is searched last.
    (tmp_path / "numpy.py").write_text(PLUGIN.replace("VoltageJump", "Evil"))
    monkeypatch.chdir(tmp_path)
    assert main(["check", "numpy:Evil"]) == 2
    assert "Evil" in capsys.readouterr().err
    assert sys.modules["numpy"] is real_numpy


@pytest.mark.parametrize(
    "doc, want",
    [
        ("``river.drift.PageHinkley`` per motor (needs\n    ``pip install x``).\n\nMore.",
         "river.drift.PageHinkley per motor (needs pip install x)."),
        ("Page's CUSUM (Basseville & Nikiforov, *Detection of Abrupt Changes*, 1993).",
         "Page's CUSUM (Basseville & Nikiforov, Detection of Abrupt Changes, 1993)."),
        ("FDI (Perez-Ventura et al., Section 4). Then more.",
         "FDI (Perez-Ventura et al., Section 4)."),
        (":class:`~fdi_bench.Detector` with |r| > h", "fdi_bench.Detector with |r| > h"),
        (None, ""),
    ],
)  # fmt: skip
def test_a_listing_shows_the_first_sentence_whole_and_without_markup(doc, want):
    from fdi_bench.detect.registry import summary

    assert summary(doc) == want


def test_a_dropin_imported_from_one_folder_is_imported_again_from_another(tmp_path, monkeypatch):
    from fdi_bench.detect.registry import dropin_entries
    from fdi_bench.resources import DETECTOR_PATH_ENV, refresh_dropins

    one, two = tmp_path / "one", tmp_path / "two"
    for folder, body in ((one, ""), (two, PLUGIN_MOVED)):
        folder.mkdir()
        (folder / "moved_det.py").write_text(body)
    try:
        monkeypatch.setenv(DETECTOR_PATH_ENV, str(one))
        refresh_dropins()
        assert [e.name for e in dropin_entries() if e.ok] == []  # no class in the first
        monkeypatch.setenv(DETECTOR_PATH_ENV, str(two))
        refresh_dropins()
        assert [e.name for e in dropin_entries() if e.ok] == ["moved-det"]
    finally:
        monkeypatch.delenv(DETECTOR_PATH_ENV)
        refresh_dropins()


PLUGIN_MOVED = """
from fdi_bench.detectors.diff_residual import DiffResidual


class Moved(DiffResidual):
    name = "moved-det"
"""
