"""ARCHITECTURE.md's table of modules matches the code: every module it lists exists, and
every module of the package (and of the built-in detectors and evaluators) is listed."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("fdi_bench", "detectors", "evaluators")  # the folders that ship as the package
UNLISTED = {"__init__", "__main__"}  # a package's own file, and `python -m fdi_bench`


def listed_modules(text: str) -> set[str]:
    """``folder/module`` for each module the table's rows name: a row is
    ``| `folder/` | `a`, `b` | what |``; a row with an empty first cell continues the
    folder above it."""
    out: set[str] = set()
    folder = None
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not line.startswith("|") or len(cells) < 3 or re.fullmatch(r"[-:|\s]+", line):
            continue  # not a table row, or the line under a table's header
        first = re.fullmatch(r"`([\w/]+)/`", cells[0])
        if first:
            folder = first.group(1)
        elif cells[0]:
            continue  # the header, or a table of something else
        if folder is None:
            continue
        for name in re.findall(r"`(\w+)`", cells[1]):
            out.add(f"{folder}/{name}")
    return out


def package_modules() -> set[str]:
    found = set()
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            if path.stem in UNLISTED or "__pycache__" in path.parts:
                continue
            found.add(path.relative_to(ROOT).with_suffix("").as_posix())
    return found


def test_every_module_the_architecture_lists_exists_and_every_module_is_listed():
    listed = listed_modules((ROOT / "ARCHITECTURE.md").read_text(encoding="utf-8"))
    modules = package_modules()
    assert listed, "no module table found in ARCHITECTURE.md"
    assert not listed - modules, f"listed but not in the code: {sorted(listed - modules)}"
    assert not modules - listed, f"in the code but not listed: {sorted(modules - listed)}"


def test_the_check_reads_continuation_rows_and_catches_a_missing_module():
    table = (
        "| package | modules | what |\n|---|---|---|\n"
        "| `fdi_bench/sim/` | `plant`, `signals` | x |\n| | `faults` | y |\n"
        "| `detectors/` | `kalman` | z |\n"
    )
    assert listed_modules(table) == {
        "fdi_bench/sim/plant",
        "fdi_bench/sim/signals",
        "fdi_bench/sim/faults",
        "detectors/kalman",
    }
    assert "fdi_bench/sim/scenario" in package_modules() - listed_modules(table)
