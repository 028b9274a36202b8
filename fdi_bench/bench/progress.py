"""What a run says of itself: its progress on stderr while it runs, and where its time
went (each phase's wall and CPU time, every task's parts) for ``meta`` and ``--profile``."""

from __future__ import annotations

import os
import sys
import time

from fdi_bench.sandbox.client import contestants_cpu

__all__ = ["Progress", "RunClock", "own_cpu", "PROGRESS_EVERY"]

PROGRESS_EVERY = 10.0  # seconds between progress lines where stderr is no terminal


def own_cpu() -> float:
    """CPU seconds of this process, its reaped children and its live contestants."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system + contestants_cpu()


class Progress:
    """Progress on stderr: a bar with its ETA on a terminal, else (``enabled`` None) a
    line every :data:`PROGRESS_EVERY` seconds, so that a run piped to a file or a CI log
    says what it is doing; ``enabled`` False: nothing."""

    def __init__(self, total: int, enabled: bool | None):
        self.total, self.done = total, 0
        self.mode = "off" if enabled is False else "bar" if enabled else "lines"
        self.start = self.last = time.perf_counter()

    def step(self, what: str) -> None:
        self.done += 1
        if self.mode == "off" or self.total == 0:
            return
        now = time.perf_counter()
        el = now - self.start
        eta = el / self.done * (self.total - self.done)
        if self.mode == "lines":
            if now - self.last >= PROGRESS_EVERY:
                self.last = now
                last = "".join(c if c.isprintable() else "?" for c in what)[:60]
                sys.stderr.write(f"fdi-bench: {self.done}/{self.total} units done, "
                                 f"{el:.0f} s elapsed, about {eta:.0f} s left "
                                 f"(last: {last})\n")  # fmt: skip
                sys.stderr.flush()
            return
        width = 28
        fill = int(width * self.done / self.total)
        bar = "#" * fill + "-" * (width - fill)
        sys.stderr.write(f"\r[{bar}] {self.done}/{self.total} {what[:38]:38s} ETA {eta:5.0f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.mode == "bar" and self.total:
            sys.stderr.write("\n")
            sys.stderr.flush()


class RunClock:
    """A run's phases and the parts of its tasks, timed.

    :meth:`phase` closes a phase: the wall time since the last one, and the CPU time of
    this process and of the workers' tasks handed in meanwhile (:meth:`task_done`, which
    also sums each part's wall seconds over the tasks).
    """

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.phases: dict[str, float] = {}
        self.cpus: dict[str, float] = {}
        self.parts: dict[str, float] = {}
        self._wall, self._cpu, self._others = self.start, own_cpu(), 0.0

    def phase(self, name: str) -> None:
        """Close the phase ``name`` (a phase met twice adds up)."""
        now, cpu = time.perf_counter(), own_cpu()
        self.phases[name] = self.phases.get(name, 0.0) + now - self._wall
        self.cpus[name] = self.cpus.get(name, 0.0) + cpu - self._cpu + self._others
        self._wall, self._cpu, self._others = now, cpu, 0.0

    def task_done(self, res: dict) -> dict:
        """A task's result without its timing: its CPU counts where another process did
        it (this process's own is in :func:`own_cpu`), its parts are summed."""
        cpu, pid = res.pop("cpu_s", 0.0), res.pop("pid", None)
        if pid != os.getpid():
            self._others += cpu
        for name, sec in res.pop("parts", {}).items():
            self.parts[name] = self.parts.get(name, 0.0) + sec
        return res

    @property
    def wall(self) -> float:
        """Seconds since the run began."""
        return time.perf_counter() - self.start

    def meta(self) -> dict:
        """The phases' wall and CPU seconds and the parts, slowest first, for ``meta``."""
        return {
            "phases_s": self.phases,
            "phases_cpu_s": self.cpus,
            "parts_s": dict(sorted(self.parts.items(), key=lambda kv: -kv[1])),
        }
