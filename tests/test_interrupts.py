"""Clean ends at any moment (issue 35, item 8), on a real ``python -m fdi_bench run``.

SIGINT, SIGTERM and SIGHUP end a run while its fork server imports and in the middle of
the run: the status is 128 + the signal's number, one line says it was interrupted, no
traceback, no results folder (nor its temporary one) and, 5 s later, no process of the
run (its session, and the contestants, which have sessions of their own: found by a
mark in their environment). A run that ends normally lets go of the pipes of its
caller at once; an interrupted ``--resume`` leaves its folder marked incomplete until a
rerun completes it; a second run into a folder another run is writing is refused.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from fdi_bench.cli import main

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="reads /proc; a fork server"
)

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

# A drop-in detector that passes the checks (short records) and, on a run's record
# (12,001 samples), says so on stderr and sleeps: the run is then surely in the middle,
# with pool workers and contestant processes running.
SLEEPER = '''
import os
import sys
import time

import numpy as np

from fdi_bench.detect.detector import Detector


class Sleeper(Detector):
    """The inputs as scores, slowly."""

    name = "sleeper"

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return np.array([u[0], u[1]], dtype=float)

    def _run(self, meas):
        if len(meas) > 10_000:
            print("sleeper: asleep", file=sys.stderr, flush=True)
            time.sleep(float(os.environ.get("SLEEPER_SECONDS", "120")))
        return np.column_stack([meas.inputs[:, 0], meas.inputs[:, 1]]).astype(float)
'''

# The same, quick: a drop-in detector in a normal run, as in the run that hung its caller.
PLAIN = (
    SLEEPER.replace("Sleeper", "Plain")
    .replace('"sleeper"', '"plain"')
    .replace("if len(meas) > 10_000:", "if False:")
)

# A drop-in that sleeps where ``NAP`` says: when it is imported (``list``), or on every
# record (``check``), saying so on stderr first.
NAPPER = '''
import os
import sys
import time

import numpy as np

from fdi_bench.detect.detector import Detector


def _nap(where):
    if os.environ.get("NAP") == where:
        print("napper: asleep", file=sys.stderr, flush=True)
        time.sleep(120)


_nap("import")


class Napper(Detector):
    """The inputs as scores, after a nap."""

    name = "napper"

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        _nap("run")
        return np.array([u[0], u[1]], dtype=float)

    def _run(self, meas):
        _nap("run")
        return np.column_stack([meas.inputs[:, 0], meas.inputs[:, 1]]).astype(float)
'''

STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGHUP: 129}
SAID = {
    signal.SIGINT: "fdi-bench: interrupted",
    signal.SIGTERM: "fdi-bench: interrupted (SIGTERM)",
    signal.SIGHUP: "fdi-bench: interrupted (SIGHUP)",
}


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    d = tmp_path_factory.mktemp("interrupts")
    (d / "back.toml").write_text(SCEN)
    (d / "suite.toml").write_text(SUITE)
    (d / "dropins").mkdir()
    (d / "dropins" / "sleeper.py").write_text(SLEEPER)
    (d / "dropins" / "plain.py").write_text(PLAIN)
    (d / "dropins" / "napper.py").write_text(NAPPER)
    (d / "long.toml").write_text("duration = 3000.0\nsample_period = 1e-3\n")
    return d


class Run:
    """``python -m fdi_bench run`` in a session of its own, its output on pipes; the
    processes it starts carry a mark in their environment. ``command`` runs another."""

    def __init__(self, suite: Path, *args: str, cwd: Path | None = None,
                 command: list[str] | None = None, **env: str):  # fmt: skip
        self.mark = f"FDI_BENCH_TEST_RUN={uuid.uuid4().hex}"
        name, value = self.mark.split("=")
        argv = [sys.executable, "-m", "fdi_bench"]
        if command is None:
            argv += ["run", str(suite / "suite.toml"), *args]
            argv += ["--detector-path", str(suite / "dropins"), "--timeout", "60"]
        else:
            argv += command
        self.proc = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,  # its session id is its pid
            cwd=cwd or suite,
            env={**os.environ, **env, name: value, "PYTHONPATH": _repo()},
        )
        self.err = b""
        self.out = b""
        self.exited_at: float | None = None

    def wait_for(self, text: str, limit: float = 120.0) -> None:
        """Read stderr until it shows ``text``."""
        fd, end = self.proc.stderr.fileno(), time.monotonic() + limit
        while text.encode() not in self.err:
            left = end - time.monotonic()
            assert left > 0, f"no {text!r} in {limit:g} s: {self.err.decode()[-2000:]}"
            if select.select([fd], [], [], left)[0]:
                chunk = os.read(fd, 65536)
                assert chunk, f"stderr closed before {text!r}: {self.err.decode()[-2000:]}"
                self.err += chunk

    def wait_for_fork_server(self, limit: float = 60.0) -> None:
        end = time.monotonic() + limit
        while not any("multiprocessing.forkserver" in c for c in alive(self)):
            assert self.proc.poll() is None and time.monotonic() < end, "no fork server"
            time.sleep(0.005)

    def wait_for_handlers(self, limit: float = 60.0) -> None:
        """Until the command catches SIGINT, SIGTERM and SIGHUP (its handlers are in
        place a tenth of a second or so after start; before, Python's default ends it)."""
        want = (
            (1 << (signal.SIGINT - 1)) | (1 << (signal.SIGTERM - 1)) | (1 << (signal.SIGHUP - 1))
        )
        end = time.monotonic() + limit
        while True:
            try:
                with open(f"/proc/{self.proc.pid}/status") as f:
                    caught = next(int(ln.split()[1], 16) for ln in f if ln.startswith("SigCgt"))
            except (OSError, StopIteration):
                caught = 0
            if caught & want == want:
                return
            assert self.proc.poll() is None and time.monotonic() < end, "no handlers"
            time.sleep(0.005)

    def signal(self, signum: int, group: bool) -> None:
        (os.killpg if group else os.kill)(self.proc.pid, signum)

    def finish(self, limit: float = 120.0) -> int:
        """Wait for the command to exit (``exited_at``), then for its pipes to close
        (every process that holds them ended); its exit status."""
        try:
            self.proc.wait(limit)
            self.exited_at = time.monotonic()
            out, err = self.proc.communicate(timeout=limit)
        except subprocess.TimeoutExpired:
            found = alive(self)
            self.kill()
            out, err = self.proc.communicate(timeout=10)
            raise AssertionError(
                f"still running after {limit:g} s: {found}; stderr: "
                f"{(self.err + err).decode(errors='replace')[-3000:]}"
            ) from None
        self.out, self.err = out, self.err + err
        return self.proc.returncode

    def kill(self) -> None:
        """End what is left of the run (a test that failed midway)."""
        for line in alive(self):
            try:
                os.kill(int(line.split(":")[0]), signal.SIGKILL)
            except OSError:
                pass

    @property
    def stderr(self) -> str:
        return self.err.decode(errors="replace")


def _repo() -> str:
    return str(Path(__file__).resolve().parents[1])


def alive(run: Run) -> list[str]:
    """The processes of ``run`` alive now (a zombie is not): those of its session, and
    those whose environment carries its mark (a contestant has a session of its own)."""
    found = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat", "rb") as f:
                fields = f.read().rsplit(b")", 1)[1].split()
            with open(f"/proc/{entry.name}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if fields[0] in (b"Z", b"X"):
            continue
        ours = int(fields[3]) == run.proc.pid
        if not ours:
            try:
                with open(f"/proc/{entry.name}/environ", "rb") as f:
                    ours = run.mark.encode() + b"\0" in f.read()
            except OSError:  # not ours to read: another user's
                pass
        if ours:
            found.append(f"{entry.name}: {cmd[:200]}")
    return found


def left_after(run: Run, seconds: float = 5.0) -> list[str]:
    """The processes of ``run`` still alive ``seconds`` after the command exited."""
    end = run.exited_at + seconds
    while True:
        found = alive(run)
        if not found or time.monotonic() >= end:
            return found
        time.sleep(0.1)


def leftovers(out: Path) -> list[str]:
    """What a run into ``out`` left beside it: the folder, its temporary ones, its lock."""
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(("out", ".out")))


def _check_interrupted(run: Run, signum: int, out: Path) -> None:
    what = f"{signal.Signals(signum).name}: {run.stderr[-3000:]}"
    assert run.proc.returncode == STATUS[signum], what
    assert "Traceback" not in run.stderr, what
    said = [line for line in run.stderr.splitlines() if "interrupted" in line]
    assert said == [SAID[signum]], what
    assert leftovers(out) == [], what  # no folder, no .out.*.partial, no lock
    assert left_after(run) == [], what


# (signal, to the whole process group as a terminal sends it, or to fdi-bench only)
SIGNALS = [(signal.SIGINT, True), (signal.SIGTERM, False), (signal.SIGHUP, True)]


@pytest.mark.slow
def test_a_signal_in_the_first_seconds_ends_the_run_cleanly(suite, tmp_path):
    """At 0.5 s (fdi-bench importing), and as soon as its fork server exists (importing
    the package for some seconds, where Ctrl-C printed a 40-line traceback)."""
    runs = []
    for signum, group in SIGNALS:
        for when in ("0.5 s", "fork server"):
            out = tmp_path / f"{signum.name}-{when[0]}" / "out"
            out.parent.mkdir()
            runs.append((Run(suite, "--out", str(out)), signum, group, when, out))
    start = time.monotonic()
    for run, signum, _, when, _ in runs:
        if when == "0.5 s":  # or later on a loaded machine: once it handles signals
            time.sleep(max(0.0, start + 0.5 - time.monotonic()))
            run.wait_for_handlers()
            run.signal(signum, group=False)
    for run, signum, group, when, _ in runs:
        if when == "fork server":
            run.wait_for_fork_server()
            run.signal(signum, group)
    for run, signum, _, _, out in runs:
        run.finish()
        _check_interrupted(run, signum, out)


@pytest.mark.slow
def test_a_signal_mid_run_ends_it_cleanly_with_no_folder_and_no_process(suite, tmp_path):
    runs = []
    for signum, group in SIGNALS:
        out = tmp_path / signum.name / "out"
        out.parent.mkdir()
        run = Run(suite, "--out", str(out), "--detectors", "diff-residual,sleeper")
        runs.append((run, signum, group, out))
    for run, signum, group, _ in runs:
        run.wait_for("sleeper: asleep\n")  # workers and contestants at work
        assert len(alive(run)) >= 5, alive(run)
        run.signal(signum, group)
    for run, signum, _, out in runs:
        run.finish()
        _check_interrupted(run, signum, out)


@pytest.mark.slow
def test_a_normal_run_lets_go_of_its_pipes_when_it_exits(suite, tmp_path):
    """The caller's ``communicate()`` returns once fdi-bench exits: no process it started
    (fork server, resource tracker, pool and figure workers, contestants) holds the
    pipes, and none is left."""
    out = tmp_path / "out"
    run = Run(suite, "--out", str(out), "--detectors", "diff-residual,plain")
    assert run.finish() == 0, run.stderr[-3000:]
    held = time.monotonic() - run.exited_at
    assert held < 5.0, f"the pipes were held {held:.1f} s after the exit"
    assert left_after(run, 0.0) == []
    assert b"diff-residual" in run.out and f"wrote {out}" in run.stderr
    assert leftovers(out) == ["out"]
    assert {"meta.json", "index.html", "runs.csv", "roc.png"} <= {p.name for p in out.iterdir()}
    assert "incomplete" not in json.loads((out / "meta.json").read_text())


@pytest.mark.slow
def test_the_other_commands_end_on_a_signal_the_same_way(suite, tmp_path):
    dropins = ["--detector-path", str(suite / "dropins")]
    cases = [  # (command, its environment, signal, to the group, when)
        (["list", *dropins], {"NAP": "import"}, signal.SIGHUP, True, "napper: asleep\n"),
        (["check", "napper", *dropins], {"NAP": "run"}, signal.SIGINT, True, "napper: asleep\n"),
        (["simulate", str(suite / "long.toml")], {}, signal.SIGTERM, False, 1.0),
    ]
    runs = [(Run(suite, command=c, **env), *rest) for c, env, *rest in cases]
    for run, signum, group, when in runs:
        if isinstance(when, str):
            run.wait_for(when)
        else:
            time.sleep(when)
        run.signal(signum, group)
    for run, signum, _, _ in runs:
        run.finish()
        _check_interrupted(run, signum, tmp_path / "out")


LEAKY = '''
import subprocess

from fdi_bench.detect.detector import Detector

subprocess.Popen(["sh", "-c", "sleep 60 &"])  # an orphan, with the command's stdout


class Leaky(Detector):
    """Leaves a process behind when it is imported."""

    name = "leaky"

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return u[:2]
'''


@pytest.mark.slow
def test_a_process_a_plug_in_leaves_behind_ends_with_the_command(suite, tmp_path):
    """Whatever started it, no process the command started (or orphaned) outlives it:
    the caller's ``communicate()`` does not wait for it."""
    (tmp_path / "leaky").mkdir()
    (tmp_path / "leaky" / "leaky.py").write_text(LEAKY)
    run = Run(suite, command=["list", "--detector-path", str(tmp_path / "leaky")])
    assert run.finish(limit=30) == 0, run.stderr[-2000:]
    assert b"leaky" in run.out
    assert time.monotonic() - run.exited_at < 3.0
    assert left_after(run, 0.0) == []


def _meta(folder: Path) -> dict:
    return json.loads((folder / "meta.json").read_text())


@pytest.mark.slow
def test_an_interrupted_resume_leaves_its_folder_marked_until_a_rerun_completes_it(
    suite, tmp_path
):
    from fdi_bench.report.folder import INCOMPLETE

    first = Run(suite, "--no-figures", "--detectors", "diff-residual", cwd=tmp_path)
    assert first.finish() == 0, first.stderr[-3000:]
    (folder,) = (tmp_path / "results").iterdir()
    assert "incomplete" not in _meta(folder)
    runs_before = (folder / "runs.csv").read_text()

    again = Run(suite, "--resume", "--no-figures", "--detectors", "diff-residual,sleeper",
                cwd=tmp_path)  # fmt: skip
    again.wait_for("sleeper: asleep\n")
    assert _meta(folder)["incomplete"] == INCOMPLETE  # marked while it is written
    again.signal(signal.SIGTERM, group=False)
    assert again.finish() == 143, again.stderr[-3000:]
    assert left_after(again) == []
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == [folder.name]
    assert _meta(folder)["incomplete"] == INCOMPLETE
    page = (folder / "index.html").read_text()
    assert '<p class="incomplete"><b>Incomplete:</b>' in page
    assert (folder / "runs.csv").read_text() == runs_before  # the earlier results kept

    rerun = Run(suite, "--resume", "--no-figures", "--detectors", "diff-residual",
                cwd=tmp_path)  # fmt: skip
    assert rerun.finish() == 0, rerun.stderr[-3000:]
    assert "incomplete" not in _meta(folder)
    assert '<p class="incomplete">' not in (folder / "index.html").read_text()


@pytest.mark.slow
def test_a_second_run_into_a_folder_being_written_is_refused_in_one_line(suite, tmp_path):
    out = tmp_path / "out"
    first = Run(suite, "--out", str(out), "--no-figures", "--detectors", "diff-residual,sleeper",
                SLEEPER_SECONDS="3")  # fmt: skip
    first.wait_for("sleeper: asleep\n")  # it holds the folder's lock
    second = Run(suite, "--out", str(out), "--no-figures", "--detectors", "diff-residual")
    assert second.finish() == 2, second.stderr
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and "another fdi-bench run" in lines[0], lines
    assert f"(pid {first.proc.pid})" in lines[0] and "--out" in lines[0], lines
    assert left_after(second) == []
    assert first.finish() == 0, first.stderr[-3000:]  # its results are whole
    assert leftovers(out) == ["out"]
    meta = _meta(out)
    assert "incomplete" not in meta
    runs = json.loads((out / "runs.json").read_text())
    assert {r["detector"] for r in runs} >= {"diff-residual", "sleeper"}
    assert all(r["status"] == "ok" for r in runs), runs


@pytest.mark.parametrize("out", ["", "  "])
def test_an_empty_out_is_refused_in_one_line(out, suite, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["run", str(suite / "suite.toml"), "--detectors", "diff-residual", "--no-figures"]
    assert main([*argv, "--out", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "empty" in err[0], err
    assert list(tmp_path.iterdir()) == []  # nothing written here


def _execs_in_a_child():
    """In a child of the fork server: the descriptors a program it executes (with
    ``close_fds=False``) holds."""
    code = "import os; print(sorted(int(f) for f in os.listdir('/proc/self/fd')))"
    done = subprocess.run([sys.executable, "-c", code], close_fds=False, capture_output=True)
    return json.loads(done.stdout)


def _report(conn):
    conn.send(_execs_in_a_child())


def test_a_program_a_child_executes_holds_none_of_the_run_helpers_pipes():
    """The fork server hands each child write ends of its "alive" pipe and of the resource
    tracker's pipe: inherited by a program the child executes, they kept both helpers
    (and the run's stdout and stderr) alive after the run for minutes."""
    from concurrent.futures import ProcessPoolExecutor

    from fdi_bench.processes import context, environment, start_process
    from fdi_bench.scale.executors import worker_start

    ctx = context()
    with ProcessPoolExecutor(
        1, mp_context=ctx, initializer=worker_start, initargs=(environment(),)
    ) as pool:
        in_worker = pool.submit(_execs_in_a_child).result(60)
    mine, theirs = ctx.Pipe()
    proc = start_process(ctx, _report, (theirs,), "test-child")
    theirs.close()
    in_child = mine.recv() if mine.poll(60) else None
    proc.join(10)
    for fds in (in_worker, in_child):
        assert fds is not None and [fd for fd in fds if fd > 3] == [], fds  # 3: listdir's


# -- the results folder, in this process ------------------------------------------------


def test_a_folder_appears_whole_once_published_and_a_second_writer_is_refused(tmp_path):
    from fdi_bench.report.folder import FolderLocked, ResultsFolder

    target = tmp_path / "r"
    (tmp_path / ".r.0dd1e5.partial").mkdir()  # left by a run killed with -9
    folder = ResultsFolder(target)
    assert not (tmp_path / ".r.0dd1e5.partial").exists()  # swept by the lock's holder
    with pytest.raises(FolderLocked, match=f"another fdi-bench run \\(pid {os.getpid()}\\)"):
        ResultsFolder(target)
    work = folder.begin()
    (work / "runs.csv").write_text("x\n")
    drawn = folder.scratch() / "roc.png"
    drawn.write_bytes(b"png")
    assert not target.exists()  # nothing under its name before it is complete
    assert folder.publish() == target and (target / "runs.csv").read_text() == "x\n"
    assert folder.bring([drawn]) == [target / "roc.png"]  # the figures join it
    folder.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no lock, no temporary
    ResultsFolder(target).close()  # free again


def test_a_folder_written_again_is_marked_incomplete_and_one_not_published_vanishes(tmp_path):
    from fdi_bench.report.folder import INCOMPLETE, ResultsFolder

    old = tmp_path / "old"
    old.mkdir()
    (old / "meta.json").write_text('{"suite": "s"}')
    (old / "index.html").write_text("<html><body>\n<h1>s</h1></body></html>")
    folder = ResultsFolder(old)
    assert folder.begin() == old  # written in place
    assert json.loads((old / "meta.json").read_text())["incomplete"] == INCOMPLETE
    assert '<p class="incomplete">' in (old / "index.html").read_text()
    folder.close()
    new = ResultsFolder(tmp_path / "new")
    (new.begin() / "runs.csv").write_text("x\n")
    new.scratch()
    new.close()  # interrupted before it was published
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old"]


def test_a_default_results_folder_taken_by_another_run_gets_a_name_of_its_own(
    tmp_path, monkeypatch
):
    import argparse

    from fdi_bench.cli_args import UsageError
    from fdi_bench.cli_run import _results_folder
    from fdi_bench.report.folder import ResultsFolder

    monkeypatch.chdir(tmp_path)
    args = argparse.Namespace(out=None, resume=False)
    first = _results_folder(args, "s")
    (first.begin() / "meta.json").write_text("{}")
    second = _results_folder(args, "s")  # the same second: its lock is held
    assert second.final != first.final
    first.publish()
    first.close()
    third = _results_folder(args, "s")  # published: a name is never written twice
    assert third.final not in (first.final, second.final)
    for f in (second, third):
        f.close()
    args = argparse.Namespace(out=None, resume=True)
    with ResultsFolder(first.final):  # --resume on a folder being written: refused
        with pytest.raises(UsageError, match="--resume .*another fdi-bench run"):
            _results_folder(args, "s")
