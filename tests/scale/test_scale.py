"""Parallel and distributed runs give the same records; interrupted runs resume exactly."""

import json
import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import load_suite
from fdi_bench.bench.tasks import TIMING_FIELDS
from fdi_bench.scale.store import RecordStore

SCEN = """
duration = 25.0
sample_period = 1e-3
{extra}
"""

SUITE = """
description = "scale test suite"
seeds = {seeds}
calibration_seeds = 1
settling = 10.0
transition = 1.0
detectors = ["diff-residual", "sm-uio[mu_F=0.2]"]

[[cases]]
scenario = "back.toml"

[[cases]]
scenario = "front.toml"
"""


def _write_suite(d, seeds=2):
    (d / "back.toml").write_text(
        SCEN.format(extra='[[faults]]\nmotor = "back"\ngamma = 0.7\nstart = 15.0')
    )
    (d / "front.toml").write_text(
        SCEN.format(extra='[[faults]]\nmotor = "front"\ngamma = 0.75\nstart = 12.0')
    )
    (d / "suite.toml").write_text(SUITE.format(seeds=seeds))
    return d / "suite.toml"


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]


def _same(a, b):
    assert json.dumps(_strip(a.runs), sort_keys=True) == json.dumps(_strip(b.runs), sort_keys=True)
    assert json.dumps(a.events, sort_keys=True) == json.dumps(b.events, sort_keys=True)
    assert json.dumps(a.closed_loop, sort_keys=True) == json.dumps(b.closed_loop, sort_keys=True)
    assert a.thresholds == b.thresholds


@pytest.fixture(scope="module")
def suite_path(tmp_path_factory):
    return _write_suite(tmp_path_factory.mktemp("scale"))


@pytest.fixture(scope="module")
def serial(suite_path):
    return run_suite(load_suite(suite_path), jobs=1, progress=False)


def test_two_jobs_give_the_serial_records(suite_path, serial, tmp_path):
    parallel = run_suite(load_suite(suite_path), jobs=2, out=str(tmp_path), progress=False)
    _same(serial, parallel)


@pytest.mark.slow
def test_two_jobs_give_the_serial_leaderboard_files_row_order_included(
    suite_path, serial, tmp_path
):
    """The tables, CSV and JSON of a run on two jobs equal those of a serial run once the
    timing fields are set aside; and the timings cannot decide an order: with every
    us/sample drawn at random, the ranks stay (ties go to stated metrics, then names)."""
    import random

    from fdi_bench.report.text import format_table

    parallel = run_suite(load_suite(suite_path), jobs=2, out=str(tmp_path), progress=False)
    rng = random.Random(4)
    for res in (serial, parallel):
        for r in res.runs:
            r["us_per_sample"] = rng.uniform(0.01, 10.0)
            if r.get("evaluator_us_per_sample") is not None:
                r["evaluator_us_per_sample"] = rng.uniform(0.01, 10.0)
        res.memo.clear()

    def untimed(res, fmt):
        text = format_table(res, fmt)
        if fmt == "csv":
            import io

            import pandas as pd

            df = pd.read_csv(io.StringIO(text))
            timed = [c for c in ("us_per_sample", "evaluator_us_per_sample") if c in df]
            return df.drop(columns=timed).to_csv(index=False)
        data = json.loads(text)
        for table in ("leaderboard", "leaderboard_own_level", "headline", "headline_own_level"):
            for row in data[table]:
                row.pop("us_per_sample", None)
                row.pop("evaluator_us_per_sample", None)
        return json.dumps({k: data[k] for k in ("leaderboard", "leaderboard_own_level",
                                                 "headline", "headline_own_level")})  # fmt: skip

    for fmt in ("csv", "json"):
        assert untimed(serial, fmt) == untimed(parallel, fmt), fmt
    ranks = json.loads(format_table(serial, "json"))["headline"]
    assert [r["rank"] for r in ranks if r["rank"] is not None] == [1, 2]


@pytest.mark.slow
def test_dask_local_cluster_gives_the_serial_records(suite_path, serial, tmp_path):
    from dask.distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        remote = run_suite(
            load_suite(suite_path),
            dask=cluster.scheduler_address,
            out=str(tmp_path),
            progress=False,
        )
    _same(serial, remote)


@pytest.mark.slow
def test_second_run_on_the_same_folder_computes_nothing(suite_path, serial, tmp_path):
    first = run_suite(load_suite(suite_path), out=str(tmp_path), progress=False)
    again = run_suite(load_suite(suite_path), out=str(tmp_path), progress=False)
    assert first.meta["records_computed"] > 0
    assert again.meta["records_computed"] == 0
    assert again.meta["records_cached"] == first.meta["records_computed"]
    _same(first, again)
    forced = run_suite(load_suite(suite_path), out=str(tmp_path), cache=False, progress=False)
    assert forced.meta["records_computed"] == first.meta["records_computed"]


@pytest.mark.slow
def test_changing_one_scenario_field_reruns_only_its_records(tmp_path):
    path = _write_suite(tmp_path)
    run_suite(load_suite(path), out=str(tmp_path / "res"), progress=False)
    text = (tmp_path / "front.toml").read_text().replace("gamma = 0.75", "gamma = 0.8")
    (tmp_path / "front.toml").write_text(text)
    again = run_suite(load_suite(path), out=str(tmp_path / "res"), progress=False)
    # front: 2 seeds x (2 detectors + 2 references) x 2 levels (own, the false-alarm
    # budget); its fault-free calibration is unchanged.
    assert again.meta["records_computed"] == 2 * 4 * 2
    front = [r for r in again.runs if r["case"] == "front"]
    assert front and all(r["scenario"] == "front" for r in front)


@pytest.mark.slow
def test_run_killed_part_way_resumes_with_exactly_the_expected_records(tmp_path):
    path = _write_suite(tmp_path, seeds=6)
    out = tmp_path / "res"
    cmd = [
        sys.executable,
        "-m",
        "fdi_bench.cli",
        "run",
        str(path),
        "--out",
        str(out),
        "--cache-dir",
        str(out / "cache"),
        "--jobs",
        "1",
        "--no-figures",
        "--no-progress",
        "--format",
        "csv",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    evals = out / "cache" / "eval"
    deadline = time.time() + 120
    while time.time() < deadline:
        if evals.is_dir() and len(list(evals.glob("*.json"))) >= 8:
            break
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be interrupted"
    children = psutil.Process(proc.pid).children(recursive=True)  # fork server, contestants
    assert children
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    _, alive = psutil.wait_procs(children, timeout=15)
    assert not alive, f"{len(alive)} child processes outlived the killed run"
    done = list(evals.glob("*.json"))
    store = RecordStore(out / "cache")
    for f in done:  # every record on disk is complete and passes its checksum
        assert store.load("eval", f.stem) is not None, f
    assert not store.corrupt
    total = 2 * 6 * 4 * 2  # cases x seeds x (detectors + references) x levels
    assert 8 <= len(done) < total
    resumed = run_suite(load_suite(path), out=str(out), progress=False)
    # Calibration had finished before the kill; only the missing evaluations are computed.
    assert resumed.meta["records_computed"] == total - len(done)
    assert len(resumed.runs) == total
    keys = {(r["case"], r["seed"], r["detector"], r["level"]) for r in resumed.runs}
    assert len(keys) == total  # none lost, none twice
    assert not list((out / "cache").rglob(".*.tmp"))
    clean = run_suite(load_suite(path), progress=False)
    _same(clean, resumed)


@pytest.mark.slow
def test_killing_a_parallel_run_ends_its_workers_and_contestants(tmp_path):
    path = _write_suite(tmp_path, seeds=6)
    out = tmp_path / "res"
    cmd = [sys.executable, "-m", "fdi_bench.cli", "run", str(path), "--out", str(out)]
    cmd += ["--cache-dir", str(out / "cache"), "--jobs", "2", "--no-figures", "--no-progress"]
    cmd += ["--format", "csv"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if any((out / "cache" / "eval").glob("*.json")):
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be interrupted"
    children = psutil.Process(proc.pid).children(recursive=True)
    assert len(children) >= 4  # fork servers, 2 workers, their contestant processes
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    _, alive = psutil.wait_procs(children, timeout=15)
    assert not alive, [p.cmdline()[:3] for p in alive]


@pytest.mark.slow
def test_without_dask_nothing_imports_it(suite_path):
    code = (
        "import sys\nfrom fdi_bench.cli import main\n"
        f"main(['run', {str(suite_path)!r}, '--jobs', '1', '--no-figures', '--no-progress',"
        " '--format', 'csv', '--out', sys.argv[1]])\n"
        "print('dask' in sys.modules, 'distributed' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(suite_path.parent / "nodask")],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip().splitlines()[-1] == "False False"


@pytest.mark.slow
def test_a_fresh_process_loads_the_kernels_from_the_disk_cache():
    code = (
        "import fdi_bench\nfrom fdi_bench.plants.helicopter import closed_loop\n"
        "sc = fdi_bench.load_scenario('fault-free').with_changes({'duration': 0.5})\n"
        "fdi_bench.simulate(sc)\n"
        "s = closed_loop.closed_loop.stats\n"
        "print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)  # warm
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    hits, misses = map(int, out.stdout.split())
    assert hits >= 1 and misses == 0
