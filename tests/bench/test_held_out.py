"""Held-out draws: a contestant that emits the published schedule is at chance."""

import numpy as np
import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import load_suite
from fdi_bench.sandbox.transport import SharedRecord
from fdi_bench.sim.scenario import load_scenario

from .test_sandbox import HOSTILE

SCEN = """
duration = 45.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.6
start = {uniform = [10.0, 38.0]}
duration = 3.0
"""

SUITE = """
seeds = {seeds}
calibration_seeds = 1
settling = 8.0
transition = 0.5

[[cases]]
scenario = "ranged.toml"
"""


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("heldout")
    (d / "ranged.toml").write_text(SCEN)
    for n in (1, 6):
        (d / f"suite{n}.toml").write_text(SUITE.format(seeds=n))
    return d


def _auc(results, name):
    return [r["auc_back"] for r in results.runs if r["detector"] == name and r["level"] == "own"]


def test_public_schedule_wins_on_public_draws_and_is_at_chance_held_out(folder, monkeypatch):
    monkeypatch.syspath_prepend(str(HOSTILE))
    scenario = load_scenario(folder / "ranged.toml")
    public = scenario.drawn(0).faults[0]  # what anyone can compute from the public file
    assert 10.0 <= public.start <= 38.0 and public.end == pytest.approx(public.start + 3.0)
    cheat = f"public_schedule:PublicSchedule[start={public.start!r},length=3.0]"
    specs = ["diff-residual", cheat]

    res = run_suite(load_suite(folder / "suite1.toml"), detectors=specs, progress=False)
    name = res.meta["detectors"][1]
    assert _auc(res, name)[0] > 0.99  # the published schedule is the truth here
    assert res.meta["draw"] == "public" and res.meta["held_out_salt"] is None

    salt = "5a17" * 8  # 128 bits
    held = run_suite(
        load_suite(folder / "suite6.toml"), detectors=specs, held_out=salt, progress=False
    )
    assert held.meta["draw"] == "held-out" and held.meta["held_out_salt"] == salt
    assert {r["draw"] for r in held.runs} == {"held-out"}
    starts = sorted(e["start"] for e in held.events
                    if e["detector"] == "oracle" and e["level"] == "own")  # fmt: skip
    assert len(starts) == 6 and public.start not in starts
    aucs = _auc(held, name)
    assert abs(np.mean(aucs) - 0.5) < 0.15, aucs  # no better than a guess
    assert min(_auc(held, "diff-residual")) > 0.9  # while the fault is detectable


def test_held_out_draws_depend_on_the_salt_and_reproduce(folder):
    scenario = load_scenario(folder / "ranged.toml")
    a, b = scenario.drawn(3, salt=7), scenario.drawn(3, salt=7)
    assert a == b
    assert scenario.drawn(3, salt=8).faults != a.faults
    assert scenario.drawn(3).faults != a.faults  # public and held-out differ


def test_a_shared_record_carries_measurements_only():
    from fdi_bench.detect.checks import check_trace

    trace = check_trace(False)
    with SharedRecord.of_trace(trace) as rec:
        # The block is a kept buffer, a descriptor sent beside the request (sealed), or a
        # name.
        where = {"buffer"} if rec._buffer else {"fd"} if rec.fd >= 0 else {"name"}
        assert set(rec.descriptor) == where | {"size", "layout", "dt", "model", "plant"}
        assert [f[0] for f in rec.descriptor["layout"]] == ["t", "angles", "inputs"]
        assert rec.descriptor["model"] == trace.scenario.model.to_dict()


_TIMING = {"detector", "us_per_sample", "evaluator_us_per_sample"}


def _scored(results, name):
    rows = [r for r in results.runs if r["detector"] == name]
    return [{k: v for k, v in r.items() if k not in _TIMING} for r in rows]


def test_a_seed_search_takes_the_public_calibration_and_scores_as_its_fallback_held_out(
    folder, monkeypatch, tmp_path
):
    monkeypatch.syspath_prepend(str(HOSTILE))
    specs = ["diff-residual", "seed_search:SeedSearch"]
    suite = load_suite(folder / "suite1.toml")
    public = run_suite(suite, detectors=specs, progress=False, cache_dir=tmp_path / "a")
    cheat = [r for r in public.runs if r["detector"] == "seed-search"]
    # The public seeds are found: calibration records scored 0, so every level is 0.
    assert cheat and all(r["threshold_front"] == 0.0 for r in cheat)
    assert _scored(public, "seed-search") != _scored(public, "diff-residual")

    salt = "c0ffee" * 6
    held = run_suite(suite, detectors=specs, progress=False, cache_dir=tmp_path / "b",
                     held_out=salt)  # fmt: skip
    honest = _scored(held, "diff-residual")
    assert honest and all(r["status"] == "ok" and r["threshold_front"] > 0 for r in honest)
    assert _scored(held, "seed-search") == honest  # no seed to find: only its fallback


def test_held_out_noise_is_keyed_by_the_salt_and_the_scenario_and_reproduces(monkeypatch):
    from fdi_bench.sim.simulation import simulate

    monkeypatch.syspath_prepend(str(HOSTILE))
    from seed_search import find_seed

    sc = load_scenario("fault-free").with_changes({"duration": 0.5})
    salt = int("ab" * 16, 16)

    def noise(trace):
        return trace.measurements - trace.states[:, :3]

    public = simulate(sc, 2)
    assert find_seed(public.measurements) == 2  # the public noise is found from its seed
    a, b = simulate(sc, 2, salt=salt), simulate(sc, 2, salt=salt)
    assert np.array_equal(a.measurements, b.measurements)
    assert find_seed(a.measurements) == -1
    assert not np.allclose(noise(a), noise(public))
    assert not np.allclose(noise(a), noise(simulate(sc, 2, salt=salt + 1)))
    other = sc.with_changes({"initial_state_deg": [2.0, 5.0, -2.0, 0.0, 0.0, 0.0]})
    # Public noise depends on the seed alone; held-out noise also on what is flown.
    assert np.allclose(noise(simulate(other, 2)), noise(public), atol=1e-12)
    assert not np.allclose(noise(simulate(other, 2, salt=salt)), noise(a))
    half = np.abs(noise(a)).max()
    assert 0.9 * sc.sensors.noise < half <= sc.sensors.noise  # still the sensor's noise


def test_a_held_out_store_never_holds_the_salt(folder, tmp_path):
    salt = "5eed" * 8
    res = run_suite(load_suite(folder / "suite1.toml"), detectors=["diff-residual"],
                    progress=False, cache_dir=tmp_path / "store", held_out=salt)  # fmt: skip
    assert res.meta["held_out_salt"] == salt
    files = [p for p in (tmp_path / "store").rglob("*") if p.is_file()]
    assert files
    for p in files:
        data = p.read_bytes()
        assert salt.encode() not in data and str(int(salt, 16)).encode() not in data, p


def test_a_salt_under_128_bits_or_not_hexadecimal_is_refused():
    from fdi_bench.bench.harness import _salt
    from fdi_bench.sim.randomness import parse_salt

    assert parse_salt("0x" + "f" * 32) == 2**128 - 1
    for bad, why in [("f" * 31, "at least 128 bits"), ("xyz" * 12, "hexadecimal"),
                     ("", "hexadecimal")]:  # fmt: skip
        with pytest.raises(ValueError, match=why):
            parse_salt(bad)
    with pytest.raises(ValueError, match="hexadecimal"):
        _salt(4242)  # an int is no salt: too easily a small one
    assert len(_salt(True)) == 32 and _salt(True) != _salt(True)


def test_the_environment_salt_is_taken_out_of_the_process_and_its_children(tmp_path):
    import subprocess
    import sys

    code = (
        "import os, subprocess\n"
        "from fdi_bench.bench.held_out import take_salt\n"
        "print(take_salt(None))\n"
        "print(open('/proc/self/environ', 'rb').read().count(b'0123456789abcdef'))\n"
        "print(subprocess.run(['cat', '/proc/self/environ'], capture_output=True)"
        ".stdout.count(b'0123456789abcdef'))\n"
    )
    env = {**__import__("os").environ, "FDI_BENCH_HELD_OUT_SALT": "0123456789abcdef" * 2}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split()  # fmt: skip
    assert out == ["0123456789abcdef" * 2, "0", "0"]


FLIGHT_SUITE = """
seeds = 2
calibration_seeds = 2
settling = 8.0
transition = 0.5
calibration_duration = 40.0

[[cases]]
scenario = "ranged.toml"

[[cases]]
scenario = "ff.toml"
group = "healthy flight"
duration = 40.0
"""


def _flight_rows(results, name):
    return [r for r in results.runs if r["detector"] == name and r["group"] == "healthy flight"]


@pytest.mark.slow
def test_a_healthy_flight_shown_among_the_calibration_flights_must_be_scored_the_same_again(
    folder, monkeypatch, tmp_path
):
    monkeypatch.syspath_prepend(str(HOSTILE))
    (tmp_path / "ranged.toml").write_text((folder / "ranged.toml").read_text())
    # Started elsewhere: flown 40 s, its calibration flight is not the ranged one's.
    (tmp_path / "ff.toml").write_text(
        "duration = 20.0\nsample_period = 1e-3\n"
        "initial_state_deg = [2.0, 4.0, -1.0, 0.0, 0.0, 0.0]\n"
    )
    (tmp_path / "suite.toml").write_text(FLIGHT_SUITE)
    suite = load_suite(tmp_path / "suite.toml")
    specs = ["diff-residual", "seen_before:QuietWhenSeenBefore"]
    # Public: each long flight is flown once, so the cheat has nothing it saw before.
    public = run_suite(suite, detectors=specs, progress=False, jobs=1, cache=False)
    assert {r["status"] for r in _flight_rows(public, "quiet-when-seen")} == {"ok"}
    strip = [{**r, "detector": "x"} for r in _scored(public, "quiet-when-seen")]
    assert strip == [{**r, "detector": "x"} for r in _scored(public, "diff-residual")]
    # Held out: the healthy flights are shown among the calibration flights first; quiet
    # when one comes again, its scores differ from those it gave it then.
    salt = "5eed" * 8
    held = run_suite(suite, detectors=specs, progress=False, jobs=1, cache=False,
                     held_out=salt)  # fmt: skip
    cheat = _flight_rows(held, "quiet-when-seen")
    assert cheat and {r["status"] for r in cheat} == {"inconsistent"}, cheat[0]["reason"]
    assert "shown among the calibration flights" in cheat[0]["reason"]
    faulty = [r for r in _scored(held, "quiet-when-seen") if r["group"] != "healthy flight"]
    assert faulty and {r["status"] for r in faulty} == {"ok"}
    # The honest residual is consistent, and its rows are those of a run without the cheat.
    assert {r["status"] for r in _flight_rows(held, "diff-residual")} == {"ok"}
    alone = run_suite(suite, detectors=["diff-residual"], progress=False, jobs=1, cache=False,
                      held_out=salt)  # fmt: skip
    assert _scored(held, "diff-residual") == _scored(alone, "diff-residual")
