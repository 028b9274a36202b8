"""How child processes start: they run fdi-bench code only (the user's script is never run
again in them), and a pool worker starts its contestants from the run's fork server."""

import os
import subprocess
import sys

import pytest

SCRIPT = """
from fdi_bench import load_suite, run_suite
print("body")
res = run_suite(load_suite({suite!r}), detectors=["diff-residual"], progress=False)
print(sorted({{(r["detector"], r["status"]) for r in res.runs}}))
"""

SCEN = """
duration = 12.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.7
start = 9.0
"""

SUITE = """
seeds = 1
calibration_seeds = 1
settling = 5.0
transition = 1.0

[[cases]]
scenario = "back.toml"
"""


@pytest.mark.slow
def test_a_script_without_main_guard_or_from_stdin_runs_once(tmp_path):
    (tmp_path / "back.toml").write_text(SCEN)
    (tmp_path / "suite.toml").write_text(SUITE)
    code = SCRIPT.format(suite=str(tmp_path / "suite.toml"))
    (tmp_path / "script.py").write_text(code)
    expected = "[('diff-residual', 'ok'), ('no-alarm', 'ok'), ('oracle', 'ok')]"
    for cmd, stdin in (
        ([sys.executable, str(tmp_path / "script.py")], None),
        ([sys.executable, "-"], code),
    ):
        out = subprocess.run(cmd, input=stdin, capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr[-2000:]
        assert out.stdout.splitlines() == ["body", expected], (cmd, out.stdout)
        assert "Traceback" not in out.stderr


def _contestant_in_a_worker():
    """In a pool worker: start a detector's contestant process, score the check record,
    and say which process forked it and whether this worker booted a fork server."""
    from multiprocessing import forkserver

    from fdi_bench.detect.checks import check_trace
    from fdi_bench.sandbox.client import Sandbox
    from fdi_bench.sandbox.transport import SharedRecord

    box = Sandbox("fdi_bench.detectors.diff_residual:DiffResidual", {})
    try:
        with SharedRecord.of_trace(check_trace(False)) as record:
            scores, _, _ = box.run(record)
        with open(f"/proc/{box._proc.pid}/stat") as f:
            forked_by = int(f.read().rsplit(")", 1)[1].split()[1])
    finally:
        box.close()
    return forked_by, os.getppid(), forkserver._forkserver._forkserver_pid, scores.shape


def test_a_pool_worker_starts_its_contestants_from_the_fork_server_it_came_from():
    from concurrent.futures import ProcessPoolExecutor

    from fdi_bench.processes import context, environment
    from fdi_bench.scale.executors import worker_start

    with ProcessPoolExecutor(
        1, mp_context=context(), initializer=worker_start, initargs=(environment(),)
    ) as pool:
        forked_by, worker_parent, own_server, shape = pool.submit(_contestant_in_a_worker).result()
    assert own_server is None  # the worker booted no fork server of its own
    assert forked_by == worker_parent  # the one that forked the worker forked its contestant
    assert shape[1] == 2  # and the contestant works: scores of the check record


def test_a_process_that_booted_its_own_fork_server_keeps_its_check():
    from multiprocessing import forkserver

    from fdi_bench.processes import share_fork_server, start_fork_server

    start_fork_server()
    before = forkserver.ensure_running
    assert share_fork_server() is False  # this process started it: nothing inherited
    assert forkserver.ensure_running is before


DIFF_RESIDUAL = "fdi_bench.detectors.diff_residual:DiffResidual"


def _begun_in_this_worker(barrier, key: str):
    """In a pool worker (one per call, held by ``barrier``): whether the contestant of
    ``key`` had a process before this task ran it, and whether its first run used it."""
    from fdi_bench.detect.checks import check_trace
    from fdi_bench.sandbox.client import _SANDBOXES, sandbox_for
    from fdi_bench.sandbox.entrants import Contestant
    from fdi_bench.sandbox.transport import SharedRecord

    barrier.wait(60)  # the other call is in the other worker
    box = _SANDBOXES.get((os.getpid(), key))
    begun = None if box is None or box._proc is None else box._proc.pid
    pending = box is not None and box._pending is not None
    with SharedRecord.of_trace(check_trace(False)) as record:
        scores, _, _ = sandbox_for(Contestant("d", DIFF_RESIDUAL, ())).run(record)
    return os.getpid(), begun, pending, box._proc.pid, scores.shape


def test_a_started_pool_begins_the_given_contestants_in_every_worker_before_any_task():
    from multiprocessing import Manager

    from fdi_bench.bench.worker import run_task
    from fdi_bench.sandbox.entrants import Contestant
    from fdi_bench.scale.executors import Executor

    c = Contestant("diff-residual", DIFF_RESIDUAL, ())
    with Manager() as manager, Executor(run_task, 2) as ex:
        ex.start([c])
        barrier = manager.Barrier(2)
        futures = [ex._pool.submit(_begun_in_this_worker, barrier, c.key) for _ in range(2)]
        got = [f.result(120) for f in futures]
    assert len({pid for pid, *_ in got}) == 2  # both workers
    for _, begun, pending, ran_in, shape in got:
        assert begun is not None and pending  # begun at the worker's start, not yet read
        assert ran_in == begun and shape[1] == 2  # the first run is in that process


def test_the_harness_begins_only_the_packages_own_detectors_in_the_workers(monkeypatch):
    from pathlib import Path

    from fdi_bench.bench import contestants
    from fdi_bench.bench.suite import load_suite

    hostile = Path(__file__).parent / "hostile_detectors"
    monkeypatch.syspath_prepend(str(hostile))
    begun = []
    suite = load_suite("paper")
    specs = ["diff-residual", "writers:WritesTheSealedRecord"]
    dets = contestants.resolve_detectors(suite, specs, None, begin=begun.extend)
    try:
        assert [d.display_name for d in dets] == ["diff-residual", "writes-sealed"]
        assert [c.target for c in begun] == [DIFF_RESIDUAL]  # a plug-in waits for its checks
    finally:
        from fdi_bench.sandbox.client import close_all

        close_all()


def test_the_workers_begin_the_detectors_early_only_when_no_evaluation_can_be_read(
    tmp_path, monkeypatch
):
    from fdi_bench import load_suite, run_suite
    from fdi_bench.scale.executors import Executor

    (tmp_path / "back.toml").write_text(SCEN)
    (tmp_path / "suite.toml").write_text(SUITE)
    begun = []
    real = Executor.start
    monkeypatch.setattr(Executor, "start", lambda self, cs=(): begun.append(cs) or real(self, cs))

    def run(**kw):
        begun.clear()
        run_suite(load_suite(tmp_path / "suite.toml"), detectors=["diff-residual"], jobs=2,
                  progress=False, cache_dir=tmp_path / "store", **kw)  # fmt: skip
        return [[c.target for c in cs] for cs in begun]

    assert run() == [[DIFF_RESIDUAL]]  # an empty store: every record is computed
    assert run() == []  # a rerun may need no detector at all
    assert run(cache=False) == [[DIFF_RESIDUAL]]  # the store is not read
