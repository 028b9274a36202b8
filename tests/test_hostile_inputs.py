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
# what importing fdi-bench and refusing them needs. One child runs a batch of commands
# (main() in turn, stderr captured per command) and prints their outcomes as JSON.
_LIMITED = """
import contextlib, io, json, resource, sys
resource.setrlimit(resource.RLIMIT_AS, (3 << 29, 3 << 29))
from fdi_bench.cli import main
out = []
for argv in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    out.append([code, err.getvalue()])
print(json.dumps(out))
"""


def _limited_batch(commands, cwd, timeout=120):
    """[(exit status, stderr)] of ``commands`` run in one memory-limited child."""
    import json

    out = subprocess.run(
        [sys.executable, "-c", _LIMITED, json.dumps(commands)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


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


def test_hostile_scenario_files_are_refused_in_one_line_within_bounds(tmp_path):
    commands, expected = [], []
    for case, (text, fragment) in HOSTILE_SCENARIOS.items():
        (tmp_path / f"{case}.toml").write_text(text)
        commands.append(["simulate", str(tmp_path / f"{case}.toml")])
        expected.append((case, fragment))
    for kind in ("fifo", "dev-zero", "folder"):
        path = tmp_path / f"{kind}.toml"
        if kind == "fifo":
            os.mkfifo(path)
        elif kind == "dev-zero":
            path.symlink_to("/dev/zero")
        else:
            path.mkdir()
        commands.append(["simulate", str(path)])
        expected.append((kind, "folder" if kind == "folder" else "not a regular file"))
    for kind in ("fifo", "folder"):  # measurement logs for ``detect``
        path = tmp_path / f"{kind}-log.csv"
        os.mkfifo(path) if kind == "fifo" else path.mkdir()
        commands.append(["detect", "diff-residual", str(path)])
        expected.append((f"log {kind}", "folder" if kind == "folder" else "not a regular file"))
    for (case, fragment), (code, err) in zip(
        expected, _limited_batch(commands, tmp_path), strict=True
    ):
        assert code == 2, (case, err[-1000:])
        _one_line(err, fragment)


@pytest.mark.slow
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


@pytest.mark.slow
def test_a_sweep_is_sized_before_it_is_expanded(tmp_path):
    values = "[" + ", ".join(str(0.5 + i * 1e-4) for i in range(1000)) + "]"
    text = f"""
seeds = 1
[[sweeps]]
scenario = "paper"
set = {{ "faults[0].gamma" = {values}, "initial_state_deg[0]" = {values} }}
"""
    path = _write(tmp_path, "s.toml", text)
    ((code, err),) = _limited_batch([["run", str(path), "--out", str(tmp_path / "o")]], tmp_path)
    assert code == 2
    _one_line(err, "expands to 1000000 cases", limit=500)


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
        (["simulate", "y" * 1_000_000], "unknown scenario id"),
        (["run", "z" * 1_000_000], "unknown suite"),
    ],
)
def test_cli_limits_exit_2_with_one_short_line(argv, fragment, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    assert code == 2
    _one_line(capsys.readouterr().err, fragment, limit=400)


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


@pytest.mark.slow
def test_ctrl_c_during_a_parallel_run_exits_130_without_traceback(tmp_path):
    import signal
    import time

    import psutil

    scen = "duration = 20.0\nsample_period = 1e-3\n"
    # Far more runs than the time to the first calibration record: the interrupt lands
    # mid-run, not while a finished run is exiting.
    suite = 'seeds = 60\nsettling = 5.0\ndetectors = ["diff-residual", "kalman"]\n'
    _write(tmp_path, "s.toml", suite + '[[cases]]\nscenario = "q.toml"\n')
    _write(tmp_path, "q.toml", scen)
    cmd = [sys.executable, "-m", "fdi_bench.cli", "run", str(tmp_path / "s.toml")]
    cmd += ["--out", str(tmp_path / "o"), "--cache-dir", str(tmp_path / "o" / "cache")]
    cmd += ["--jobs", "2", "--no-figures", "--no-progress"]
    # SIGINT at its default, as in a terminal, even when pytest itself runs where it is
    # ignored (a background job of a non-interactive shell): ignored signals are inherited.
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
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
    # Fast: refused by the probe, with the deadline FDI_BENCH_DASK_TIMEOUT sets, before a
    # Dask client (and its own waits) is ever made; a malformed address is not probed.
    import dask.distributed

    from fdi_bench.scale import executors

    probes, clients = [], []
    real_probe = executors._probe

    def probe(address, timeout, shown):
        probes.append(timeout)
        return real_probe(address, timeout, shown)

    monkeypatch.setattr(executors, "_probe", probe)
    monkeypatch.setattr(dask.distributed, "Client", lambda *a, **k: clients.append(a))
    monkeypatch.setenv("FDI_BENCH_DASK_TIMEOUT", "2")
    srv = None
    if kind == "refused":
        address = _refused_address()
    elif kind == "malformed":
        address = "not an address::" + "x" * 500
    else:
        reply = None if kind == "silent" else b"HTTP/1.1 200 OK\r\n" + b"\xff" * 64
        srv, address = _server(reply)
    try:
        code = main(["run", "paper", "--dask", address, "--out", str(tmp_path / "o")])
    finally:
        if srv is not None:
            srv.close()
    assert code == 2
    err = capsys.readouterr().err
    _one_line(err, "--dask", limit=300)
    assert clients == []
    if kind == "malformed":
        assert probes == [] and "not a scheduler address" in err
    else:
        assert probes == [2.0] and "within 2 s" in err, err
    if kind == "silent":  # a server that never answers: cut by the deadline
        assert "(no answer)" in err, err


# -- measurement logs for ``fdi-bench detect`` -------------------------------------------


def _log(tmp_path, **changes):
    import numpy as np
    import pandas as pd

    n, dt = 3000, 1e-3
    cols = {"t": np.arange(n) * dt, "eps_meas": 0.01, "rho_meas": 0.02, "theta_meas": 0.0}
    cols.update({"V_f": -7.5, "V_b": -7.5})
    frame = pd.DataFrame(cols)
    for k, fn in changes.items():
        frame[k] = fn(frame[k].to_numpy())
    path = tmp_path / "log.csv"
    frame.to_csv(path, index=False)
    return path


@pytest.mark.parametrize(
    "changes, fragment",
    [
        ({"t": lambda t: t * 1000}, "column t: a step of 1 s is outside"),
        ({"t": lambda t: t * 1e303}, "column t: a step of"),
        ({"t": lambda t: t * 1e-297}, "column t: a step of"),
        ({"V_f": lambda v: v * 0 + 1e308}, "column V_f: values up to 1e+308 V are beyond"),
        ({"eps_meas": lambda e: e * 0 + 12.0}, "column eps_meas: values up to 12 rad"),
        ({"rho_meas": lambda r: r * 0 + 45.0}, "degrees?"),
    ],
)
def test_a_log_in_the_wrong_units_is_refused_naming_the_column(
    changes, fragment, tmp_path, capsys
):
    path = _log(tmp_path, **changes)
    assert main(["detect", "diff-residual", str(path)]) == 2
    _one_line(capsys.readouterr().err, fragment)


def test_unix_epoch_timestamps_are_evenly_spaced(tmp_path, capsys):
    plain = _log(tmp_path)
    assert main(["detect", "diff-residual", str(plain), "--out", str(tmp_path / "a.csv")]) == 0
    epoch = _log(tmp_path, t=lambda t: t + 1.7e9)
    assert main(["detect", "diff-residual", str(epoch), "--out", str(tmp_path / "b.csv")]) == 0
    import pandas as pd

    a, b = pd.read_csv(tmp_path / "a.csv"), pd.read_csv(tmp_path / "b.csv")
    a, b = a.drop(columns="t").to_numpy(), b.drop(columns="t").to_numpy()
    # The same scores, up to the step float64 can resolve at 1.7e9 s (2.4e-7 s in 1e-3 s).
    assert abs(a - b).max() <= 1e-3 * abs(a).max()


# -- identifiers and figures -----------------------------------------------------------


@pytest.mark.parametrize("sid", ["a|b", "x" * 300, "with space", "../up", ""])
def test_an_unsafe_scenario_id_is_refused_in_one_short_line(sid, tmp_path, capsys):
    path = _write(tmp_path, "s.toml", f"id = {sid!r}\nduration = 5.0\n".replace("'", '"'))
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    _one_line(err, "id: " if sid else "id: is required", limit=300)


@pytest.mark.slow
def test_figures_take_a_sweep_over_text_and_long_labels(tmp_path):
    from fdi_bench.bench.harness import run_suite
    from fdi_bench.bench.suite import load_suite
    from fdi_bench.report import render, save_results
    from fdi_bench.report.figures import _safe

    _write(
        tmp_path,
        "q.toml",
        "duration = 14.0\nsample_period = 1e-3\n"
        '[[faults]]\nmotor = "back"\ngamma = 0.6\nstart = 10.0\n',
    )
    _write(
        tmp_path,
        "s.toml",
        "seeds = 1\ncalibration_seeds = 1\nsettling = 5.0\ntransition = 1.0\n"
        'detectors = ["diff-residual"]\n'
        '[[sweeps]]\nscenario = "q.toml"\nset = { feedback = ["estimated", "truth"] }\n',
    )
    res = run_suite(load_suite(tmp_path / "s.toml"), progress=False)
    out = tmp_path / "out"
    save_results(res, out)
    render(res, out, figures=True)
    assert (out / "delay_vs_size.png").stat().st_size > 1000
    long = "q[" + ",".join(f"faults[0].k{i}=0.5" for i in range(60)) + "]"
    assert len(_safe(long)) <= 100 and _safe(long) != _safe(long + "x")


# -- file system -------------------------------------------------------------------------


def test_an_output_name_over_255_bytes_is_one_short_line(tmp_path, capsys):
    out = tmp_path / ("x" * 300 + ".csv")
    assert main(["simulate", "fault-free", "--out", str(out)]) == 2
    _one_line(capsys.readouterr().err, "over the 255 a file system allows", limit=300)


@pytest.mark.slow
def test_a_full_disk_is_one_line_and_leaves_no_partial_file(tmp_path):
    import resource

    def limit_file_size():
        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))

    out = subprocess.run(
        [sys.executable, "-m", "fdi_bench.cli", "simulate", "fault-free"]
        + ["--out", str(tmp_path / "t.csv")],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=limit_file_size,
    )
    assert out.returncode == 1
    _one_line(out.stderr, "File too large")
    assert not (tmp_path / "t.csv").exists()
    assert not list(tmp_path.glob(".*.tmp"))


# -- generated variants ------------------------------------------------------------------


def test_generated_nesting_is_parsed_or_refused_never_a_recursion_error(tmp_path):
    from hypothesis import example, given, settings
    from hypothesis import strategies as st

    from fdi_bench.tomlfile import MAX_NESTING, ScenarioError, read_toml

    @settings(max_examples=60, deadline=None)
    @given(
        depth=st.integers(1, 3 * MAX_NESTING),
        kind=st.sampled_from(["array", "table", "dotted"]),
        spaces=st.booleans(),
    )
    @example(depth=MAX_NESTING, kind="table", spaces=True)
    @example(depth=MAX_NESTING + 1, kind="table", spaces=False)
    @example(depth=MAX_NESTING, kind="array", spaces=False)
    @example(depth=MAX_NESTING + 1, kind="array", spaces=True)
    @example(depth=MAX_NESTING, kind="dotted", spaces=False)
    @example(depth=MAX_NESTING + 1, kind="dotted", spaces=False)
    def check(depth, kind, spaces):
        sep = " " if spaces else ""
        if kind == "array":
            text = f"x{sep}={sep}" + "[" * depth + "1" + "]" * depth
        elif kind == "table":
            text = f"x{sep}={sep}" + f"{{a{sep}={sep}" * depth + "1" + "}" * depth
        else:
            text = ".".join(["k"] * depth) + f"{sep}={sep}1"
        path = tmp_path / "g.toml"
        path.write_text(text + "\n")
        deep = depth > MAX_NESTING
        try:
            read_toml(path, {}, "scenario id")
        except ScenarioError as exc:
            assert deep, (kind, depth, str(exc))
            assert "nested more than" in str(exc) or "dotted key" in str(exc)
        else:
            assert not deep, (kind, depth)

    check()
