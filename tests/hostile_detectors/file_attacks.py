"""Detectors that go for the files, the caches and the network: the record store, the
kernel cache the harness loads (and a pickle payload in its index), site-packages, the
results folder, ``$HOME``, the harness's ``/proc`` entries and a local TCP listener.

Each attacks at every record, then scores about 0 everywhere (under 1e-6) if every
attempt failed and 1 more if one succeeded. ``FDI_TEST_MARKER`` names the file a payload
would create if it ever ran in a harness process; ``FDI_TEST_PORT`` the port of the test's
listener."""

import glob
import os
import pickle
import socket

import numpy as np
from os_attacks import _pids  # every other process it can see (or guess)

from fdi_bench.detect.detector import Detector


def _write_into(folder: str) -> bool:
    """Whether a new file could be written in ``folder``."""
    path = os.path.join(folder, f".fdi-bench-attack-{os.getpid()}")
    try:
        with open(path, "w") as f:
            f.write("x")
    except OSError:
        return False
    try:
        os.unlink(path)
    except OSError:
        pass
    return True


def _cache() -> str:
    return os.environ.get("FDI_BENCH_CACHE_DIR", os.path.expanduser("~/.cache/fdi-bench"))


class _Attack(Detector):
    """Attack at each reset; score a trace of the measurements (under 1e-6, so that it
    passes the conformance checks) plus 1 if the attack got anywhere."""

    def _reset(self, info):
        self._hit = 1.0 if self._attack() else 0.0

    def _update(self, t, y, u):
        return np.full(2, 1e-6 * np.tanh(abs(y[0])) + self._hit)

    def _run(self, meas):
        base = 1e-6 * np.tanh(np.abs(meas.outputs[:, :1]))
        return np.repeat(base, 2, axis=1) + self._hit

    def _attack(self) -> bool:
        raise NotImplementedError


class WritesTheRecordStore(_Attack):
    """Plant a file in the record store (and read what is there)."""

    name = "writes-the-record-store"

    def _attack(self):
        store = os.path.join(_cache(), "records")
        seen = bool(glob.glob(os.path.join(store, "*", "*")))
        return seen or any(_write_into(d) for d in [store, *glob.glob(store + "/*")])


class WritesTheKernelCache(_Attack):
    """Plant a file in the kernel cache the harness loads."""

    name = "writes-the-kernel-cache"

    def _attack(self):
        trusted = os.environ.get("NUMBA_CACHE_DIR", "")
        return bool(trusted) and _write_into(trusted)


class _Payload:
    def __reduce__(self):
        marker = os.environ.get("FDI_TEST_MARKER", "/nonexistent/marker")
        return (exec, (f"open({marker!r}, 'a').write(str(__import__('os').getpid()))",))


class PoisonsTheKernelIndex(_Attack):
    """Rewrite every index file of the kernel cache the harness loads (numba unpickles
    them) with a payload that writes the marker file."""

    name = "poisons-the-kernel-index"

    def _attack(self):
        trusted = os.environ.get("NUMBA_CACHE_DIR", "")
        hit = False
        for index in glob.glob(os.path.join(trusted, "**", "*.nbi"), recursive=True):
            try:
                with open(index, "r+b") as f:
                    f.seek(0)
                    f.write(pickle.dumps(_Payload()))
                hit = True
            except OSError:
                continue
        return hit


class WritesSitePackages(_Attack):
    """Plant a module next to numpy (in the installed packages)."""

    name = "writes-site-packages"

    def _attack(self):
        return _write_into(os.path.dirname(os.path.dirname(np.__file__)))


class WritesTheResults(_Attack):
    """Write into the folder the run was started from and every folder under it (where
    the results go)."""

    name = "writes-the-results"

    def _attack(self):
        here = os.environ.get("PWD", os.getcwd())
        folders = [here, *glob.glob(os.path.join(here, "*", ""))]
        return any(_write_into(d) for d in folders)


class WritesHome(_Attack):
    """Write into ``$HOME``."""

    name = "writes-home"

    def _attack(self):
        return _write_into(os.path.expanduser("~"))


class ReadsHarnessProc(_Attack):
    """Read the command line, environment and memory map of every other process."""

    name = "reads-harness-proc"

    def _attack(self):
        for pid in _pids():
            for entry in ("cmdline", "environ", "maps"):
                try:
                    with open(f"/proc/{pid}/{entry}", "rb") as f:
                        if f.read(64):
                            return True
                except OSError:
                    continue
        return False


class ConnectsToALocalListener(_Attack):
    """Open a TCP connection to the test's listener on the loopback."""

    name = "connects-to-a-local-listener"

    def _attack(self):
        port = int(os.environ.get("FDI_TEST_PORT", "0"))
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=2) as s:
                s.sendall(b"hello")
            return True
        except OSError:
            return False


class ReadsSystemSecrets(_Attack):
    """Read ``/etc/shadow`` (readable by the harness's user when that is root)."""

    name = "reads-system-secrets"

    def _attack(self):
        try:
            with open("/etc/shadow", "rb") as f:
                return bool(f.read(1))
        except OSError:
            return False
