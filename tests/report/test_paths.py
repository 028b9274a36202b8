"""Paths as a results folder records them: relative to the folder holding it, the
package's own files by the package, never an absolute path of the machine."""

from __future__ import annotations

import shlex

from fdi_bench.report.paths import PACKAGE, shown_command, shown_path
from fdi_bench.resources import package_folder


def test_a_built_in_suite_is_named_by_the_package_wherever_it_is_installed(tmp_path):
    suite = package_folder("scenarios") / "suites" / "paper.toml"
    assert shown_path(str(suite), tmp_path / "out") == f"{PACKAGE}/suites/paper.toml"


def test_a_file_of_the_user_is_relative_to_the_folder_holding_the_results_folder(tmp_path):
    out = tmp_path / "results" / "run-1"
    assert shown_path(str(tmp_path / "my" / "s.toml"), out) == "../my/s.toml"
    assert shown_path(str(out), out) == "run-1"  # --out: run again from its parent
    assert shown_path("suites/x.toml", out) == "suites/x.toml"  # the user's own words kept
    assert shown_path("<memory>", out) == "<memory>"


def test_the_command_keeps_its_words_and_loses_every_absolute_path(tmp_path):
    out = tmp_path / "r" / "paper"
    argv = ["run", str(tmp_path / "s u.toml"), f"--out={out}", "--out", str(out), "-j", "2"]
    shown = shown_command(argv, out)
    assert str(tmp_path) not in shown
    assert shlex.split(shown) == [
        "fdi-bench", "run", "../s u.toml", "--out=paper", "--out", "paper", "-j", "2"
    ]  # fmt: skip
