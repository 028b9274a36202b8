"""The shared record store: a plain rerun computes nothing; ``fdi-bench cache info|clear``;
numba's compiled kernels kept in the user cache, never in the package folder."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import fdi_bench
from fdi_bench.cli import main
from fdi_bench.resources import cache_dir, records_dir

SCEN = """
duration = 6.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.7
start = 3.0
"""

SUITE = """
description = "shared cache test"
seeds = 2
calibration_seeds = 1
settling = 2.0
transition = 0.5
detectors = ["diff-residual"]

[[cases]]
scenario = "short.toml"
"""


@pytest.fixture
def suite(tmp_path):
    (tmp_path / "short.toml").write_text(SCEN)
    (tmp_path / "suite.toml").write_text(SUITE)
    return tmp_path / "suite.toml"


def _run(suite, out, *extra) -> dict:
    args = ["run", str(suite), "--out", str(out), "--jobs", "1", "--no-figures"]
    assert main([*args, "--no-progress", "--format", "csv", *extra]) == 0
    return json.loads((out / "meta.json").read_text())


def _clear() -> int:
    """``fdi-bench cache clear`` on this test's cache folder, with a compiled kernel of an
    older package version in it."""
    old = cache_dir() / "numba" / "0123456789abcdef" / "sub"
    old.mkdir(parents=True)
    (old / "k.nbi").write_bytes(b"x" * 10)
    (cache_dir() / "figures").mkdir(exist_ok=True)
    (cache_dir() / "figures" / "f.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    code = main(["cache", "clear"])
    assert not (cache_dir() / "numba").exists() and not (cache_dir() / "figures").exists()
    return code


def _rows(out: Path) -> list[dict]:
    drop = ("us_per_sample", "evaluator_us_per_sample")
    rows = json.loads((out / "runs.json").read_text())
    return [{k: v for k, v in r.items() if not k.startswith(drop)} for r in rows]


@pytest.mark.slow
def test_a_plain_second_run_computes_nothing_and_gives_the_same_records(suite, tmp_path):
    first = _run(suite, tmp_path / "a")
    assert first["records_computed"] > 0 and first["records_cached"] == 0
    second = _run(suite, tmp_path / "b")  # another results folder, the same shared store
    assert second["records_computed"] == 0
    assert second["records_cached"] == first["records_computed"]
    assert _rows(tmp_path / "b") == _rows(tmp_path / "a")
    # The store is the user cache's, not a folder inside the results.
    assert not (tmp_path / "a" / "cache").exists()
    assert any((records_dir() / "eval").glob("*.json"))


@pytest.mark.slow
def test_cache_dir_keeps_the_records_apart_from_the_shared_store(suite, tmp_path):
    own = tmp_path / "own-store"
    meta = _run(suite, tmp_path / "a", "--cache-dir", str(own))
    assert meta["records_computed"] > 0 and any((own / "eval").glob("*.json"))
    assert not records_dir().exists()
    again = _run(suite, tmp_path / "b")  # the shared store is still empty
    assert again["records_computed"] == meta["records_computed"]


@pytest.mark.slow
def test_cache_info_counts_what_is_stored_and_clear_empties_it(suite, tmp_path, capsys):
    first = _run(suite, tmp_path / "a")
    capsys.readouterr()
    assert main(["cache", "info"]) == 0
    info = capsys.readouterr().out
    assert str(cache_dir()) in info
    evals = len(list((records_dir() / "eval").glob("*.json")))
    assert evals > 0 and f"eval {evals}," in info
    records_line = next(ln for ln in info.splitlines() if ln.strip().startswith("records "))
    assert int(records_line.split()[1]) == sum(1 for p in records_dir().rglob("*") if p.is_file())
    assert _clear() == 0
    out = capsys.readouterr().out
    assert "removed records:" in out and "removed compiled kernels: 1 files" in out
    assert "removed figures:" in out
    assert not records_dir().exists()
    again = _run(suite, tmp_path / "b")
    assert again["records_computed"] == first["records_computed"]


def test_cache_clear_removes_a_linked_store_but_not_what_it_points_to(tmp_path):
    outside = tmp_path / "precious"
    outside.mkdir()
    (outside / "keep.txt").write_text("mine")
    cache_dir().mkdir(parents=True, exist_ok=True)
    records_dir().symlink_to(outside)
    assert _clear() == 0
    assert (outside / "keep.txt").read_text() == "mine"
    assert not records_dir().exists() and not records_dir().is_symlink()


def test_an_unwritable_cache_dir_is_refused_in_one_line(suite, tmp_path, capsys):
    (tmp_path / "file").write_text("not a folder")
    args = ["run", str(suite), "--out", str(tmp_path / "a"), "--no-figures", "--no-progress"]
    assert main([*args, "--cache-dir", str(tmp_path / "file")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--cache-dir" in err and "Traceback" not in err


def test_compiled_kernels_go_to_the_user_cache_not_the_package_folder(tmp_path):
    # A fresh process with no NUMBA_CACHE_DIR of its own: what importing fdi_bench sets.
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["FDI_BENCH_CACHE_DIR"] = str(tmp_path / "user-cache")
    package = Path(fdi_bench.__file__).resolve().parent
    before = {p: p.stat().st_mtime for p in package.rglob("*.nb[ic]")}
    code = "import os, fdi_bench.numerics as n\nn.spow(2.0, 1, 2)\n"
    code += "print(os.environ['NUMBA_CACHE_DIR'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    numba_dir = Path(out.stdout.strip().splitlines()[-1])
    assert numba_dir.parent == tmp_path / "user-cache" / "numba"
    assert any(numba_dir.rglob("numerics.spow-*.nbi"))  # the kernel was cached there
    after = {p: p.stat().st_mtime for p in package.rglob("*.nb[ic]")}
    assert after == before  # nothing written into the package folder


def test_the_kernel_cache_folder_changes_with_any_kernel_source(tmp_path, monkeypatch):
    import fdi_bench.resources as res

    pkg = tmp_path / "pkg"
    (pkg / "sim").mkdir(parents=True)
    (pkg / "numerics.py").write_text("from numba import njit\n@njit\ndef f(x):\n    return x\n")
    (pkg / "sim" / "loop.py").write_text("from numba import njit\n")
    (pkg / "cli.py").write_text("print('no kernels here')\n")
    monkeypatch.setattr(res, "_PKG", pkg)
    first = res.kernel_fingerprint()
    (pkg / "cli.py").write_text("print('still none')\n")
    assert res.kernel_fingerprint() == first  # editing code without kernels keeps the cache
    (pkg / "numerics.py").write_text("from numba import njit\n@njit\ndef f(x):\n    return -x\n")
    assert res.kernel_fingerprint() != first  # an inlined helper changed: a fresh folder


def test_cache_clear_removes_the_plugins_kernels_and_names_a_numba_folder_it_leaves(
    tmp_path, capsys, monkeypatch
):
    mine = cache_dir() / "plugin-kernels" / "0123456789abcdef"
    mine.mkdir(parents=True)
    (mine / "k.nbi").write_bytes(b"x")
    chosen = tmp_path / "my-numba"
    chosen.mkdir()
    (chosen / "other-project.nbi").write_bytes(b"y")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(chosen))
    assert main(["cache", "clear"]) == 0
    out = capsys.readouterr().out
    assert not mine.exists() and "removed plug-ins' kernels: 1 files" in out
    assert (chosen / "other-project.nbi").exists()
    assert f"left NUMBA_CACHE_DIR={chosen}" in out
