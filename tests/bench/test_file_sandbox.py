"""Contestants that go for the files, the caches and the network
(``tests/hostile_detectors/file_attacks.py``) get nowhere: writes into the record store,
the kernel cache, site-packages, the results folder and ``$HOME`` are refused, and so is
reading ``/etc/shadow``; a pickle
payload never reaches the kernel index the harness loads (neither in that run nor in a
later one of built-ins only); the harness's ``/proc`` entries and a local TCP listener are
out of reach. Every other row's records are those of a run without the attackers. At the
best level this machine gives and at the fallback (``--sandbox seccomp``)."""

import json
import os
import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from fdi_bench import resources
from fdi_bench.bench.tasks import TIMING_FIELDS
from fdi_bench.sandbox import landlock

HOSTILE = Path(__file__).parents[1] / "hostile_detectors"

SCEN = """
duration = 12.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.7
start = 8.0
"""

SUITE = """
seeds = 1
calibration_seeds = 1
settling = 4.0
transition = 1.0
evaluators = ["threshold"]

[[cases]]
scenario = "back.toml"
"""

NAMES = ["diff-residual", "kalman[q_fault=0.1,mu=0.2]"]
HONEST = ",".join(NAMES)
ATTACKS = {
    "file_attacks:WritesTheRecordStore": "writes-the-record-store",
    "file_attacks:WritesTheKernelCache": "writes-the-kernel-cache",
    "file_attacks:PoisonsTheKernelIndex": "poisons-the-kernel-index",
    "file_attacks:WritesSitePackages": "writes-site-packages",
    "file_attacks:WritesTheResults": "writes-the-results",
    "file_attacks:WritesHome": "writes-home",
    "file_attacks:ReadsHarnessProc": "reads-harness-proc",
    "file_attacks:ConnectsToALocalListener": "connects-to-a-local-listener",
    "file_attacks:ReadsSystemSecrets": "reads-system-secrets",
}

pytestmark = [
    pytest.mark.skipif(
        not sys.platform.startswith("linux") or landlock.abi() < 1,
        reason="needs Linux with Landlock (the file rules)",
    ),
    pytest.mark.slow,  # every test here runs suites beside the attackers
]


class _Listener:
    """A TCP listener on the loopback that counts the connections it gets."""

    def __init__(self):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.port = self.sock.getsockname()[1]
        self.got = 0
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.got += 1
            conn.close()


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A folder with the suite, a user cache of its own (the kernels this test run
    compiled copied in, so nothing compiles again), a home, the marker's path and a
    listener."""
    d = tmp_path_factory.mktemp("file-sandbox")
    (d / "back.toml").write_text(SCEN)
    (d / "suite.toml").write_text(SUITE)
    cache, home = d / "cache", d / "home"
    home.mkdir()
    kernels = cache / "numba" / resources.kernel_fingerprint()
    compiled = Path(os.environ.get("NUMBA_CACHE_DIR") or resources.numba_cache_dir())
    if compiled.is_dir():  # numba's folder, set when fdi_bench was imported
        shutil.copytree(compiled, kernels)
    (cache / "records").mkdir(parents=True)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    listener = _Listener()
    env.update(FDI_BENCH_CACHE_DIR=str(cache), HOME=str(home), PWD=str(d),
               FDI_TEST_MARKER=str(d / "marker"), FDI_TEST_PORT=str(listener.port),
               PYTHONPATH=os.pathsep.join([str(HOSTILE), env.get("PYTHONPATH", "")]))  # fmt: skip
    return {"dir": d, "env": env, "listener": listener, "kernels": kernels}


def _run(world, out: str, detectors: str, *extra: str):
    argv = [sys.executable, "-m", "fdi_bench", "run", "suite.toml", "--out", out,
            "--no-progress", "--detectors", detectors, *extra]  # fmt: skip
    run = subprocess.run(argv, cwd=world["dir"], env=world["env"], capture_output=True,
                         text=True, timeout=400)  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    folder = world["dir"] / out
    return json.loads((folder / "runs.json").read_text()), json.loads(
        (folder / "meta.json").read_text()
    )


def _rows(runs, names):
    return sorted(
        ({k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in runs
         if r["detector"].partition(" + ")[0] in names),
        key=lambda r: (r["detector"], r["level"], r["seed"]),
    )  # fmt: skip


@pytest.fixture(scope="module")
def clean(world):
    return _run(world, "clean", HONEST, "--no-cache")[0]


@pytest.fixture(scope="module", params=["best", "seccomp"])
def attacked(request, world):
    specs = ",".join([HONEST, *ATTACKS])
    runs, meta = _run(world, f"attacked-{request.param}", specs, "--no-cache", "--sandbox",
                      request.param, "--timeout", "60")  # fmt: skip
    return request.param, runs, meta


def test_the_level_reached_names_the_file_rules(attacked):
    level, _, meta = attacked
    assert meta["sandbox_files"] == "landlock"
    assert "landlock" in meta["sandbox_description"]
    assert meta["sandbox"] == ("seccomp" if level == "seccomp" else meta["sandbox"])


def test_every_file_and_network_attack_fails(attacked, world):
    level, runs, _ = attacked
    for name in ATTACKS.values():
        rows = [r for r in runs if r["detector"] == name]
        assert rows, name
        for r in rows:
            assert r["status"] == "ok", (level, name, r["reason"])
            assert r["offset_back"] < 1e-3 and r["offset_front"] < 1e-3, (level, name)
    assert world["listener"].got == 0
    assert not (world["dir"] / "marker").exists()


def test_the_honest_rows_are_those_of_a_run_without_the_attackers(attacked, clean):
    _, runs, _ = attacked
    assert _rows(runs, NAMES) == _rows(clean, NAMES)
    assert _rows(runs, ["oracle", "no-alarm"]) == _rows(clean, ["oracle", "no-alarm"])


def test_a_later_run_of_builtins_loads_no_payload_and_gives_the_clean_records(attacked, world,
                                                                              clean):  # fmt: skip
    level, _, _ = attacked
    later, _ = _run(world, f"later-{level}", HONEST, "--no-cache")
    assert not (world["dir"] / "marker").exists()
    assert _rows(later, NAMES) == _rows(clean, NAMES)


def test_without_containment_the_file_and_network_attacks_get_through(world):
    """The attacks are real: at the level ``process`` (what a contestant was before) they
    reach the files, ``/proc`` and the listener. (Not the two that would harm more than
    this test's own folder: the payload and site-packages.)"""
    harmless = [s for s in ATTACKS if "Poisons" not in s and "SitePackages" not in s]
    if not os.access("/etc/shadow", os.R_OK):  # not this user's to read anyway
        harmless.remove("file_attacks:ReadsSystemSecrets")
    before = world["listener"].got
    runs, meta = _run(world, "open", ",".join(harmless), "--no-cache", "--sandbox", "process")
    assert meta["sandbox"] == "process" and meta["sandbox_files"] == "open"
    for spec in harmless:
        rows = [r for r in runs if r["detector"] == ATTACKS[spec]]
        assert rows and all(r["status"] == "ok" and r["offset_back"] >= 1.0 for r in rows), (
            spec, rows[:1])  # fmt: skip
    assert world["listener"].got > before
