"""The plant is the seam: outside the helicopter's folder, no package module names the
helicopter's signals, parameters or channels. A second plant then touches its own folder
and nothing else. ``detectors/`` (whose modules may be plant-specific, declaring so) and
``docs/`` are outside the package's generic code and are not searched."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "fdi_bench"
HELICOPTER_FOLDER = PACKAGE / "plants" / "helicopter"

# What only the helicopter may spell, as regular expressions on each line.
PATTERNS = {
    "the helicopter's spec": r"\bHELICOPTER\b",
    "its score columns": r"\br_(front|back)\b",
    "its estimate columns": r"\bdV_(front|back)\b",
    "its threshold fields": r"\bthreshold_(front|back)\b",
    "its channel names as strings": r"""["'](front|back)["']""",
    "its angles": r"\b(eps|rho|theta)\b",
    "its force constant": r"\bK_f\b",
}


def _generic_modules() -> list[Path]:
    return [p for p in sorted(PACKAGE.rglob("*.py")) if HELICOPTER_FOLDER not in p.parents]


def _hits(text: str) -> list[tuple[int, str, str]]:
    found = []
    for n, line in enumerate(text.splitlines(), 1):
        for what, pattern in PATTERNS.items():
            if re.search(pattern, line):
                found.append((n, what, line.strip()))
    return found


def test_no_package_module_outside_the_helicopters_folder_names_the_helicopter():
    bad = [
        f"{p.relative_to(ROOT)}:{n}: {what}: {line}"
        for p in _generic_modules()
        for n, what, line in _hits(p.read_text(encoding="utf-8"))
    ]
    assert not bad, "helicopter names outside fdi_bench/plants/helicopter/:\n" + "\n".join(bad)


def test_the_seam_check_finds_each_pattern_it_lists():
    # A self-test: every pattern catches what it is for, and spares its near misses.
    caught = {
        "HELICOPTER.motors": "the helicopter's spec",
        'cols = ["t", "r_front"]': "its score columns",
        "est['dV_back']": "its estimate columns",
        "rec['threshold_front'] = 1": "its threshold fields",
        'motor = "back"': "its channel names as strings",
        "# eps is the elevation": "its angles",
        "model.K_f": "its force constant",
    }
    for line, what in caught.items():
        assert (1, what, line) in _hits(line), line
    for near_miss in ("epsilon = 1e-9", "f'threshold_{m}'", "K_fx = 2", "theta_hat = 0", "front"):
        assert not _hits(near_miss), near_miss


def test_the_helicopters_folder_holds_the_helicopter():
    # The seam would pass vacuously if the names had gone altogether.
    text = "\n".join(p.read_text(encoding="utf-8") for p in HELICOPTER_FOLDER.rglob("*.py"))
    for pattern in (r"\bHELICOPTER\b", r"\bK_f\b", r"\beps\b", r"""["']front["']"""):
        assert re.search(pattern, text), pattern
