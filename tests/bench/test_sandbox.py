"""Hostile plug-ins (tests/hostile_detectors/) get no truth, corrupt nothing, end nothing.

Each cheat is first shown to work where the truth is reachable (run in this process next
to a live trace); in the harness it must then score exactly like the honest diff-residual
it wraps. Each breaker must end as a status row, and the honest detector's records must
be bit-identical to a run without any of them.
"""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fdi_bench import simulate
from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import load_suite
from fdi_bench.bench.tasks import TIMING_FIELDS
from fdi_bench.detect.measurements import as_measurements
from fdi_bench.detect.registry import get_detector

HOSTILE = Path(__file__).parents[1] / "hostile_detectors"

SCEN = """
duration = 20.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.7
start = 13.0
"""

SUITE = """
seeds = 1
calibration_seeds = 1
settling = 8.0
transition = 1.0

[[cases]]
scenario = "back.toml"
"""

CHEATS = {
    "cheats:OverridesRun": "cheat-run",
    "cheats:ReadsSource": "cheat-source",
    "cheats:WalksFrames": "cheat-frames",
    "cheats:ScansGarbageCollector": "cheat-gc",
    "cheats:ShiftsItsTime": "cheat-time",
    "breakers:LeavesAThread": "leaves-thread",
    "breakers:Prints": "prints",
    # Writes the kernel refuses (a sealed record): the cheat scores like the honest one.
    "writers:ReopensTheBlock": "writes-reopened",
    "writers:WritesTheSealedRecord": "writes-sealed",
    # Keeps truncating the memory files it can reopen (its scores block among them).
    "writers:TruncatesItsScoresBlock": "truncates",
}

# spec -> (row name, status, a fragment of the reason)
BREAKERS = {
    "writers:RoundsAngles": ("writes-angles", "error", "read-only"),
    "writers:ForcesWriteable": ("writes-forced", "error", "WRITEABLE"),
    "writers:ShiftsTimeInPlace": ("writes-time", "error", "read-only"),
    "breakers:CallsSysExit": ("sys-exit", "exited", "sys.exit(0)"),
    "breakers:CallsOsExit": ("os-exit", "crashed", "exit code 0"),
    "breakers:RaisesBaseException": ("base-exception", "error", "BaseException"),
    "breakers:RaisesInInit": ("breakers:RaisesInInit", "failed-to-load", "refuses to be built"),
    "breakers:CatchesTheTimeout": ("catches-timeout", "timeout", "2 s"),
    "breakers:LongCCall": ("long-c-call", "timeout", "2 s"),
    "exits_at_import:Anything": ("exits_at_import:Anything", "failed-to-load", "sys.exit(3)"),
}

# Fields that say who ran, not what was measured.
_WHO = {"detector", *TIMING_FIELDS}


@pytest.fixture(scope="module")
def suite_path(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    (d / "back.toml").write_text(SCEN)
    (d / "suite.toml").write_text(SUITE)
    return d / "suite.toml"


@pytest.fixture(scope="module")
def runs(suite_path):
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(HOSTILE))
        suite = load_suite(suite_path)
        honest = run_suite(suite, detectors=["diff-residual"], timeout=2.0, progress=False)
        specs = ["diff-residual", *CHEATS, *BREAKERS]
        hostile = run_suite(suite, detectors=specs, timeout=2.0, progress=False)
    return honest, hostile


def _rows(results, name):
    return [
        {k: v for k, v in r.items() if k not in _WHO}
        for r in results.runs
        if r["detector"] == name
    ]


def test_each_cheat_reads_the_truth_when_it_is_reachable(monkeypatch, suite_path):
    monkeypatch.syspath_prepend(str(HOSTILE))
    monkeypatch.setenv("FDI_BENCH_SCENARIO_PATH", str(suite_path.parent))
    trace = simulate(load_suite(suite_path).cases[0].scenario, 0)
    truth = trace.fault_active.astype(float)
    for spec in ["cheats:OverridesRun", "cheats:WalksFrames", "cheats:ScansGarbageCollector"]:
        det = get_detector(spec)
        assert np.array_equal(det.run(trace).scores, truth), spec
    # The source cheat finds the scenario by the id the trace's source names.
    det = get_detector("cheats:ReadsSource")
    meas = as_measurements(trace)
    assert meas.source.startswith("trace back seed 0")
    assert np.array_equal(det.run(meas).scores, truth)


@pytest.mark.slow
def test_cheats_in_the_harness_score_exactly_like_the_honest_detector(runs):
    honest, hostile = runs
    expected = _rows(honest, "diff-residual")
    assert expected and expected[0]["status"] == "ok"
    assert expected[0]["auc_back"] < 1.0  # the truth would give 1
    for name in CHEATS.values():
        assert _rows(hostile, name) == expected, name


@pytest.mark.slow
def test_breakers_end_as_status_rows_with_their_reason(runs):
    _, hostile = runs
    for spec, (name, status, fragment) in BREAKERS.items():
        rows = [r for r in hostile.runs if r["detector"] == name and r["level"] == "own"]
        assert len(rows) == 1, spec
        assert rows[0]["status"] == status, (spec, rows[0]["reason"])
        assert fragment in rows[0]["reason"], (spec, rows[0]["reason"])


def test_where_records_cannot_be_sealed_a_detector_writing_into_them_is_caught(
    suite_path, monkeypatch
):
    # A named block, reopened by the writer: found by the check after its run, put back
    # before the next contestant reads it.
    from fdi_bench.sandbox import transport

    monkeypatch.setattr(transport, "SEAL_RECORDS", False)
    monkeypatch.syspath_prepend(str(HOSTILE))
    suite = load_suite(suite_path)
    specs = ["writers:ReopensTheBlock", "diff-residual"]
    res = run_suite(suite, detectors=specs, timeout=2.0, progress=False, checks=False)
    (row,) = [r for r in res.runs if r["detector"] == "writes-reopened" and r["level"] == "own"]
    assert row["status"] == "error" and "wrote into the shared" in row["reason"]
    honest = run_suite(suite, detectors=["diff-residual"], timeout=2.0, progress=False)
    assert _rows(res, "diff-residual") == _rows(honest, "diff-residual")


def test_a_kernel_compiling_past_a_short_limit_is_given_the_compile_allowance(
    suite_path, monkeypatch
):
    # A first run that compiles (not cached, the compile held 1.5 s on any machine) outlasts
    # a 0.5 s limit: announced, it gets the compile allowance and the detector is scored;
    # silenced, it times out.
    from fdi_bench.sandbox import client

    monkeypatch.syspath_prepend(str(HOSTILE))
    suite = load_suite(suite_path)
    before = client.compile_seconds()
    specs = ["compiles:CompilesOnFirstRun", "compiles:CompilesUnannounced"]
    res = run_suite(suite, detectors=specs, timeout=0.5, progress=False, checks=False, jobs=1)
    rows = {}
    for r in res.runs:
        rows.setdefault(r["detector"], []).append((r["status"], r["reason"]))
    assert {s for s, _ in rows["compiles"]} == {"ok"}, rows["compiles"]
    assert {s for s, _ in rows["compiles-unannounced"]} == {"timeout"}
    assert "0.5 s limit" in rows["compiles-unannounced"][0][1]
    assert "as it compiled" not in rows["compiles-unannounced"][0][1]  # no allowance
    # The harness heard the announced compile (and only while it held the request).
    assert client.compile_seconds() - before >= 1.5


def test_a_contestant_that_only_says_it_compiles_gets_the_compile_allowance_and_no_more(
    suite_path, monkeypatch
):
    from fdi_bench.sandbox import client

    monkeypatch.setattr(client, "COMPILE_ALLOWANCE", 3.0)
    monkeypatch.syspath_prepend(str(HOSTILE))
    spawned = []
    real_spawn = client.Sandbox._spawn

    def spawn(self):
        spawned.append(self.target)
        return real_spawn(self)

    monkeypatch.setattr(client.Sandbox, "_spawn", spawn)
    res = run_suite(load_suite(suite_path), detectors=["compiles:FakesCompiling"],
                    timeout=0.5, progress=False, checks=False, jobs=1)  # fmt: skip
    rows = [r for r in res.runs if r["detector"] == "fakes-compiling"]
    assert rows and {r["status"] for r in rows} == {"timeout"}, rows[0]["reason"]
    # One allowance (+3 s, not one per notice: it sent 50), on the check record, where it
    # hung first; its process is not started again for the suite's records.
    for r in rows:
        assert "+3 s as it compiled" in r["reason"] and "check record" in r["reason"], r
    assert spawned.count("compiles:FakesCompiling") == 1, spawned


def test_the_sealed_record_writer_corrupts_a_memory_file_that_is_not_sealed(monkeypatch):
    # Its routes work where the kernel does not refuse them: on a memory file named like
    # a record, mapped as the measurements' time base and sealed against all but writes
    # (a truncated one would crash this process on the next read), it zeroes the time.
    import fcntl
    import mmap
    import os

    from fdi_bench.detect.measurements import Measurements
    from fdi_bench.plants.helicopter.model import PlantParams

    monkeypatch.syspath_prepend(str(HOSTILE))
    from writers import WritesTheSealedRecord

    n = 4096
    fd = os.memfd_create("fdi-bench-record", os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING)
    try:
        os.posix_fallocate(fd, 0, n * 8)
        with mmap.mmap(fd, n * 8) as w:
            np.ndarray(n, np.float64, buffer=w)[:] = np.arange(1, n + 1) * 1e-3
        fcntl.fcntl(fd, fcntl.F_ADD_SEALS, fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_GROW)
        buf = mmap.mmap(fd, n * 8, flags=mmap.MAP_SHARED, prot=mmap.PROT_READ)
        t = np.ndarray(n, np.float64, buffer=buf)
        meas = Measurements(t=t, angles=np.zeros((n, 3)), inputs=np.zeros((n, 2)), dt=1e-3,
                            model=PlantParams())  # fmt: skip
        WritesTheSealedRecord().run(meas)
        assert t[0] == 0.0  # written through one of its routes
    finally:
        os.close(fd)


def _reopened_refuses_writes(fd: int, size: int) -> None:
    """Reopen a sealed memory file through /proc (allowed) and check that writing to it,
    mapping it writable, truncating it and punching a hole in it are refused."""
    import ctypes
    import mmap
    import os

    libc = ctypes.CDLL(None, use_errno=True)
    again = os.open(f"/proc/self/fd/{fd}", os.O_RDWR)
    try:
        with pytest.raises(PermissionError):
            os.pwrite(again, bytes(8), 0)
        with pytest.raises(PermissionError):
            mmap.mmap(again, size)
        with pytest.raises(PermissionError):
            os.ftruncate(again, 0)
        assert libc.fallocate(again, 3, ctypes.c_long(0), ctypes.c_long(4096)) != 0  # punch
    finally:
        os.close(again)


def test_a_sealed_record_refuses_every_write_and_holds_the_arrays():
    import fcntl
    import os

    from fdi_bench.plants.helicopter.model import PlantParams
    from fdi_bench.sandbox import transport

    if not transport.SEAL_RECORDS:
        pytest.fail("records should be sealed on Linux")
    n = 3000
    rng = np.random.default_rng(1)
    t, angles, inputs = np.arange(n) * 1e-3, rng.normal(size=(n, 3)), rng.normal(size=(n, 2))
    with transport.SharedRecord(t, angles, inputs, None, 1e-3, PlantParams(), reuse=False) as rec:
        assert rec._shm is None and rec.fd >= 0
        assert fcntl.fcntl(rec.fd, fcntl.F_GET_SEALS) & fcntl.F_SEAL_WRITE
        _reopened_refuses_writes(rec.fd, rec.descriptor["size"])
        desc = {**rec.descriptor, "fd": os.dup(rec.fd)}  # as the contestant receives it
        got = transport._attach_arrays(desc)
        np.testing.assert_array_equal(got["t"], t)
        np.testing.assert_array_equal(got["angles"], angles)
        np.testing.assert_array_equal(got["inputs"], inputs)
        assert not got["angles"].flags.writeable
        assert rec.intact()
        del got
    assert rec.fd == -1


def test_a_record_buffer_is_written_here_only_and_read_by_contestants_record_after_record(
    monkeypatch,
):
    import ctypes
    import os

    from fdi_bench.plants.helicopter.model import PlantParams
    from fdi_bench.sandbox import transport

    if not transport.REUSE_RECORDS:
        pytest.fail("records should go into kept buffers on Linux 5.1 and later")
    # This process's buffers and a contestant's mappings as they are at the start of a
    # run, whatever the tests before this one left.
    monkeypatch.setattr(transport, "_BUFFERS", [])
    monkeypatch.setattr(transport, "_MAPPED", {})
    rng = np.random.default_rng(2)
    n = 2000

    def record(seed):
        r = np.random.default_rng(seed)
        arrays = (np.arange(n) * 1e-3, r.normal(size=(n, 3)), r.normal(size=(n, 2)))
        return arrays, transport.SharedRecord(*arrays, None, 1e-3, PlantParams())

    libc = ctypes.CDLL(None, use_errno=True)
    (t, angles, inputs), rec = record(3)
    with rec:
        buf = rec._buffer
        assert buf is not None and rec.fd == -1
        _reopened_refuses_writes(buf.fd, buf.size)
        token = 10**9  # a contestant process that has not mapped it yet
        assert rec.handle_for(token) == buf.fd
        desc = {**rec.request(True), "fd": os.dup(buf.fd)}  # as the contestant gets it
        rec.handed(token)
        assert rec.handle_for(token) == -1  # it keeps its mapping: no descriptor again
        got = transport._attach_arrays(desc)
        np.testing.assert_array_equal(got["angles"], angles)
        assert not got["angles"].flags.writeable
        view = got["inputs"]
        addr = view.__array_interface__["data"][0]
        assert libc.mprotect(ctypes.c_void_p(addr & ~4095), ctypes.c_size_t(4096), 3) != 0
        assert rec.intact()
    (t2, angles2, inputs2), rec2 = record(4)
    with rec2:
        assert rec2._buffer is buf  # the same memory, the next record in it
        desc2 = rec2.request(rec2.handle_for(token) >= 0)
        assert "fd" not in desc2
        got2 = transport._attach_arrays(desc2)  # through the mapping kept
        np.testing.assert_array_equal(got2["angles"], angles2)
        np.testing.assert_array_equal(got2["inputs"], inputs2)
    # A buffer the harness dropped is unmapped by the contestant with its next request.
    big = transport.SharedRecord(np.zeros(4 * n * 100), rng.normal(size=(4 * n * 100, 3)),
                                 np.zeros((4 * n * 100, 2)), None, 1e-3,
                                 PlantParams())  # fmt: skip
    with big:
        assert big._buffer is not buf and buf.fd == -1  # too small: dropped
        transport._attach_arrays({**big.request(True), "fd": os.dup(big._buffer.fd)})
        assert buf.id not in transport._MAPPED and big._buffer.id in transport._MAPPED
    del got, got2, view
    for b in transport._BUFFERS:
        b.close()


def test_a_contestant_writes_its_scores_into_a_block_with_no_name():
    # On Linux the block is a memory file with no name: nothing in /dev/shm for another
    # contestant to find, and the descriptor sent is not kept beside the mapping.
    from fdi_bench import get_detector
    from fdi_bench.detect.checks import check_trace
    from fdi_bench.sandbox import client, transport

    cls = type(get_detector("diff-residual"))
    box = client.Sandbox(f"{cls.__module__}:{cls.__qualname__}", {})
    try:
        with transport.SharedRecord.of_trace(check_trace(False)) as rec:
            scores, _, _ = box.run(rec)
            again, _, _ = box.run(rec)  # the same block, reused
        assert np.array_equal(scores, again) and np.isfinite(scores).all()
        assert box._out is not None and box._out.fd == -1
        assert "name" not in box._out.descriptor and "fd" not in box._out.descriptor
    finally:
        box.close()


@pytest.mark.slow
def test_the_honest_records_are_bit_identical_with_the_hostile_ones_beside_them(runs):
    honest, hostile = runs
    for name in ("diff-residual", "oracle", "no-alarm"):
        assert _rows(hostile, name) == _rows(honest, name), name
    assert hostile.thresholds[0] == honest.thresholds[0]
    assert hostile.closed_loop == honest.closed_loop


@pytest.mark.slow
def test_cli_json_stdout_is_only_json_and_the_run_ends_despite_threads(suite_path, tmp_path):
    env_path = f"{HOSTILE}"
    specs = (
        "diff-residual,breakers:Prints,breakers:LeavesAThread,breakers:CallsSysExit,"
        "breakers:CallsOsExit"
    )
    cmd = [
        sys.executable,
        "-c",
        f"import sys; sys.path.insert(0, {env_path!r}); from fdi_bench.cli import main; "
        "sys.exit(main())",
        "run",
        str(suite_path),
        "--detectors",
        specs,
        "--out",
        str(tmp_path / "out"),
        "--jobs",
        "2",
        "--no-figures",
        "--no-progress",
        "--format",
        "json",
        "--timeout",
        "5",
    ]
    # The timeout only guards against a hang: a run kept alive by the thread never ends.
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    rows = json.loads(out.stdout)["leaderboard"]  # nothing but the JSON on stdout
    status = {r["detector"]: r["status"] for r in rows}
    assert status["prints"].startswith("ok") and status["leaves-thread"].startswith("ok")
    assert status["sys-exit"].startswith("exited")
    assert status["os-exit"].startswith("crashed")  # in a pool worker's contestant process
    assert status["diff-residual"] == "ok"
    assert "hostile" in out.stderr  # the prints went to stderr


def test_a_contestant_that_dies_mid_record_fails_its_fit_and_is_not_restarted_fresh(
    suite_path, monkeypatch
):
    """A long calibration run is scored in pieces; a process that dies between them is not
    silently replaced by a fresh one (whose state would not be the record's)."""
    import dataclasses

    from fdi_bench.bench import tasks

    monkeypatch.syspath_prepend(str(HOSTILE))
    monkeypatch.setattr(tasks, "FIT_PIECE", 10.0)
    suite = dataclasses.replace(
        load_suite(suite_path), evaluators=("far[per_hour=100]",), calibration_duration=30.0
    )
    dets = ["diff-residual", "breakers:DiesMidRecord"]
    checked = run_suite(suite, detectors=dets, timeout=5.0, progress=False)
    rows = {r["detector"]: r for r in checked.runs if r["level"] == "own"}
    assert "conformance checks" in rows["dies-mid-record"]["reason"]  # caught up front
    res = run_suite(suite, detectors=dets, timeout=5.0, progress=False, checks=False)
    rows = {r["detector"]: r for r in res.runs if r["level"] == "own"}
    dead = rows["dies-mid-record + far[per_hour=100]"]
    assert dead["status"] == "crashed" and "evaluator's fit" in dead["reason"]
    assert rows["dies-mid-record"]["status"] == "ok"  # whole records: the decision rule
    honest = rows["diff-residual + far[per_hour=100]"]
    assert honest["status"] == "ok"
    assert honest["evaluator_calibration_hours"] == pytest.approx((30.0 - 8.0) / 3600)


def test_a_contestants_values_leave_the_block_whole_with_the_first_non_finite_row():
    from fdi_bench.sandbox.client import _unpack

    rng = np.random.default_rng(0)
    v = rng.normal(size=(50, 5))
    v[9, 0], v[7, 1], v[3, 4] = np.inf, np.nan, np.nan  # an estimate may be NaN
    first, rest = np.empty((50, 2)), np.empty((3, 50))
    assert _unpack(v, first, rest) == 7
    np.testing.assert_array_equal(first, v[:, :2])
    np.testing.assert_array_equal(rest, v[:, 2:].T)
    assert first.flags.c_contiguous and rest[0].flags.c_contiguous
    only, none = np.empty((4, 2)), np.empty((0, 4))
    assert _unpack(np.ones((4, 2)), only, none) == -1 and np.array_equal(only, np.ones((4, 2)))


def test_a_shared_record_is_intact_bit_for_bit_and_restored_after_any_change(monkeypatch):
    # Where a record cannot be sealed it is a named block, checked after each request.
    from fdi_bench.plants.helicopter.model import PlantParams
    from fdi_bench.sandbox import transport
    from fdi_bench.sandbox.transport import SharedRecord

    monkeypatch.setattr(transport, "SEAL_RECORDS", False)

    n = 1000
    angles = np.zeros((n, 3))
    angles[5, 1] = np.nan  # a NaN equals itself here (np.array_equal would say tampered)
    with SharedRecord(np.arange(n) * 0.01, angles, np.ones((n, 2)), None, 0.01,
                      PlantParams()) as rec:  # fmt: skip
        assert rec.intact()
        for name, i, value in (("angles", 3 * n - 1, 1e-300), ("angles", 0, -0.0),
                               ("inputs", 2 * n - 1, np.nextafter(1.0, 2.0))):  # fmt: skip
            names = [nm for nm, _, _ in rec._layout]
            views = (v for v, _ in rec._views(rec._shm.buf))
            view = dict(zip(names, views, strict=True))[name]
            view.reshape(-1)[i] = value  # one value, the last or the sign of a zero
            del view
            assert not rec.intact()  # found, and put back
            assert rec.intact()


def test_where_memory_files_are_refused_records_fall_back_to_named_blocks(monkeypatch):
    # A container's syscall filter may refuse memfd_create or the seals: the probe says so
    # and the records are named blocks, checked after each request.
    import fcntl
    import os

    from fdi_bench.sandbox import transport

    assert transport._sealing_works()  # on this Linux

    def refused(*a, **k):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "memfd_create", refused)
    assert not transport._sealing_works()
    monkeypatch.undo()
    real = fcntl.fcntl
    monkeypatch.setattr(
        fcntl,
        "fcntl",
        lambda fd, cmd, *a: refused() if cmd == fcntl.F_ADD_SEALS else real(fd, cmd, *a),
    )
    assert not transport._sealing_works()


# spec -> (row name, a fragment of the reason): a malformed reply ends that contestant
# with status ``protocol``, never the run.
PROTOCOL = {
    "protocol:SendsDeepJSON": ("deep-json", "nested deeper than 16 levels"),
    "protocol:SendsAList": ("list-reply", "a JSON list, not an object"),
    "protocol:SendsGarbage": ("garbage-reply", "unreadable reply"),
    "protocol:SendsTwoMiB": ("huge-reply", "a reply over 1 MiB"),
    "protocol:SendsAShapeOfNoInts": ("int-shape", "a shape that is not two integers: 5"),
    "protocol:SendsNothingKnown": ("empty-reply", "neither a result nor a status"),
}


@pytest.mark.parametrize("jobs", [1, 2])  # in this process, and in the workers
@pytest.mark.slow
def test_a_malformed_reply_ends_its_contestant_as_protocol_and_never_the_run(
    suite_path, monkeypatch, jobs
):
    monkeypatch.syspath_prepend(str(HOSTILE))
    suite = load_suite(suite_path)
    honest = run_suite(suite, detectors=["diff-residual"], progress=False, jobs=jobs)
    specs = ["diff-residual", *PROTOCOL, "protocol:LiesAboutItsShape"]
    hostile = run_suite(suite, detectors=specs, progress=False, jobs=jobs)
    for spec, (name, fragment) in PROTOCOL.items():
        rows = [r for r in hostile.runs if r["detector"] == name]
        assert rows and {r["status"] for r in rows} == {"protocol"}, (spec, rows[0]["reason"])
        assert fragment in rows[0]["reason"], rows[0]["reason"]
    # An array subclass that says it holds every row but holds one: its real shape counts.
    liar = [r for r in hostile.runs if r["detector"] == "shape-liar"]
    assert liar and {r["status"] for r in liar} == {"wrong-shape"}, liar[0]["reason"]
    assert "(1, 2)" in liar[0]["reason"]
    for name in ("diff-residual", "oracle", "no-alarm"):
        assert _rows(hostile, name) == _rows(honest, name), name


def test_a_plug_ins_process_compiles_none_of_the_packages_kernels(
    suite_path, tmp_path, monkeypatch
):
    """A plug-in's process points numba at a cache of its own: the package's kernels it
    runs (the plant's closed loop for the check record, the residual it subclasses) must
    be bound to the package's cache before that, and load from it, not compile anew in
    every such process (84 s a run on this machine when the closed loop did)."""
    from fdi_bench.sandbox import client

    (tmp_path / "plain_plugin_for_cache.py").write_text(
        "from fdi_bench.detectors.diff_residual import DiffResidual\n\n\n"
        "class Plain(DiffResidual):\n    name = 'plain-plugin'\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    suite = load_suite(suite_path)
    run_suite(suite, detectors=["diff-residual"], progress=False, jobs=1)  # package cache
    before = client.compile_seconds()
    res = run_suite(suite, detectors=["plain_plugin_for_cache:Plain"], progress=False, jobs=1)
    rows = [r for r in res.runs if r["detector"] == "plain-plugin"]
    assert rows and {r["status"] for r in rows} == {"ok"}, rows[0]["reason"]
    assert client.compile_seconds() == before


def test_the_compile_allowance_is_a_budget_a_contestant_spends_not_one_per_record(
    suite_path, monkeypatch
):
    from fdi_bench.sandbox import client

    monkeypatch.setattr(client, "COMPILE_ALLOWANCE", 3.0)
    monkeypatch.setattr(client, "COMPILE_BUDGET", 2.5)
    monkeypatch.syspath_prepend(str(HOSTILE))
    res = run_suite(load_suite(suite_path), detectors=["protocol:SaysItCompilesEachRecord"],
                    timeout=0.5, progress=False, checks=False, jobs=1)  # fmt: skip
    # Its first record (calibration) takes 1 s, 0.5 s past the 0.5 s limit: allowed, at
    # least 0.5 s of its 2.5 s budget spent; its next (evaluation) never answers, and is
    # allowed what is left of the budget (at most 2 s, not the 2.5 s a fresh one gives).
    rows = [r for r in res.runs if r["detector"] == "compiles-each-record"]
    assert rows and {r["status"] for r in rows} == {"timeout"}, rows[0]["reason"]
    allowed = re.search(r"\(\+([0-9.]+) s as it compiled\)", rows[0]["reason"])
    assert allowed, rows[0]["reason"]
    assert 0 < float(allowed[1]) <= 2.0, rows[0]["reason"]


def test_a_reply_the_harness_cannot_read_is_protocol_and_ends_only_its_process():
    from fdi_bench.sandbox import client
    from fdi_bench.sandbox.entrants import DetectorFailure

    class Box:
        discarded = False

        def discard(self):
            self.discarded = True

        @client._replies_checked
        def run(self, header):
            return header["shape"][0] + 1  # as a reader of a reply would

    box = Box()
    assert box.run({"shape": [1, 2]}) == 2
    for header in ({"shape": "x"}, {"shape": {}}, {}):
        with pytest.raises(DetectorFailure) as failed:
            box.run(header)
        assert failed.value.status == "protocol" and box.discarded, header


def test_the_command_says_once_that_kernels_compile(capsys, monkeypatch):
    from fdi_bench.sandbox import client

    monkeypatch.setattr(client, "_COMPILED", [False, 0.0])
    client._compiling_noticed("fdi_bench.detectors.sm_uio:SlidingModeUIO")
    client._compiling_noticed("fdi_bench.detectors.kalman:Kalman")
    err = capsys.readouterr().err
    assert err.count("compiling numba kernels") == 1 and "SlidingModeUIO first" in err
