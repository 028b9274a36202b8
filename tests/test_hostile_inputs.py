"""Hostile inputs get a limit and one line, never a hang, a traceback or gigabytes.

The inputs that used to allocate or hang run in a subprocess with an address-space limit
(``RLIMIT_AS``) and a time limit, so that a regression fails here instead of swapping.
"""

import os
import subprocess
import sys
import textwrap

import pytest

from fdi_bench.cli import main

# 1.5 GiB of address space: far below what the hostile inputs used to ask for, above
# what importing fdi-bench and refusing them needs.
_LIMITED = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (3 << 29, 3 << 29))
from fdi_bench.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _limited(args, cwd, timeout=60):
    out = subprocess.run(
        [sys.executable, "-c", _LIMITED, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return out


def _one_line(err: str, fragment: str, limit: int = 400) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err[-2000:]
    assert "Traceback" not in err
    assert fragment in lines[0], lines[0]
    assert len(lines[0]) <= limit, len(lines[0])


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


# -- scenario and suite files ----------------------------------------------------------

HOSTILE_SCENARIOS = {
    "duration-1e12": ("duration = 1e12\n", "GiB, over the limit"),
    "dt-1e-9": ("duration = 1.0\ndt = 1e-9\n", "GiB, over the limit"),
    "duration-1e308": ("duration = 1e308\n", "over the limit"),
    "dt-denormal": ("duration = 1.0\ndt = 5e-324\n", "over the limit"),
    "noise-1e308": ("[sensors]\nnoise = 1e308\n", "sensors.noise: must be <= 1.0"),
    "gyro-noise-1e308": ("[sensors]\ngyro_noise = 1e308\n", "sensors.gyro_noise: must be <="),
    "nested-arrays": ("x = " + "[" * 100_000 + "]" * 100_000 + "\n", "nested more than"),
    "nested-tables": ("x = " + "{a = " * 10_000 + "1" + "}" * 10_000 + "\n", "nested more"),
    "dotted-key": (".".join(["k"] * 100_000) + " = 1\n", "dotted key of more than"),
    "big-file": ("# padding\n" * 200_000, "over the limit of"),
}


@pytest.mark.parametrize("case", list(HOSTILE_SCENARIOS))
def test_a_hostile_scenario_file_is_refused_in_one_line_within_bounds(case, tmp_path):
    text, fragment = HOSTILE_SCENARIOS[case]
    (tmp_path / "x.toml").write_text(text)
    out = _limited(["simulate", str(tmp_path / "x.toml")], tmp_path)
    assert out.returncode == 2, out.stderr[-2000:]
    _one_line(out.stderr, fragment)


@pytest.mark.parametrize("kind", ["fifo", "dev-zero", "folder"])
def test_a_scenario_that_is_not_a_regular_file_is_refused_without_reading(kind, tmp_path):
    path = tmp_path / "x.toml"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "dev-zero":
        path.symlink_to("/dev/zero")
    else:
        path.mkdir()
    out = _limited(["simulate", str(path)], tmp_path, timeout=30)
    assert out.returncode == 2
    _one_line(out.stderr, "folder" if kind == "folder" else "not a regular file")


def test_list_does_not_hang_on_a_fifo_in_the_scenario_path(tmp_path):
    os.mkfifo(tmp_path / "stuck.toml")
    env = {**os.environ, "FDI_BENCH_SCENARIO_PATH": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-m", "fdi_bench.cli", "list"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert out.returncode == 0, out.stderr
    line = next(ln for ln in out.stdout.splitlines() if ln.strip().startswith("stuck"))
    assert "INVALID" in line and "not a regular file" in line


SUITE_HEAD = """
seeds = {seeds}
calibration_seeds = {cal}
[[cases]]
scenario = "paper"
"""


@pytest.mark.parametrize(
    "seeds, cal, fragment",
    [
        ("1000000000", "1", "seeds: must be <= 100000"),
        ("1", "1000000000", "calibration_seeds: must be <= 100000"),
    ],
)
def test_suite_seed_counts_are_capped(seeds, cal, fragment, tmp_path, capsys):
    path = _write(tmp_path, "s.toml", SUITE_HEAD.format(seeds=seeds, cal=cal))
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys.readouterr().err, fragment)


def test_a_sweep_is_sized_before_it_is_expanded(tmp_path):
    values = "[" + ", ".join(str(0.5 + i * 1e-4) for i in range(1000)) + "]"
    text = f"""
seeds = 1
[[sweeps]]
scenario = "paper"
set = {{ "faults[0].gamma" = {values}, "initial_state_deg[0]" = {values} }}
"""
    path = _write(tmp_path, "s.toml", text)
    out = _limited(["run", str(path), "--out", str(tmp_path / "o")], tmp_path, timeout=60)
    assert out.returncode == 2
    _one_line(out.stderr, "expands to 1000000 cases", limit=500)


@pytest.mark.parametrize("key", ["confirm", "hold"])
def test_decision_windows_beyond_a_million_seconds_are_refused(key, tmp_path, capsys):
    path = _write(
        tmp_path,
        "s.toml",
        f'seeds = 1\n[decision]\n{key} = 1e300\n[[cases]]\nscenario = "paper"\n',
    )
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    _one_line(capsys.readouterr().err, f"decision.{key}: must be <= 1000000.0, got 1e+300")


# -- command line ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["run", "paper", "--seeds", "1000000000"], "--seeds: must be at most 100000"),
        (["run", "paper", "--timeout", "1e300"], "--timeout: must be a number of seconds in"),
        (["run", "paper", "--jobs", "10000"], "--jobs: must be at most"),
        (["run", "paper", "--seeds", "x" * 1_000_000], "--seeds: must be a whole number"),
    ],
)
def test_cli_limits_exit_2_with_one_short_line(argv, fragment, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    _one_line(capsys.readouterr().err, fragment, limit=300)


def test_a_closed_pipe_ends_quietly(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "fdi_bench.cli", "list"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.close()  # the reader is gone before the first line
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141
    assert "Traceback" not in err and "BrokenPipe" not in err


def test_ctrl_c_during_a_parallel_run_exits_130_without_traceback(tmp_path):
    import signal
    import time

    import psutil

    scen = "duration = 20.0\nsample_period = 1e-3\n"
    _write(tmp_path, "s.toml", 'seeds = 8\nsettling = 5.0\n[[cases]]\nscenario = "q.toml"\n')
    _write(tmp_path, "q.toml", scen)
    cmd = [sys.executable, "-m", "fdi_bench.cli", "run", str(tmp_path / "s.toml")]
    cmd += ["--out", str(tmp_path / "o"), "--jobs", "2", "--no-figures", "--no-progress"]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if any((tmp_path / "o" / "cache" / "cal").glob("*.npz")):
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    children = psutil.Process(proc.pid).children(recursive=True)
    os.killpg(proc.pid, signal.SIGINT)  # what the terminal does on Ctrl-C
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err and "interrupted" in err
    _, alive = psutil.wait_procs(children, timeout=15)
    assert not alive


# -- Dask ------------------------------------------------------------------------------


def _server(reply: bytes | None):
    """A local TCP server that refuses nothing, and answers ``reply`` (or stays silent)."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)

    def serve():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            if reply is not None:
                conn.sendall(reply)

    threading.Thread(target=serve, daemon=True).start()
    return srv, f"tcp://127.0.0.1:{srv.getsockname()[1]}"


def _refused_address() -> str:
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return f"tcp://127.0.0.1:{port}"


@pytest.mark.parametrize("kind", ["refused", "silent", "http", "malformed"])
def test_a_bad_dask_address_fails_fast_in_one_line(kind, monkeypatch, capsys, tmp_path):
    import time

    monkeypatch.setenv("FDI_BENCH_DASK_TIMEOUT", "2")
    srv = None
    if kind == "refused":
        address = _refused_address()
    elif kind == "malformed":
        address = "not an address::" + "x" * 500
    else:
        reply = None if kind == "silent" else b"HTTP/1.1 200 OK\r\n" + b"\xff" * 64
        srv, address = _server(reply)
    start = time.perf_counter()
    try:
        code = main(["run", "paper", "--dask", address, "--out", str(tmp_path / "o")])
    finally:
        if srv is not None:
            srv.close()
    assert code == 2
    assert time.perf_counter() - start < 30
    _one_line(capsys.readouterr().err, "--dask", limit=300)
