"""How fdi-bench starts processes, and how it makes sure none outlives the run.

Every child comes from a fork server that has imported the package once (or is spawned
where there is none): never a fork of a process that may already hold a trace. Each child
watches the process that started it and ends when that process is gone, so killing the
``fdi-bench`` process (even with ``kill -9``) takes its workers with it. The helpers
multiprocessing starts (the fork server, the resource tracker) never end by Ctrl-C or a
hang-up of their own; :func:`stop_pool` and :func:`end_fork_server` end a run's processes
at once when it is interrupted. No program a child executes inherits the helpers' pipes
(:func:`close_on_exec`), and the ``fdi-bench`` command, the subreaper of all it starts,
ends whatever of it is left when it exits (:func:`end_descendants`): nothing it started
holds its stdout or stderr after it.
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing as mp
import os
import signal
import sys
import threading
from multiprocessing.connection import wait

__all__ = [
    "context",
    "watch_parent",
    "start_process",
    "without_main",
    "environment",
    "apply_environment",
    "PRELOAD",
    "keep_freed_memory",
    "start_fork_server",
    "share_fork_server",
    "end_fork_server",
    "adopt_orphans",
    "end_descendants",
    "stop_pool",
    "close_on_exec",
]

# What the fork server imports once: the task code (simulation, scoring), the contestant
# sandbox and the detectors shipped with the package (python-control, scipy). Package code
# only, holding no data at import: never a plug-in, which would then run in every child.
PRELOAD = [
    "fdi_bench.scale.numba_ready",
    "fdi_bench.bench.worker",  # the task code: tasks, healthy flights
    "fdi_bench.sandbox.transport",
    "fdi_bench.sandbox.server",
    "fdi_bench.sandbox.client",
    "fdi_bench.detectors.diff_residual",
    "fdi_bench.detectors.sm_uio",
    "fdi_bench.detectors.kalman",
    "fdi_bench.detectors.sto",
    "fdi_bench.detectors.pi_observer",
]


# Ctrl-C at a terminal and a hang-up signal the whole process group, the helpers that
# multiprocessing execs (the fork server, the resource tracker) included. One ended by
# them midway leaves the run half served (and the fork server, interrupted while it
# imports PRELOAD, prints a 40-line traceback). They start with these blocked (a mask
# survives exec; CPython does the same for the tracker's own start), and so does all the
# fork server forks: a pool worker ignores SIGINT anyway, a contestant has its own session.
# Each ends when the processes it serves are gone; fdi-bench itself handles the signals.
_HELPERS_BLOCK = (signal.SIGINT, signal.SIGHUP)
_spawn_blocking = []  # the wrapped spawnv_passfds, once installed


def _block_signals_in_helpers() -> None:
    from multiprocessing import util

    if _spawn_blocking and util.spawnv_passfds is _spawn_blocking[0]:
        return
    spawn = util.spawnv_passfds

    @functools.wraps(spawn)
    def spawnv_passfds(path, args, passfds):
        old = signal.pthread_sigmask(signal.SIG_BLOCK, _HELPERS_BLOCK)
        try:
            return spawn(path, args, passfds)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    if getattr(spawn, "fdi_bench_blocks_signals", False):
        return  # installed, and wrapped since by another (containment's hardening)
    spawnv_passfds.fdi_bench_blocks_signals = True
    util.spawnv_passfds = spawnv_passfds
    _spawn_blocking[:] = [spawnv_passfds]


def context():
    """The multiprocessing context for every fdi-bench child process."""
    _block_signals_in_helpers()
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        return ctx
    return mp.get_context("spawn")  # pragma: no cover - Windows, macOS without forkserver


def start_fork_server() -> None:
    """Boot the fork server now, without waiting for it: it imports :data:`PRELOAD` (about
    3 s of CPU) while this process goes on loading the suite; the first child started
    waits only for what is left of that."""
    ctx = context()
    if ctx.get_start_method() != "forkserver":  # pragma: no cover - spawn platforms
        return
    from multiprocessing import forkserver

    with without_main():
        forkserver.ensure_running()


def share_fork_server() -> bool:
    """In a child of the fork server (a pool worker): start its own children from that
    same fork server rather than boot one more (multiprocessing boots a fork server per
    process that asks for one: for each pool worker, about 3 s of importing
    :data:`PRELOAD` before its first contestant starts). Whether it does.

    multiprocessing gives each child the server's address and a handle on its life (the
    "alive" pipe), but not its pid, by which ``ensure_running`` checks that the server it
    started is running: a child's copy of that check would start a new one. Here the check
    is that the server's address and pipe came with the child. Where this Python keeps
    that state otherwise, nothing changes (each worker boots its own, as before)."""
    if context().get_start_method() != "forkserver":  # pragma: no cover - spawn platforms
        return False
    from multiprocessing import forkserver, resource_tracker

    server = getattr(forkserver, "_forkserver", None)
    inherited = (
        isinstance(server, forkserver.ForkServer)
        and getattr(server, "_forkserver_pid", 0) is None  # not started by this process
        and isinstance(getattr(server, "_forkserver_address", None), str | bytes)
        and isinstance(getattr(server, "_forkserver_alive_fd", None), int)
        and getattr(server, "_forkserver_authkey", b"") is not None  # no handshake to miss
        and getattr(forkserver, "ensure_running", None) == server.ensure_running
    )
    if not inherited:
        return False

    def ensure_running() -> None:  # the parent's server runs as long as this process does
        resource_tracker.ensure_running()

    server.ensure_running = forkserver.ensure_running = ensure_running
    return True


def end_fork_server() -> None:
    """End the fork server this process started, at the end of a command. It would end by
    itself once its last client is gone, but only after importing :data:`PRELOAD`: one
    interrupted in its first seconds would outlive the command by as many."""
    from multiprocessing import forkserver

    server = getattr(forkserver, "_forkserver", None)
    pid = getattr(server, "_forkserver_pid", None)
    if not isinstance(pid, int):
        return
    with contextlib.suppress(OSError):
        os.kill(pid, signal.SIGKILL)  # it holds nothing to save: every child is on its own
        os.waitpid(pid, 0)
    with contextlib.suppress(OSError, TypeError):
        os.close(server._forkserver_alive_fd)
    server._forkserver_pid = server._forkserver_alive_fd = None  # a later start boots anew


_PR_SET_CHILD_SUBREAPER = 36


def adopt_orphans() -> None:
    """Make this process (the command) the subreaper of every process it starts (Linux):
    one whose parent ends before it comes to this process rather than to init, so that
    :func:`end_descendants` finds it."""
    if not sys.platform.startswith("linux"):  # pragma: no cover
        return
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - no prctl
        pass


def end_descendants() -> None:
    """At the end of the command: end its fork server and every process it started (or
    that came to it, :func:`adopt_orphans`) still running, and reap them; none then holds
    the command's stdout and stderr. The resource tracker ends by itself once no process
    holds its pipe (it first removes the shared memory a killed process left)."""
    end_fork_server()
    if not sys.platform.startswith("linux"):  # pragma: no cover
        return
    from multiprocessing import resource_tracker

    tracker = getattr(getattr(resource_tracker, "_resource_tracker", None), "_pid", None)
    for _ in range(50):  # each killed one's own children come to this process
        kids = [k for k in children_of(os.getpid()) if k != tracker]
        if not kids:
            return
        for k in kids:
            with contextlib.suppress(OSError):
                os.kill(k, signal.SIGKILL)
        for k in kids:
            with contextlib.suppress(OSError):
                os.waitpid(k, 0)


def stop_pool(pool) -> None:
    """Shut a ``ProcessPoolExecutor`` down at once (an interrupted run): the tasks not
    begun are dropped and the workers end now. Left running, each would finish its task
    first, and the interpreter waits for them before it exits."""
    workers = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in workers:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            proc.kill()  # its contestants watch it, and end with it


# What a child must see as its parent has it now, not as the fork server had it when it
# started (a fork server hands its own environment to every child): the drop-in folders,
# the scenario path and the caches.
PROPAGATED = (
    "FDI_BENCH_DETECTOR_PATH",
    "FDI_BENCH_EVALUATOR_PATH",
    "FDI_BENCH_SCENARIO_PATH",
    "FDI_BENCH_PLANTS",  # plants registered by module (sim.plant.PLANTS_ENV)
    "FDI_BENCH_CACHE_DIR",
    "NUMBA_CACHE_DIR",
    "FDI_BENCH_SANDBOX",  # the contestants' containment level to try, and their limits
    "FDI_BENCH_LIMITS",
)


def environment() -> dict[str, str | None]:
    """This process's values of :data:`PROPAGATED`, for a child."""
    return {k: os.environ.get(k) for k in PROPAGATED}


def apply_environment(env: dict[str, str | None]) -> None:
    """In a child: take the parent's values of :data:`PROPAGATED`."""
    for k, v in env.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    numba_config = getattr(sys.modules.get("numba"), "config", None)
    if numba_config is not None and env.get("NUMBA_CACHE_DIR"):
        numba_config.CACHE_DIR = env["NUMBA_CACHE_DIR"]
    from fdi_bench.resources import refresh_dropins

    refresh_dropins()


# glibc's malloc: blocks up to 32 MiB (its ceiling) come from the heap, and freed heap
# stays with the process up to 1 GiB. A run allocates and frees arrays of one trace's size
# over and over (8-32 MB per column block); kept, they are reused instead of being mapped
# and faulted in afresh each time, which costs several times the copy itself here.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def keep_freed_memory() -> None:
    """Let this process reuse the large arrays it frees (glibc only; elsewhere nothing)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return
    mallopt(_M_MMAP_THRESHOLD, 32 << 20)
    mallopt(_M_TRIM_THRESHOLD, 1 << 30)


def close_on_exec() -> None:
    """In a child of the fork server: no descriptor but 0-2 passes to a program it (or a
    library it calls) executes. The fork server hands each child, as inheritable
    descriptors, a write end of its "alive" pipe and of the resource tracker's: a program
    holding one (a fork server booted with them, a helper a library starts) would keep
    both helpers, and with them the run's stdout and stderr, alive after the run ends.
    A descriptor given to ``subprocess`` with ``pass_fds`` is still passed."""
    try:
        fds = [int(x) for x in os.listdir("/proc/self/fd")]
    except OSError:  # no /proc: those that multiprocessing handed over
        from multiprocessing import forkserver, resource_tracker

        server = getattr(forkserver, "_forkserver", None)
        tracker = getattr(resource_tracker, "_resource_tracker", None)
        fds = [
            getattr(server, "_forkserver_alive_fd", None),
            getattr(tracker, "_fd", None),
            *(getattr(server, "_inherited_fds", None) or []),
        ]
    for fd in fds:
        if isinstance(fd, int) and fd > 2:
            with contextlib.suppress(OSError):
                os.set_inheritable(fd, False)


def _child(env, target, args) -> None:
    close_on_exec()
    apply_environment(env)
    keep_freed_memory()
    target(*args)


def _watch(sentinel) -> None:
    wait([sentinel])
    os._exit(70)


def watch_parent() -> None:
    """In a child: end this process as soon as the process that started it is gone."""
    parent = mp.parent_process()
    if parent is None or parent.sentinel is None:
        return
    threading.Thread(target=_watch, args=(parent.sentinel,), daemon=True).start()


@contextlib.contextmanager
def without_main():
    """Hide the user's ``__main__`` from a child that runs fdi-bench code only, so that
    multiprocessing does not run the user's script again in it (a script without a main
    guard, or one read from stdin, would otherwise break or recurse)."""
    main = sys.modules.get("__main__")
    if main is None:
        yield
        return
    saved = {k: main.__dict__[k] for k in ("__file__", "__spec__") if k in main.__dict__}
    main.__dict__.pop("__file__", None)
    main.__spec__ = None
    try:
        yield
    finally:
        main.__dict__.pop("__spec__", None)
        main.__dict__.update(saved)


def start_process(ctx, target, args: tuple, name: str):
    """Start a daemonic child running ``target(*args)`` (fdi-bench code, not the user's
    script).

    From a daemonic process (a Dask worker), multiprocessing refuses to start children;
    the child here is daemonic itself and watches its parent, so it cannot outlive it, and
    the refusal is lifted for the one start.
    """
    proc = ctx.Process(target=_child, args=(environment(), target, args), name=name, daemon=True)
    me = mp.current_process()
    was = me._config.get("daemon")
    me._config["daemon"] = False
    try:
        with without_main():
            proc.start()
    finally:
        if was is None:
            me._config.pop("daemon", None)
        else:
            me._config["daemon"] = was
    return proc


def children_of(pid: int) -> list[int]:
    """The live children of ``pid`` (a contestant's outer process: its inner one, and the
    orphans that came to it as subreaper): its threads' ``children`` files, or, on a
    kernel without them, every process whose parent it is."""
    out = []
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            text = open(f"/proc/{pid}/task/{tid}/children").read()
            out += [int(x) for x in text.split()]
    except FileNotFoundError:  # no CONFIG_PROC_CHILDREN (or no such process)
        return _children_by_scan(pid)
    except OSError:
        pass
    return out


def _children_by_scan(pid: int) -> list[int]:
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                stat = open(f"/proc/{name}/stat").read()
                if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(name))
            except (OSError, ValueError, IndexError):
                continue
    return out
