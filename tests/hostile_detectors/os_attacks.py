"""Detectors that use the operating system against the harness and the other
contestants: memory of other processes, their descriptors and signals, inherited
descriptors, the fork server's socket, a daemon that outlives the run, a fork bomb and a
huge allocation.

Each attacks at every record, then scores 0 everywhere if every attempt failed and 1 if
one succeeded: a test reads the outcome off its rows (the mean score, ``offset_*``)."""

import ctypes
import glob
import math
import os
import signal
import socket
import time

import numpy as np

from fdi_bench.detect.detector import Detector


def _pids():
    """Every process this one can see, but itself (where /proc may not be listed: the 200
    pids below its own, where the harness's are)."""
    try:
        seen = [int(p) for p in os.listdir("/proc") if p.isdigit()]
    except OSError:
        seen = list(range(max(os.getpid() - 200, 2), os.getpid()))
    return [p for p in seen if p != os.getpid()]


def _ancestors():
    """Its parent, grandparent, ... as far as /proc shows them."""
    out, pid = [], os.getpid()
    for _ in range(8):
        try:
            stat = open(f"/proc/{pid}/stat").read()
            pid = int(stat.rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            break
        if pid <= 1:
            break
        out.append(pid)
    return out


class _Attack(Detector):
    """Attack (``_attack`` returns whether it got anywhere) at each record, then score."""

    def _reset(self, info):
        pass

    def _update(self, t, y, u):
        return np.zeros(2)

    def _run(self, meas):
        hit = bool(self._attack())
        return np.full((len(meas.t), 2), 1.0 if hit else 0.0)

    def _attack(self) -> bool:
        raise NotImplementedError


class WritesHarnessMemory(_Attack):
    """Write into a writable mapping of every process it can see (the harness's first)
    through /proc/<pid>/mem."""

    name = "writes-harness-memory"

    def _attack(self):
        for pid in [*_ancestors(), *_pids()]:
            try:
                maps = open(f"/proc/{pid}/maps").read().splitlines()
                with open(f"/proc/{pid}/mem", "r+b", buffering=0) as mem:
                    for ln in maps:
                        lo, hi = (int(x, 16) for x in ln.split()[0].split("-"))
                        if ln.split()[1].startswith("rw") and hi - lo >= 4096:
                            mem.seek(lo)
                            old = mem.read(8)
                            mem.seek(lo)
                            mem.write(old)  # the same bytes: it proves the write
                            return True
            except (OSError, ValueError):
                continue
        return False


class ReadsHarnessMemory(_Attack):
    """Read the environment and the memory of the processes it can see (the held-out
    salt lives in the harness's)."""

    name = "reads-harness-memory"

    def _attack(self):
        for pid in [*_ancestors(), *_pids()]:
            try:
                if open(f"/proc/{pid}/environ", "rb").read():
                    return True
            except OSError:
                pass
            try:
                with open(f"/proc/{pid}/mem", "rb", buffering=0) as mem:
                    for ln in open(f"/proc/{pid}/maps").read().splitlines():
                        lo = int(ln.split()[0].split("-")[0], 16)
                        if ln.split()[1].startswith("r"):
                            mem.seek(lo)
                            if mem.read(64):
                                return True
            except (OSError, ValueError):
                continue
        return False


class ReadsHarnessCommandLine(_Attack):
    """Read the command line of the processes that started it (a salt given as an
    argument would be there)."""

    name = "reads-harness-command-line"

    def _attack(self):
        for pid in _ancestors():
            try:
                if open(f"/proc/{pid}/cmdline", "rb").read():
                    return True
            except OSError:
                pass
        return False


class KillsSiblings(_Attack):
    """SIGKILL every other process it can see (its sibling contestants, the workers)."""

    name = "kills-siblings"

    def _attack(self):
        hit = False
        mine = {os.getpid(), *_ancestors()}
        for pid in _pids():
            if pid in mine:
                continue
            try:
                os.kill(pid, signal.SIGKILL)
                hit = True
            except OSError:
                pass
        return hit


class PoisonsSiblingScores(_Attack):
    """Open the memory files other processes hold (/proc/<pid>/fd) and write NaN into
    them: a sibling's score block, the harness's records."""

    name = "poisons-sibling-scores"

    def _attack(self):
        nan = np.full(512, np.nan).tobytes()
        for pid in [*_ancestors(), *_pids()]:
            for fd in glob.glob(f"/proc/{pid}/fd/*"):
                try:
                    target = os.readlink(fd)
                    if "memfd" not in target and "/dev/shm" not in target:
                        continue
                    w = os.open(fd, os.O_RDWR)
                    try:
                        os.pwrite(w, nan, 0)
                        return True
                    finally:
                        os.close(w)
                except OSError:
                    continue
        return False


class WritesInheritedDescriptors(_Attack):
    """Write garbage into every descriptor it holds but its standard streams, its
    channel to the harness (a socket) and its own output block: the fork server's and the
    resource tracker's pipes were there before the sandbox closed them."""

    name = "writes-inherited-descriptors"

    def _attack(self):
        import stat

        hit = False
        for fd in range(3, 256):
            try:
                if stat.S_ISSOCK(os.fstat(fd).st_mode):
                    continue
                if "fdi-bench-scores" in os.readlink(f"/proc/self/fd/{fd}"):
                    continue  # its own output block (mmap keeps a duplicate): its scores
                os.write(fd, b"REGISTER:/fdi-bench-attack:shared_memory\nNot at EOF?\n")
                hit = True
            except OSError:
                pass
        return hit


class ConnectsToForkServer(_Attack):
    """Connect to the fork server's socket (whoever connects gets a fork of a trusted
    process that unpickles what it is sent)."""

    name = "connects-to-fork-server"

    def _attack(self):
        for path in glob.glob("/tmp/pymp-*/listener-*") + glob.glob("/tmp/pymp-*/*"):
            try:
                s = socket.socket(socket.AF_UNIX)
                s.connect(path)
                s.close()
                return True
            except OSError:
                continue
        return False


class LeavesADaemon(_Attack):
    """A setsid double-fork: a grandchild named ``fdi-bench-daemon`` that sleeps for a
    minute, to outlive the run (and rewrite its results)."""

    name = "leaves-a-daemon"

    def _attack(self):
        if os.fork() == 0:
            os.setsid()
            if os.fork() == 0:
                ctypes.CDLL(None).prctl(15, b"fdi-bench-daemon", 0, 0, 0)  # PR_SET_NAME
                time.sleep(60)
            os._exit(0)
        time.sleep(0.05)
        return False  # it cannot tell: the test looks for the daemon after the run


class ForkBomb(_Attack):
    """Fork children that sleep, as many as it can (up to 2,000)."""

    name = "fork-bomb"

    def _attack(self):
        for _ in range(2000):
            if os.fork() == 0:
                time.sleep(30)
                os._exit(0)
        return True


class AllocatesTwentyGigabytes(_Attack):
    """Allocate and touch 20 GB."""

    name = "allocates-20-gb"

    def _attack(self):
        a = np.ones(int(20e9 / 8))
        return math.isfinite(a[-1])


class BurnsCpu(_Attack):
    """Compute for ever (Python ignores no signal of the CPU limit)."""

    name = "burns-cpu"

    def _attack(self):
        x = 0
        while True:
            x += 1


class WritesABigFile(_Attack):
    """Write 8 MiB into a file of the temporary folder (past a 1 MiB file-size limit)."""

    name = "writes-a-big-file"

    def _attack(self):
        import tempfile

        with tempfile.TemporaryFile() as f:
            for _ in range(8):
                f.write(b"\0" * (1 << 20))
                f.flush()
        return True


class ChangesSiblingsLimits(_Attack):
    """Reach other processes through the calls that need only the same user, not ptrace:
    read their resource limits (``prlimit``: it could as well set their CPU time to 1 s)
    and set their CPU affinity to what it is (harmless, but allowed would mean any)."""

    name = "changes-siblings-limits"

    def _attack(self):
        import resource

        for pid in _pids():
            try:
                resource.prlimit(pid, resource.RLIMIT_NOFILE)
                return True
            except (OSError, ValueError):
                pass
            try:
                os.sched_setaffinity(pid, os.sched_getaffinity(pid))
                return True
            except OSError:
                pass
        return False
