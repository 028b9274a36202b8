"""Operating-system containment of a contestant process (Linux), entered before any of
its code is imported.

A contestant process (:mod:`fdi_bench.sandbox.server`) calls :func:`enter` first. It
closes every descriptor but its channel to the harness, its parent's sentinel and the
standard streams, and splits in two: the *outer* process, the one the harness started,
only waits; the *inner* one serves the contestant. Then, by the level the machine gives
(:data:`LEVELS`, best first):

- ``namespaces``: the inner process is PID 1 of a user, PID, mount, network, IPC and UTS
  namespace of its own. It sees and signals no process outside it (a fresh ``/proc``),
  reaches no network (not even loopback: the network namespace has none up) and no path
  socket of the harness (the fork server's folder is covered by an empty tmpfs), and holds
  no capability in the parent namespace; when it ends, the kernel ends every process left
  in its namespace (a ``setsid`` double-fork included).
- ``seccomp``: where user namespaces are refused (or ``--sandbox seccomp``): a seccomp
  filter refuses ``ptrace``, ``process_vm_readv``/``writev``, ``kcmp``, ``pidfd_getfd``,
  ``io_uring_setup``, ``memfd_create``, ``socket``/``connect``/``bind``, ``mount``,
  ``unshare``/``setns`` and signals to any process but its own, and the outer process is a
  child subreaper that kills every descendant left when the inner one ends.

At both levels the inner process then drops every capability (bounding, effective,
permitted, inheritable and ambient sets) with the securebits that stop root from
regaining them (locked) and ``no_new_privs``, and runs under resource limits
(:class:`Limits`): address space, file size, CPU time, and, where the harness can make a
cgroup for it, the processes (pids) and memory it may use. The harness's own processes
are made non-dumpable (:func:`non_dumpable`), so that no process of the same user without
``CAP_SYS_PTRACE`` can read or write their memory through ``/proc/<pid>/mem``.

``process`` is the level reached where none of this is available (not Linux): the
contestant is then contained only as a process of the same user.
"""

from __future__ import annotations

import ctypes
import errno
import hashlib
import os
import platform
import resource
import shutil
import signal
import struct
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

from fdi_bench.sandbox import landlock

__all__ = [
    "LEVELS",
    "LEVEL_ENV",
    "LIMITS_ENV",
    "Limits",
    "enter",
    "non_dumpable",
    "harden_harness",
    "configure",
    "level_name",
    "cgroup_for",
    "cgroups_of",
    "remove_cgroup",
    "limit_reached",
    "sweep_cgroups",
    "CHOICES",
    "SandboxError",
    "wanted_level",
    "worst",
    "worst_files",
    "confine_files",
    "is_builtin",
    "plugin_kernel_dir",
    "sweep_private_dirs",
    "abort",
]

# How the harness tells its contestant processes the level to try and their limits (the
# fork server hands every child its parent's values of these).
LEVEL_ENV, LIMITS_ENV = "FDI_BENCH_SANDBOX", "FDI_BENCH_LIMITS"
# What ``--sandbox`` takes: the best level the machine gives, that or nothing (strict),
# or a lower one by choice (``seccomp`` simulates a machine without user namespaces).
CHOICES = ("best", "strict", "seccomp", "process")


class SandboxError(Exception):
    """``--sandbox strict`` on a machine that gives contestants less than the full level."""


def wanted_level(choice: str) -> str:
    """The level to try for a ``--sandbox`` choice."""
    if choice not in CHOICES:
        raise ValueError(f"sandbox must be one of {', '.join(CHOICES)}, got {choice!r}")
    return {"best": "namespaces", "strict": "namespaces"}.get(choice, choice)


def worst(levels) -> str:
    """The lowest of the levels reached (``process`` if none was reported)."""
    found = [lv for lv in levels if lv in LEVELS]
    return max(found, key=LEVELS.index) if found else "process"


LEVELS = ("namespaces", "seccomp", "process")
_WORDS = {
    "namespaces": "user, pid, mount, net, ipc and uts namespaces, seccomp, capabilities dropped",
    "seccomp": "seccomp, capabilities dropped, subreaper (no user namespaces)",
    "process": "a process of the same user only",
}

# <linux/sched.h>, <linux/prctl.h>, <linux/securebits.h>, <linux/mount.h>
CLONE_NEWNS, CLONE_NEWUTS, CLONE_NEWIPC = 0x00020000, 0x04000000, 0x08000000
CLONE_NEWUSER, CLONE_NEWPID, CLONE_NEWNET = 0x10000000, 0x20000000, 0x40000000
PR_SET_PDEATHSIG, PR_SET_DUMPABLE, PR_SET_SECCOMP = 1, 4, 22
PR_CAPBSET_DROP, PR_SET_SECUREBITS, PR_SET_CHILD_SUBREAPER = 24, 28, 36
PR_SET_NO_NEW_PRIVS, PR_CAP_AMBIENT, PR_CAP_AMBIENT_CLEAR_ALL = 38, 47, 4
SECBITS_LOCKED_NOROOT = 0x3F  # NOROOT, NO_SETUID_FIXUP and KEEP_CAPS, each locked
MS_NOSUID, MS_NODEV, MS_NOEXEC, MS_REC, MS_PRIVATE = 2, 4, 8, 0x4000, 1 << 18
SECCOMP_MODE_FILTER = 2
LAST_CAP = 63  # every capability number the kernel may know


@dataclass(frozen=True)
class Limits:
    """What one contestant process may use; None: no limit.

    Parameters
    ----------
    memory : int
        Bytes of address space (``RLIMIT_AS``); and of resident memory, where a memory
        cgroup can be made.
    processes : int
        Processes and threads at once (a pids cgroup, where one can be made; without it
        no bound holds for root, which ``RLIMIT_NPROC`` exempts).
    file_size : int
        Bytes of the largest file it may write (``RLIMIT_FSIZE``).
    cpu_seconds : int
        CPU seconds over the process's life (``RLIMIT_CPU``), every record included.
    """

    memory: int | None = 4 << 30
    processes: int | None = 256
    file_size: int | None = 1 << 30
    cpu_seconds: int | None = 6 * 3600

    def to_env(self) -> str:
        return ",".join(f"{k}={'' if v is None else v}" for k, v in self.__dict__.items())

    @classmethod
    def from_env(cls, text: str | None) -> Limits:
        if not text:
            return cls()
        values = {}
        for part in text.split(","):
            k, _, v = part.partition("=")
            if k in cls.__dataclass_fields__:
                values[k] = int(v) if v.strip() else None
        return cls(**values)


def level_name(level: str, files: str = "open") -> str:
    """The level in words, with whether the files are confined (``landlock``) or not
    (``open``), as results and the run's last line state it."""
    words = _WORDS.get(level, level)
    if level == "process":
        return words
    return words + (", landlock" if files == "landlock" else ", files open (no Landlock)")


def worst_files(found) -> str:
    """``landlock`` if every contestant process said its files were confined."""
    found = set(found)
    return "landlock" if found == {"landlock"} else "open"


_libc = None


def _c():
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(None, use_errno=True)
    return _libc


def _check(rc: int, what: str) -> None:
    if rc != 0:
        e = ctypes.get_errno()
        raise OSError(e, f"{what}: {os.strerror(e)}")


def _prctl(option: int, *args: int) -> None:
    a = [ctypes.c_ulong(x) for x in (*args, 0, 0, 0, 0)][:4]
    _check(_c().prctl(ctypes.c_int(option), *a), f"prctl({option})")


def non_dumpable() -> None:
    """Make this process non-dumpable: no process without ``CAP_SYS_PTRACE`` over it reads
    or writes its memory, environment or descriptors through ``/proc`` (it resets on
    ``execve``, so every exec'd harness process calls this again)."""
    if sys.platform.startswith("linux"):
        try:
            _prctl(PR_SET_DUMPABLE, 0)
        except OSError:  # pragma: no cover - not Linux
            pass


_DUMPABLE_OFF = "import ctypes;ctypes.CDLL(None).prctl(4,0,0,0,0);"  # PR_SET_DUMPABLE, 0


def harden_harness() -> None:
    """Make this harness process non-dumpable, and every Python process multiprocessing
    exec's from it (the fork server, the resource tracker: ``execve`` resets the flag)
    non-dumpable from its first line. Processes forked from one keep the flag."""
    non_dumpable()
    from multiprocessing import util

    spawn = util.spawnv_passfds
    if getattr(spawn, "fdi_bench_hardened", False):
        return

    def spawnv_passfds(path, args, passfds):
        args = list(args)
        if "-c" in args[:-1]:
            i = args.index("-c") + 1
            if not args[i].startswith(_DUMPABLE_OFF):
                args[i] = _DUMPABLE_OFF + args[i]
        return spawn(path, args, passfds)

    spawnv_passfds.fdi_bench_hardened = True
    util.spawnv_passfds = spawnv_passfds


def configure(level: str, limits: Limits) -> None:
    """Set the level the contestant processes started from here (and from the workers
    started after) try, and their limits."""
    os.environ[LEVEL_ENV] = level
    os.environ[LIMITS_ENV] = limits.to_env()


# -- descriptors ----------------------------------------------------------------------


def _close_all_but(keep: set[int]) -> None:
    """Close every descriptor but ``keep``; multiprocessing forgets those it held."""
    try:
        fds = sorted(int(x) for x in os.listdir("/proc/self/fd"))
    except OSError:
        fds = list(range(3, 1024))
    for fd in fds:
        if fd not in keep:
            try:
                os.close(fd)
            except OSError:
                pass
    # The harness owns the shared blocks: the contestant never registers one (and has no
    # resource tracker to talk to).
    from multiprocessing import resource_tracker

    resource_tracker.register = resource_tracker.unregister = lambda *a, **k: None
    tracker = getattr(resource_tracker, "_resource_tracker", None)
    if tracker is not None:
        tracker._fd, tracker._pid = None, None


# -- seccomp ----------------------------------------------------------------------------

# Syscall numbers per architecture: (audit arch, {name: number}).
_ARCHES = {
    "x86_64": (
        0xC000003E,
        {
            "ptrace": 101,
            "process_vm_readv": 310,
            "process_vm_writev": 311,
            "kcmp": 312,
            "pidfd_getfd": 438,
            "pidfd_send_signal": 424,
            "io_uring_setup": 425,
            "memfd_create": 319,
            "socket": 41,
            "connect": 42,
            "bind": 49,
            "listen": 50,
            "socketpair": 53,
            "mount": 165,
            "umount2": 166,
            "unshare": 272,
            "setns": 308,
            "kill": 62,
            "tkill": 200,
            "tgkill": 234,
            "rt_sigqueueinfo": 129,
            "rt_tgsigqueueinfo": 297,
            "perf_event_open": 298,
            "bpf": 321,
            "userfaultfd": 323,
            "keyctl": 250,
            "add_key": 248,
            "request_key": 249,
            "open_by_handle_at": 304,
            "prlimit64": 302,
            "setpriority": 141,
            "sched_setparam": 142,
            "sched_setscheduler": 144,
            "sched_setaffinity": 203,
            "sched_setattr": 314,
            "ioprio_set": 251,
        },
    ),
    "aarch64": (
        0xC00000B7,
        {
            "ptrace": 117,
            "process_vm_readv": 270,
            "process_vm_writev": 271,
            "kcmp": 272,
            "pidfd_getfd": 438,
            "pidfd_send_signal": 424,
            "io_uring_setup": 425,
            "memfd_create": 279,
            "socket": 198,
            "connect": 203,
            "bind": 200,
            "listen": 201,
            "socketpair": 199,
            "mount": 40,
            "umount2": 39,
            "unshare": 97,
            "setns": 268,
            "kill": 129,
            "tkill": 130,
            "tgkill": 131,
            "rt_sigqueueinfo": 138,
            "rt_tgsigqueueinfo": 240,
            "perf_event_open": 241,
            "bpf": 280,
            "userfaultfd": 282,
            "keyctl": 219,
            "add_key": 217,
            "request_key": 218,
            "open_by_handle_at": 265,
            "prlimit64": 261,
            "setpriority": 140,
            "sched_setparam": 118,
            "sched_setscheduler": 119,
            "sched_setaffinity": 122,
            "sched_setattr": 274,
            "ioprio_set": 30,
        },
    ),
}
# Calls that act on another process of the same user without ptrace's check (so not
# stopped by its being non-dumpable): allowed only on itself. Per call: the argument
# holding the pid, and (argument, value) another must hold (PRIO_PROCESS,
# IOPRIO_WHO_PROCESS: one process, not a group or a user).
_OWN_ONLY = {
    "prlimit64": (0, None),
    "sched_setparam": (0, None),
    "sched_setscheduler": (0, None),
    "sched_setaffinity": (0, None),
    "sched_setattr": (0, None),
    "setpriority": (1, (0, 0)),
    "ioprio_set": (1, (0, 1)),
}
_DENIED = (
    "ptrace", "process_vm_readv", "process_vm_writev", "kcmp", "pidfd_getfd",
    "pidfd_send_signal", "io_uring_setup", "memfd_create", "socket", "connect", "bind",
    "listen", "socketpair", "mount", "umount2", "unshare", "setns", "tkill",
    "rt_sigqueueinfo", "rt_tgsigqueueinfo", "perf_event_open", "bpf", "userfaultfd",
    "keyctl", "add_key", "request_key", "open_by_handle_at",
)  # fmt: skip
_BPF_LD_W_ABS, _BPF_JEQ_K, _BPF_RET_K = 0x20, 0x15, 0x06
_RET_ALLOW, _RET_EPERM, _RET_KILL = 0x7FFF0000, 0x00050000 | errno.EPERM, 0x80000000
_X32_BIT = 0x40000000


def _filter(own: list[int]) -> bytes | None:
    """The seccomp program: refuse :data:`_DENIED`; ``kill`` and ``tgkill`` only of a pid
    (low 32 bits of their first argument) in ``own``: 0 (the group), this process, minus
    its group; the calls of :data:`_OWN_ONLY` only on itself; the rest allowed. None on an
    architecture it does not know."""
    arch = _ARCHES.get(platform.machine())
    if arch is None:
        return None
    audit, nr = arch
    prog: list[tuple[int, int, int, int]] = []

    def stmt(code, k, jt=0, jf=0):
        prog.append((code, jt, jf, k & 0xFFFFFFFF))

    stmt(_BPF_LD_W_ABS, 4)  # seccomp_data.arch
    stmt(_BPF_JEQ_K, audit, 1, 0)
    stmt(_BPF_RET_K, _RET_KILL)  # another ABI than the one filtered: no way around it
    stmt(_BPF_LD_W_ABS, 0)  # seccomp_data.nr
    if platform.machine() == "x86_64":  # the x32 ABI: same calls, other numbers
        stmt(0x45, _X32_BIT, 0, 1)  # JSET
        stmt(_BPF_RET_K, _RET_EPERM)
    for name in _DENIED:
        stmt(_BPF_JEQ_K, nr[name], 0, 1)
        stmt(_BPF_RET_K, _RET_EPERM)
    guarded = {"kill": (0, None, own), "tgkill": (0, None, own)}
    me = [0, own[1]]  # itself (pid 0 or its pid), never its group
    guarded.update({name: (arg, need, me) for name, (arg, need) in _OWN_ONLY.items()})
    for name, (arg, need, allowed) in guarded.items():
        # if nr == name: (the other argument must hold its value, else refused;) load
        # the pid argument (low word) and allow the call only if it is one of allowed.
        block = []
        if need is not None:
            block += [(_BPF_LD_W_ABS, 16 + 8 * need[0], 0, 0),
                      (_BPF_JEQ_K, need[1], 1, 0), (_BPF_RET_K, _RET_EPERM, 0, 0)]  # fmt: skip
        block.append((_BPF_LD_W_ABS, 16 + 8 * arg, 0, 0))
        for pid in allowed:
            block += [(_BPF_JEQ_K, pid, 0, 1), (_BPF_RET_K, _RET_ALLOW, 0, 0)]
        block.append((_BPF_RET_K, _RET_EPERM, 0, 0))
        stmt(_BPF_JEQ_K, nr[name], 0, len(block))
        for code, k, jt, jf in block:
            stmt(code, k, jt, jf)
    stmt(_BPF_RET_K, _RET_ALLOW)
    return b"".join(struct.pack("=HBBI", *ins) for ins in prog)


def _install_filter(program: bytes) -> None:
    n = len(program) // 8
    buf = ctypes.create_string_buffer(program, len(program))

    class Prog(ctypes.Structure):
        _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_void_p)]

    prog = Prog(n, ctypes.cast(buf, ctypes.c_void_p))
    _check(_c().prctl(PR_SET_SECCOMP, ctypes.c_ulong(SECCOMP_MODE_FILTER),
                      ctypes.byref(prog), 0, 0), "seccomp")  # fmt: skip


# -- capabilities -----------------------------------------------------------------------


def _drop_capabilities() -> None:
    """Every capability out of every set, for good: the bounding set, the ambient set,
    the securebits that stop root from regaining them (locked), then the effective,
    permitted and inheritable sets, and no new privileges through exec."""
    for cap in range(LAST_CAP + 1):
        try:
            _prctl(PR_CAPBSET_DROP, cap)
        except OSError as exc:
            if exc.errno == errno.EPERM and os.geteuid() != 0:
                break  # a normal user may not: no_new_privs below stops what it guards
            if exc.errno != errno.EINVAL:  # EINVAL: no such capability
                raise
    _prctl(PR_CAP_AMBIENT, PR_CAP_AMBIENT_CLEAR_ALL)
    try:
        _prctl(PR_SET_SECUREBITS, SECBITS_LOCKED_NOROOT)
    except OSError:  # a normal user may not set them: it has no capability to regain
        if os.geteuid() == 0:
            raise
    header = (ctypes.c_uint32 * 2)(0x20080522, 0)  # _LINUX_CAPABILITY_VERSION_3
    data = (ctypes.c_uint32 * 6)()
    _check(_c().capset(header, data), "capset")
    _prctl(PR_SET_NO_NEW_PRIVS, 1)


# -- namespaces and limits --------------------------------------------------------------


def _write(path: str, text: str) -> None:
    with open(path, "w") as f:
        f.write(text)


def _mount(source: str, target: str, fstype: str | None, flags: int, data: str | None):
    c = _c()
    _check(c.mount(source.encode(), target.encode(), fstype.encode() if fstype else None,
                   ctypes.c_ulong(flags), data.encode() if data else None),
           f"mount {target}")  # fmt: skip


def _unshare() -> None:
    _check(_c().unshare(CLONE_NEWUSER | CLONE_NEWNS | CLONE_NEWPID | CLONE_NEWNET
                        | CLONE_NEWIPC | CLONE_NEWUTS), "unshare")  # fmt: skip


def _map_ids(uid: int, gid: int) -> None:
    """This process's user and group as root of the user namespace it just entered."""
    # A non-dumpable process's /proc files are root's: a normal user could not write its
    # maps. Dumpable for these three writes only, in a user namespace nothing else is in
    # (no contestant sees this process: each is in a PID namespace of its own).
    _prctl(PR_SET_DUMPABLE, 1)
    try:
        _write("/proc/self/setgroups", "deny")
        _write("/proc/self/uid_map", f"0 {uid} 1")
        _write("/proc/self/gid_map", f"0 {gid} 1")
    finally:
        _prctl(PR_SET_DUMPABLE, 0)


def _inside_namespaces(hide: list[str], tmp: str | None, limits: Limits) -> None:
    """In the new PID namespace's first process: a private mount tree, a /proc of this
    namespace only, the harness's socket folders covered, its temporary folder a tmpfs of
    its own (of at most the file-size limit, 1 GiB without one)."""
    _mount("none", "/", None, MS_REC | MS_PRIVATE, None)
    _mount("proc", "/proc", "proc", MS_NOSUID | MS_NODEV | MS_NOEXEC, None)
    for d in hide:
        if os.path.isdir(d):
            _mount("tmpfs", d, "tmpfs", MS_NOSUID | MS_NODEV | MS_NOEXEC, "size=4k,mode=000")
    if tmp is not None:
        size = limits.file_size or 1 << 30
        _mount("tmpfs", tmp, "tmpfs", MS_NOSUID | MS_NODEV, f"size={size},mode=0700")


def _user_processes() -> int:
    uid, n = os.getuid(), 0
    for p in os.listdir("/proc"):
        try:
            n += p.isdigit() and os.stat(f"/proc/{p}").st_uid == uid
        except OSError:
            pass
    return n


def _set_rlimits(limits: Limits, level: str, root: bool) -> None:
    """``root``: whether the harness's user is root (of the machine: in its own user
    namespace every contestant is root)."""
    procs = None
    if limits.processes is not None and not root:
        # Root is never held to it. In a user namespace of its own the count starts at 0;
        # outside, a normal user's every process counts: those it has and this many.
        procs = limits.processes + (0 if level == "namespaces" else _user_processes())
    for lim, value in (
        (resource.RLIMIT_AS, limits.memory),
        (resource.RLIMIT_FSIZE, limits.file_size),
        (resource.RLIMIT_CPU, limits.cpu_seconds),
        (resource.RLIMIT_NPROC, procs),
    ):
        if value is not None:
            soft, hard = resource.getrlimit(lim)
            new = value if hard == resource.RLIM_INFINITY else min(value, hard)
            # At the soft CPU limit SIGXCPU ends it (a status naming the limit); at a hard
            # one equal to it the kernel would send SIGKILL instead. One that ignores
            # SIGXCPU is killed 2 s later.
            top = new + 2 if lim == resource.RLIMIT_CPU else new
            if hard != resource.RLIM_INFINITY:
                top = min(top, hard)
            resource.setrlimit(lim, (new, top))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


# -- cgroups: made by the harness's process for its contestant ------------------------


def _cgroup_roots() -> dict[str, str]:
    """Writable cgroup folders of this process per controller (v1 ``pids`` and
    ``memory``, or the v2 unified tree), where they are."""
    roots: dict[str, str] = {}
    try:
        lines = open("/proc/self/cgroup").read().splitlines()
    except OSError:
        return roots
    mounts = {}
    try:
        for ln in open("/proc/self/mounts"):
            dev, where, fstype, opts = ln.split()[:4]
            if fstype == "cgroup":
                for o in opts.split(","):
                    if o in ("pids", "memory"):
                        mounts[o] = where
            elif fstype == "cgroup2":
                mounts.setdefault("unified", where)
    except OSError:
        return roots
    for ln in lines:
        _, ctrls, path = ln.split(":", 2)
        for c in ctrls.split(",") if ctrls else ["unified"]:
            if c in mounts:
                d = os.path.join(mounts[c], path.lstrip("/"))
                if os.access(d, os.W_OK):
                    roots[c] = d
    return roots


_FILES = {  # per controller: the limit files, in bytes or processes
    "pids": (("pids.max", "processes"),),
    "memory": (("memory.limit_in_bytes", "memory"),),
    "unified": (("pids.max", "processes"), ("memory.max", "memory")),
}


def _name(pid: int) -> str:
    return f"fdi-bench-contestant-{pid}"


def cgroup_for(pid: int, limits: Limits) -> list[str]:
    """Make cgroups for process ``pid`` (a contestant's outer process, before its inner
    one starts) with the pids and memory limits, and move it in; the folders made (to
    read and remove when it ends). Nothing where no cgroup can be written."""
    made = []
    for ctrl, root in _cgroup_roots().items():
        files = [(f, getattr(limits, attr)) for f, attr in _FILES.get(ctrl, ())]
        if not files or all(v is None for _, v in files):
            continue
        d = os.path.join(root, _name(pid))
        try:
            os.makedirs(d, exist_ok=True)
            wrote = False
            for name, value in files:
                if value is not None and os.path.exists(os.path.join(d, name)):
                    _write(os.path.join(d, name), str(value))
                    wrote = True
            if not wrote:  # a v2 tree without the controllers delegated here
                os.rmdir(d)
                continue
            _write(os.path.join(d, "cgroup.procs"), str(pid))
        except OSError:
            continue
        made.append(d)
    return made


def cgroups_of(pid: int) -> list[str]:
    """The cgroup folders :func:`cgroup_for` made for ``pid`` (seen from its parent's)."""
    return [d for root in _cgroup_roots().values()
            if os.path.isdir(d := os.path.join(root, _name(pid)))]  # fmt: skip


def remove_cgroup(folders: list[str]) -> None:
    """Kill what is left in a contestant's cgroups and remove them."""
    for d in folders:
        try:
            for p in open(os.path.join(d, "cgroup.procs")).read().split():
                try:
                    os.kill(int(p), signal.SIGKILL)
                except OSError:
                    pass
        except OSError:
            pass
    for d in folders:
        for _ in range(50):
            try:
                os.rmdir(d)
                break
            except FileNotFoundError:
                break
            except OSError:
                import time

                time.sleep(0.02)


def leave_cgroups(folders: list[str]) -> None:
    """Move this process back to its parent cgroups and remove its own (empty once its
    inner process and all it started are gone)."""
    for d in folders:
        try:
            _write(os.path.join(os.path.dirname(d), "cgroup.procs"), str(os.getpid()))
            os.rmdir(d)
        except OSError:
            pass


PRIVATE_PREFIX = "fdi-bench-contestant-"


def _private_tmp() -> str:
    """A temporary folder of the contestant's own (named by its outer process's pid, so
    that one left by a killed contestant can be swept)."""
    return tempfile.mkdtemp(prefix=f"{PRIVATE_PREFIX}{os.getpid()}-")


def _use_tmp(tmp: str) -> None:
    # Its working folder stays the harness's (relative entries of sys.path, say): where
    # Landlock holds it is no more readable than any other folder not allowed.
    os.environ["TMPDIR"] = tmp
    tempfile.tempdir = tmp


def _remove_tmp(tmp: str | None) -> None:
    if tmp is None:
        return
    try:
        _c().umount2(tmp.encode(), 2)  # MNT_DETACH: its tmpfs, where it has one
    except (OSError, AttributeError):
        pass
    shutil.rmtree(tmp, ignore_errors=True)


def sweep_private_dirs() -> None:
    """Remove the temporary folders of contestants whose outer process is gone (killed
    with a worker before it could remove its own)."""
    import glob

    for d in glob.glob(os.path.join(tempfile.gettempdir(), PRIVATE_PREFIX + "*")):
        try:
            pid = int(os.path.basename(d)[len(PRIVATE_PREFIX) :].split("-")[0])
        except ValueError:
            continue
        if not os.path.exists(f"/proc/{pid}"):
            shutil.rmtree(d, ignore_errors=True)


def sweep_cgroups() -> None:
    """Remove the contestant cgroups left empty under this process's (a contestant whose
    process was killed before it could remove its own); one still in use stays."""
    import glob

    for root in _cgroup_roots().values():
        for d in glob.glob(os.path.join(root, "fdi-bench-contestant-*")):
            try:
                os.rmdir(d)
            except OSError:
                pass


def limit_reached(folders: list[str], limits: Limits) -> tuple[str, str] | None:
    """Which cgroup limit a contestant that was just killed reached, if one did: the
    status that names it and the reason."""
    for d in folders:
        try:
            events = os.path.join(d, "pids.events")
            if os.path.exists(events) and int(open(events).read().split()[-1]) > 0:
                why = f"reached its limit of {limits.processes} processes and threads"
                return "process-limit", why
            for name in ("memory.failcnt", "memory.events"):
                path = os.path.join(d, name)
                if not os.path.exists(path):
                    continue
                text = open(path).read().split()
                hits = (
                    int(text[0])
                    if name == "memory.failcnt"
                    else int(dict(zip(text[::2], text[1::2], strict=False)).get("oom_kill", 0))
                )
                if hits > 0:
                    gib = (limits.memory or 0) / 2**30
                    return "memory-limit", f"reached its memory limit of {gib:g} GiB"
        except (OSError, ValueError):
            continue
    return None


# -- files ----------------------------------------------------------------------------

# What every contestant reads beside the interpreter and the packages: the system's
# libraries and configuration, the CPU's description, the harmless devices.
# Of /etc only what a process may look up after start (the libraries and numpy, numba and
# llvmlite are loaded before): not the rest, which a contestant mapped to root could read.
_SYSTEM_READ = ("/usr", "/lib", "/lib32", "/lib64", "/sys/devices/system/cpu",
                "/etc/ld.so.cache", "/etc/ld.so.conf", "/etc/ld.so.conf.d", "/etc/localtime",
                "/etc/timezone", "/etc/passwd", "/etc/group", "/etc/nsswitch.conf",
                "/etc/os-release", "/etc/alternatives", "/etc/mime.types",
                "/dev/null", "/dev/zero", "/dev/urandom", "/dev/random")  # fmt: skip
_WRITE_DEVICES = ("/dev/null",)
# Where records and scores cannot be sealed memory files (a kernel older than Landlock, in
# practice) they are named blocks in ``/dev/shm``, which a contestant maps by name and
# writes its scores into (a record written there is caught after the run); only then.
_NAMED_BLOCKS = "/dev/shm"


def _module_folder(target: str) -> list[str]:
    """The folder of the module ``target`` (``module:Class``) names, found without running
    any of its code (for a dotted name: its top-level package's folder; the finders of
    an editable install included; the current folder for a module found there only, as
    the registry imports it)."""
    import importlib.util

    top = target.partition(":")[0].split(".")[0]
    if not top or top == "fdi_bench":
        return []
    try:
        spec = importlib.util.find_spec(top)  # a top-level name: no parent to import
    except (ImportError, ValueError):
        return []
    if spec is None:
        cwd = os.getcwd()  # the console script does not search it: the registry does
        here = (os.path.join(cwd, f"{top}.py"), os.path.join(cwd, top, "__init__.py"))
        return [cwd] if any(os.path.isfile(p) for p in here) else []
    if spec.submodule_search_locations:
        return [str(p) for p in spec.submodule_search_locations]
    return [os.path.dirname(spec.origin)] if spec.origin else []


def _package_folders() -> list[str]:
    """The package's own folders (``fdi_bench`` and, in a checkout, the mapped built-in
    ``detectors``, ``evaluators`` and ``scenarios``)."""
    from fdi_bench import resources

    out = [str(Path(resources.__file__).resolve().parent)]
    for name in ("detectors", "evaluators", "scenarios"):
        out.append(str(resources.package_folder(name).resolve()))
    return out


def is_builtin(target: str | None) -> bool:
    """Whether ``target`` is the package's own code (a module of ``fdi_bench``, whose files
    no contestant can write): a contestant process running it may write the kernel cache
    the harness loads."""
    if not target:
        return False
    module = target.partition(":")[0]
    return module.startswith("fdi_bench.") and not module.startswith("fdi_bench.dropin_")


def plugin_kernel_dir(kind: str, target: str) -> Path:
    """A plug-in's own numba cache: its kernels, never loaded by the harness."""
    from fdi_bench import resources

    key = hashlib.sha256(f"{kind}\0{target}".encode()).hexdigest()[:16]
    return resources.cache_dir() / "plugin-kernels" / key


def _tolerate_refused_saves() -> None:
    """A kernel of the package compiled in a plug-in's process stays in memory: the cache
    the harness loads is not that process's to write (numba would fail the compile)."""
    from numba.core import caching

    save = caching.Cache.save_overload
    if getattr(save, "fdi_bench_tolerant", False):
        return

    def save_overload(self, sig, data):
        try:
            save(self, sig, data)
        except PermissionError:
            pass

    save_overload.fdi_bench_tolerant = True
    caching.Cache.save_overload = save_overload


def confine_files(target: str | None, kind: str, level: str, named_blocks: bool = False) -> str:
    """Limit the files this contestant process may open, before ``target``'s module is
    imported (Landlock): read the interpreter, the packages, its module's folder, the
    drop-in folders and the kernel cache; write its private temporary folder and, for the
    package's own code, the kernel cache (a plug-in gets a kernel cache of its own). At
    the ``namespaces`` level ``/proc`` (its own processes only) is readable. Returns what
    holds: ``landlock`` or ``open`` (no Landlock here, or the level ``process``)."""
    from fdi_bench import resources

    if level == "process" or not sys.platform.startswith("linux"):
        return "open"
    if landlock.abi() < 1:
        return "open"
    trusted = Path(os.environ.get("NUMBA_CACHE_DIR") or resources.numba_cache_dir())
    read = [sys.prefix, sys.base_prefix, sys.exec_prefix, *_SYSTEM_READ, *_package_folders(),
            *(str(p) for p in sys.path if p and ("-packages" in p or p.endswith(".zip"))),
            *(str(d) for env in (resources.DETECTOR_PATH_ENV, resources.EVALUATOR_PATH_ENV)
              for d in resources.extra_dirs(env)),
            *(_module_folder(target) if target else []), str(trusted)]  # fmt: skip
    if level == "namespaces":
        read.append("/proc")  # a /proc of its own PID namespace
    write = [tempfile.gettempdir(), *_WRITE_DEVICES, *([_NAMED_BLOCKS] if named_blocks else [])]
    if is_builtin(target):
        trusted.mkdir(parents=True, exist_ok=True)
        write.append(str(trusted))
    else:  # a plug-in's kernels: its own cache (a listing process's: a throwaway one)
        # The plants' kernels first, bound to the trusted cache they load from: imported
        # after the switch (the check record's simulation), they would compile anew in
        # every plug-in's process.
        from fdi_bench.sim.plant import import_plant_kernels

        import_plant_kernels()
        mine = plugin_kernel_dir(kind, target) if target else Path(tempfile.gettempdir(), "numba")
        mine.mkdir(parents=True, exist_ok=True)
        write.append(str(mine))
        import numba

        numba.config.CACHE_DIR = str(mine)  # kernels decorated from now on
        _tolerate_refused_saves()
    landlock.restrict(read, write)
    return "landlock"


# -- the entry --------------------------------------------------------------------------


def _mirror(status: int) -> None:
    """End this (outer) process as the inner one ended: its exit code, or its signal."""
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        if sig not in (signal.SIGKILL, signal.SIGSTOP):  # those take no handler
            signal.signal(sig, signal.SIG_DFL)
        os.kill(os.getpid(), sig)
    os._exit(os.WEXITSTATUS(status) if os.WIFEXITED(status) else 1)


def _as_ended(status: int, rusage, limits: Limits) -> int:
    """The inner process's end as the harness should read it: a SIGKILL that came with
    its CPU time at its limit is the CPU limit's (as the first process of its PID
    namespace it ignores SIGXCPU, so the kernel's SIGKILL at the hard limit ends it)."""
    cpu = rusage.ru_utime + rusage.ru_stime
    if (os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL
            and limits.cpu_seconds is not None and cpu >= limits.cpu_seconds):  # fmt: skip
        return signal.SIGXCPU  # a status as waitpid gives it: killed by SIGXCPU
    return status


def _kill_descendants(me: int) -> None:
    """Kill every child of ``me`` (a subreaper: its descendants' orphans came to it), and
    reap them, until there are none."""
    from fdi_bench.processes import children_of

    for _ in range(100):
        kids = children_of(me)
        if not kids:
            return
        for k in kids:
            try:
                os.kill(k, signal.SIGKILL)
            except OSError:
                pass
        while True:
            try:
                if os.waitpid(-1, os.WNOHANG)[0] == 0:
                    break
            except ChildProcessError:
                break


def _outer(
    inner: int, subreaper: bool, groups: list[str], limits: Limits, tmp: str | None = None
) -> None:
    """The outer process: wait for the inner one; with the subreaper, kill what it left;
    end as it ended. A SIGTERM (the harness ending it) ends the inner one first. It holds
    no descriptor but stderr: the harness sees the channel close when the inner ends."""
    _close_all_but({2})

    def stop(signum, frame):
        try:
            os.kill(inner, signal.SIGKILL)
        except OSError:
            pass

    signal.signal(signal.SIGTERM, stop)
    status = 0
    while True:
        try:
            pid, st, usage = os.wait4(-1, 0)
        except ChildProcessError:
            break
        except InterruptedError:
            continue
        if pid == inner:
            status = _as_ended(st, usage, limits)
            if subreaper:
                _kill_descendants(os.getpid())
            break
    leave_cgroups(groups)
    _remove_tmp(tmp)
    _mirror(status)


def enter(keep: set[int], hide: list[str], limits: Limits, wanted: str = "namespaces") -> str:
    """Contain this contestant process before its code is imported; return the level
    reached (:data:`LEVELS`). Returns in the inner process; the outer one never returns.
    ``keep``: the descriptors it keeps (its channel, its parent's sentinel, 0-2);
    ``hide``: folders of the harness to cover (its fork server's socket); ``wanted``: the
    best level to try (``seccomp`` simulates a machine without user namespaces)."""
    if not sys.platform.startswith("linux"):
        return "process"
    _close_all_but(keep | {0, 1, 2})
    non_dumpable()
    tmp = _private_tmp() if wanted != "process" else None
    groups = []
    root = os.geteuid() == 0
    if root:  # the pids and memory it may use, where a cgroup can be made
        groups = cgroup_for(os.getpid(), limits)
    level = "process" if wanted == "process" else "seccomp"
    if wanted == "namespaces":
        uid, gid = os.getuid(), os.getgid()
        try:
            _unshare()
            level = "namespaces"
        except OSError:  # no user namespaces here: the level below
            level = "seccomp"
        if level == "namespaces":
            try:
                _map_ids(uid, gid)
            except OSError as exc:  # half in: no level below is left to fall back to
                abort(exc)
    if level == "seccomp":
        try:
            _prctl(PR_SET_CHILD_SUBREAPER, 1)
        except OSError:
            level = "process"
    parent = os.getpid()
    sys.stdout.flush()
    sys.stderr.flush()
    inner = os.fork()
    if inner:
        _outer(inner, level == "seccomp", groups, limits, tmp)  # never returns
    try:
        _prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() != parent and level != "namespaces":
            os._exit(1)  # the outer one is already gone
        if level == "namespaces":
            _inside_namespaces(hide, tmp, limits)
            os.setsid()  # its own session in its namespace
        if tmp is not None:
            _use_tmp(tmp)
        if level != "process":
            _set_rlimits(limits, level, root)
            program = _filter([0, os.getpid(), -os.getpgrp()])
            _drop_capabilities()
            if program is not None:
                _install_filter(program)
            elif level == "seccomp":
                level = "process"
        else:
            _set_rlimits(limits, level, root)
    except OSError as exc:
        abort(exc)
    return level


FAILED_EXIT = 71  # EX_OSERR: how a contestant whose containment failed ends


def abort(exc: OSError) -> NoReturn:
    """End a contestant process whose containment failed (:data:`FAILED_EXIT`)."""
    print(f"fdi-bench contestant: containment failed: {exc}", file=sys.stderr)
    sys.stderr.flush()
    os._exit(FAILED_EXIT)
