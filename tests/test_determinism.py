"""Same suite and seeds give the same records: in this process and another one, exactly;
against the golden snapshot (``tests/golden/paper_seed0.json``), within stated tolerances.

numpy and numba are only bounded from below, so a newer toolchain (another libm, SIMD
path or LLVM) may change the last bits of a float; the snapshot then still holds: every
delay to the sample, every level (thresholds, offsets, AUCs) to a relative 1e-12, every
count, flag and name exactly. Two runs on one toolchain must agree bit for bit.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

GOLDEN_DIR = Path(__file__).parent / "golden"
sys.path.insert(0, str(GOLDEN_DIR))
import golden  # noqa: E402

SAMPLE_PERIOD = 1e-4  # the paper scenario's (checked below)
DELAYS = ("delay", "isolation_delay", "clearing_delay")  # to the sample
LEVELS = ("threshold_front", "threshold_back", "offset_front", "offset_back",
          "auc_front", "auc_back")  # fmt: skip
LEVEL_RTOL = 1e-12


def golden_differences(got: dict, want: dict) -> list[str]:
    """Where ``got`` departs from the golden records ``want`` beyond the tolerances."""
    out = []
    for kind in ("runs", "events"):
        if len(got[kind]) != len(want[kind]):
            out.append(f"{kind}: {len(got[kind])} records, the golden ones {len(want[kind])}")
            continue
        for i, (g, w) in enumerate(zip(got[kind], want[kind], strict=True)):
            if g.keys() != w.keys():
                out.append(f"{kind}[{i}]: fields {sorted(g)} != {sorted(w)}")
                continue
            for key, expected in w.items():
                value = g[key]
                if key in DELAYS and value is not None and expected is not None:
                    same = round(value / SAMPLE_PERIOD) == round(expected / SAMPLE_PERIOD)
                elif key in LEVELS and value is not None and expected is not None:
                    same = math.isclose(value, expected, rel_tol=LEVEL_RTOL, abs_tol=0.0)
                else:
                    same = value == expected
                if not same:
                    out.append(f"{kind}[{i}] {w.get('detector')} {key}: {value!r} != {expected!r}")
    return out


@pytest.fixture(scope="module")
def fresh() -> str:
    return golden.dumps(golden.golden_records())


def test_paper_seed0_matches_the_golden_records(fresh):
    from fdi_bench.sim.scenario import load_scenario

    assert load_scenario("paper").sample_period == SAMPLE_PERIOD
    differences = golden_differences(json.loads(fresh), json.loads(golden.GOLDEN.read_text()))
    assert not differences, (
        "records on paper/seed 0 changed beyond the tolerances; if intended, run "
        "python tests/golden/golden.py\n" + "\n".join(differences[:20])
    )


def test_the_golden_tolerances_are_a_sample_and_a_relative_1e12():
    want = json.loads(golden.GOLDEN.read_text())
    assert not golden_differences(want, want)
    event = next(i for i, e in enumerate(want["events"]) if e["delay"])
    run = 0

    def changed(kind, i, key, value):
        got = json.loads(json.dumps(want))
        got[kind][i][key] = value
        return golden_differences(got, want)

    delay = want["events"][event]["delay"]
    assert not changed("events", event, "delay", delay + 0.3 * SAMPLE_PERIOD)  # same sample
    assert changed("events", event, "delay", delay + SAMPLE_PERIOD)  # the next one
    assert changed("events", event, "delay", None)
    level = want["runs"][run]["threshold_back"]
    assert not changed("runs", run, "threshold_back", level * (1 + 1e-13))
    assert changed("runs", run, "threshold_back", level * (1 + 1e-11))
    assert changed("runs", run, "false_alarms", want["runs"][run]["false_alarms"] + 1)
    assert changed("events", event, "toggles", want["events"][event]["toggles"] + 1)
    got = json.loads(json.dumps(want))
    got["runs"].pop()
    assert golden_differences(got, want)


@pytest.mark.slow
def test_a_fresh_process_gives_identical_records(fresh):
    out = subprocess.run(
        [sys.executable, str(GOLDEN_DIR / "golden.py"), "--print"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout == fresh  # bit for bit: the same toolchain
