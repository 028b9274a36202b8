"""Where tasks run: in this process, in a pool of worker processes, or on a Dask cluster.

All three take the same picklable tasks (``fdi_bench.tasks``) and yield ``(index,
result)`` as tasks complete; results come back to the caller, which writes them. Dask is
imported only when an address is given.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence

from fdi_bench.tasks import run_task

__all__ = ["execute", "default_jobs"]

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


def execute(
    tasks: Sequence, jobs: int = 1, dask: str | None = None
) -> Iterator[tuple[int, object]]:
    """Run ``tasks`` and yield ``(index, result)`` in completion order."""
    if not tasks:
        return
    if dask:
        yield from _dask(tasks, dask)
    elif jobs <= 1 or len(tasks) == 1:
        for i, task in enumerate(tasks):
            yield i, run_task(task)
    else:
        yield from _processes(tasks, jobs)


def _processes(tasks, jobs):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with _single_threaded_children():
        # spawn: a clean interpreter per worker, as on a cluster; kernels load from the
        # on-disk JIT cache written by the parent's warm-up.
        with ProcessPoolExecutor(
            max_workers=min(jobs, len(tasks)), mp_context=mp.get_context("spawn")
        ) as pool:
            futures = {pool.submit(run_task, t): i for i, t in enumerate(tasks)}
            try:
                for f in as_completed(futures):
                    yield futures[f], f.result()
            except BaseException:
                for f in futures:
                    f.cancel()
                raise


def _dask(tasks, address):
    from dask.distributed import Client, as_completed

    with Client(address) as client:
        futures = client.map(run_task, list(tasks), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for f in as_completed(futures):
            yield index[f.key], f.result()
