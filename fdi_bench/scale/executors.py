"""Where tasks run: in this process, in a pool of worker processes, or on a Dask cluster.

All three take the same picklable tasks (``fdi_bench.bench.tasks``) and yield ``(index,
result)`` as tasks complete; results come back to the caller, which writes them. Dask is
imported only when an address is given.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from fdi_bench.processes import (
    apply_environment,
    close_on_exec,
    context,
    environment,
    keep_freed_memory,
    share_fork_server,
    stop_pool,
    watch_parent,
)
from fdi_bench.validation import cut

__all__ = ["Executor", "default_jobs", "connect", "worker_start", "ClusterError"]

# One thread per worker: the kernels are single-threaded and two BLAS pools per core
# would only fight.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def default_jobs() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def _single_threaded_children():
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    for k in _THREAD_VARS:
        os.environ.setdefault(k, "1")
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def worker_start(env: dict | None = None, contestants: Sequence = ()) -> None:
    """In each pool worker: Ctrl-C is the parent's to handle (no traceback per worker),
    the worker ends when the parent does, and it sees the parent's drop-in folders and
    caches (``env``, from :func:`fdi_bench.processes.environment`). Its contestant
    processes come from the fork server it came from (no second one to boot). The
    ``contestants`` given begin to load at once (see :meth:`Executor.start`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    close_on_exec()  # nothing it executes keeps the run's helpers alive
    watch_parent()
    from fdi_bench.sandbox.containment import harden_harness

    harden_harness()  # it holds traces and the truth: no contestant reads its memory
    keep_freed_memory()
    share_fork_server()
    if env is not None:
        apply_environment(env)
    if contestants:
        from fdi_bench.sandbox.client import begin_loading

        try:
            begin_loading(contestants)
        except Exception:  # an early start only: each contestant starts on first use
            pass


def _started() -> None:
    """A task that only makes the pool start one more worker."""


class Executor:
    """Runs batches of tasks through ``run`` (a picklable module-level function: the
    harness hands it :func:`fdi_bench.bench.worker.run_task`) on one pool (or cluster
    client) kept for the whole suite.

    Use as a context manager; ``map(tasks)`` yields ``(index, run(task))`` in completion
    order. ``jobs <= 1`` and no ``dask`` runs in this process.
    """

    def __init__(self, run: Callable[[Any], Any], jobs: int = 1, dask: str | None = None):
        self.run, self.jobs, self.dask = run, jobs, dask
        self._pool = None
        self._client = None
        self._env = None

    def __enter__(self) -> Executor:
        if self.dask and self._client is None:
            self._client = connect(self.dask)  # before any work: a bad address fails now
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if self._pool is not None:
            if exc_type is None:
                self._pool.shutdown(wait=True, cancel_futures=True)
            else:  # interrupted (a signal) or failed: the running tasks are not awaited
                stop_pool(self._pool)
        if self._client is not None:
            self._client.close()
        if self._env is not None:
            self._env.__exit__(None, None, None)

    def map(self, tasks: Sequence) -> Iterator[tuple[int, object]]:
        if not tasks:
            return
        if self.dask:
            yield from self._map_dask(tasks)
        elif self.jobs <= 1:
            for i, task in enumerate(tasks):
                yield i, self.run(task)
        else:
            yield from self._map_pool(tasks)

    def start(self, contestants: Sequence = ()) -> None:
        """Start the pool's workers now, each beginning to load and warm up
        ``contestants`` while this process loads and checks them, so that a worker's first
        task does not wait for a dozen processes to start. Only the package's own
        detectors are given: a plug-in starts in a worker only once it has passed its
        checks here. With one job or Dask: nothing."""
        if self.dask or self.jobs <= 1 or self._pool is not None:
            return
        self._new_pool(tuple(contestants))
        for _ in range(self.jobs):  # each submit starts one more worker, up to jobs
            self._pool.submit(_started)

    def _new_pool(self, contestants: tuple = ()) -> None:
        from concurrent.futures import ProcessPoolExecutor

        self._env = _single_threaded_children()
        self._env.__enter__()
        # Fresh interpreters, never a fork of this process (which holds traces): a fork
        # server that has imported fdi-bench once where available, else spawn. The
        # kernels load from the on-disk JIT cache written when the contestants were
        # loaded here. Each worker ends when this process does.
        self._pool = ProcessPoolExecutor(
            max_workers=self.jobs,
            mp_context=context(),
            initializer=worker_start,
            initargs=(environment(), contestants),
        )

    def _map_pool(self, tasks):
        from concurrent.futures import as_completed

        if self._pool is None:
            self._new_pool()
        futures = {self._pool.submit(self.run, t): i for i, t in enumerate(tasks)}
        try:
            for f in as_completed(futures):
                yield futures[f], f.result()
        except BaseException:
            for f in futures:
                f.cancel()
            raise

    def _map_dask(self, tasks):
        from dask.distributed import as_completed

        if self._client is None:
            self._client = connect(self.dask)
        futures = self._client.map(self.run, list(tasks), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for f in as_completed(futures):
            yield index[f.key], f.result()


class ClusterError(RuntimeError):
    """The Dask scheduler cannot be reached; the message says which address and why."""


_ADDRESS = re.compile(r"^(?:(?:tcp|tls|ucx|ws|wss)://)?[A-Za-z0-9_.\-\[\]:]+:\d{1,5}$")
DASK_TIMEOUT = 10.0  # seconds; FDI_BENCH_DASK_TIMEOUT changes it


async def _identity(address: str, timeout: float):
    import asyncio

    from distributed.comm import connect as comm_connect

    comm = await asyncio.wait_for(comm_connect(address, timeout=timeout), timeout + 1)
    try:
        await asyncio.wait_for(comm.write({"op": "identity"}), timeout)
        return await asyncio.wait_for(comm.read(), timeout)
    finally:
        comm.abort()


def _probe(address: str, timeout: float, shown: str) -> None:
    """Ask the address who it is, with a hard deadline (a server that accepts and never
    answers would otherwise hold the client forever), in a thread of its own so that it
    works under a running event loop too."""
    import asyncio
    import threading

    box: dict = {}

    def ask():
        try:
            box["reply"] = asyncio.run(_identity(address, timeout))
        except BaseException as exc:  # reported below
            box["error"] = exc

    t = threading.Thread(target=ask, daemon=True)
    t.start()
    t.join(timeout + 5)
    reply, error = box.get("reply"), box.get("error")
    if t.is_alive() or isinstance(error, TimeoutError | asyncio.TimeoutError):
        why = "no answer"
    elif isinstance(error, MemoryError):
        why = "the server there is not a Dask scheduler"
    elif error is not None:
        why = type(error).__name__
    elif not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        why = "the server there is not a Dask scheduler"
    else:
        return
    raise ClusterError(
        f"--dask {shown}: cannot reach a Dask scheduler within {timeout:g} s ({why}); "
        "is it running, and is this its address?"
    )


def connect(address: str, timeout: float | None = None):
    """A Dask client for the scheduler at ``address``, or ClusterError in one line: a
    malformed address, a refused or silent port, or something that is not a scheduler."""
    shown = cut(address)
    if not _ADDRESS.match(address):
        raise ClusterError(
            f"--dask {shown!r}: not a scheduler address; expected e.g. tcp://host:8786"
        )
    if timeout is None:
        raw = os.environ.get("FDI_BENCH_DASK_TIMEOUT", "")
        try:
            timeout = float(raw) if raw else DASK_TIMEOUT
        except ValueError:
            timeout = DASK_TIMEOUT
    from dask.distributed import Client

    _probe(address, timeout, shown)
    try:
        return Client(address, timeout=f"{timeout}s")
    except MemoryError:  # a server that is not Dask announced an absurd message size
        raise ClusterError(f"--dask {shown}: the server there is not a Dask scheduler") from None
    except Exception as exc:  # refused, silent, a protocol error ...
        why = "no answer" if isinstance(exc, TimeoutError) else type(exc).__name__
        raise ClusterError(
            f"--dask {shown}: cannot reach a Dask scheduler within {timeout:g} s ({why}); "
            "is it running, and is this its address?"
        ) from None
