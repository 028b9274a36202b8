"""How child processes start: they run fdi-bench code only (the user's script is never run
again in them), and a pool worker starts its contestants from the run's fork server."""

import os
import subprocess
import sys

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

    from fdi_bench.bench.sandbox import Sandbox, SharedRecord
    from fdi_bench.detect.checks import check_trace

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

    from fdi_bench.scale.executors import worker_start
    from fdi_bench.scale.processes import context, environment

    with ProcessPoolExecutor(
        1, mp_context=context(), initializer=worker_start, initargs=(environment(),)
    ) as pool:
        forked_by, worker_parent, own_server, shape = pool.submit(_contestant_in_a_worker).result()
    assert own_server is None  # the worker booted no fork server of its own
    assert forked_by == worker_parent  # the one that forked the worker forked its contestant
    assert shape[1] == 2  # and the contestant works: scores of the check record


def test_a_process_that_booted_its_own_fork_server_keeps_its_check():
    from multiprocessing import forkserver

    from fdi_bench.scale.processes import share_fork_server, start_fork_server

    start_fork_server()
    before = forkserver.ensure_running
    assert share_fork_server() is False  # this process started it: nothing inherited
    assert forkserver.ensure_running is before
