"""Same suite and seeds give the same records: in this process, another one, and the
golden snapshot (``tests/golden/paper_seed0.json``)."""

import subprocess
import sys
from pathlib import Path

import pytest

GOLDEN_DIR = Path(__file__).parent / "golden"
sys.path.insert(0, str(GOLDEN_DIR))
import golden  # noqa: E402


@pytest.fixture(scope="module")
def fresh() -> str:
    return golden.dumps(golden.golden_records())


def test_paper_seed0_matches_the_golden_records(fresh):
    assert fresh == golden.GOLDEN.read_text(), (
        "alarm times on paper/seed 0 changed; if intended, run python tests/golden/golden.py"
    )


def test_a_fresh_process_gives_identical_records(fresh):
    out = subprocess.run(
        [sys.executable, str(GOLDEN_DIR / "golden.py"), "--print"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout == fresh
