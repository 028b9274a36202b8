"""Landlock (Linux 5.13+): the files a contestant process may open, set by the process
for itself and every process it starts, for good.

A contestant reads the interpreter, the installed packages, its own module's folder and
the compiled kernels it loads, and writes only its private temporary folder (and its
own kernel cache); everything else, ``/proc`` of other processes included, is refused
with ``EACCES``. Where the kernel has Landlock ABI 4 or later, TCP ``bind`` and
``connect`` are refused too. The three system calls through ctypes (no Python package
wraps them beyond a pre-release)."""

from __future__ import annotations

import ctypes
import os

__all__ = ["abi", "restrict", "LandlockError"]

# <asm-generic/unistd.h>: the same numbers on every architecture (added after the merge).
_CREATE_RULESET, _ADD_RULE, _RESTRICT_SELF = 444, 445, 446
_CREATE_RULESET_VERSION = 1
_RULE_PATH_BENEATH = 1
_PR_SET_NO_NEW_PRIVS = 38

# <linux/landlock.h> LANDLOCK_ACCESS_FS_*
EXECUTE, WRITE_FILE, READ_FILE, READ_DIR = 1 << 0, 1 << 1, 1 << 2, 1 << 3
_MAKE_AND_REMOVE = sum(1 << i for i in range(4, 13))  # remove dir/file, make char..sym
REFER, TRUNCATE, IOCTL_DEV = 1 << 13, 1 << 14, 1 << 15
READ = EXECUTE | READ_FILE | READ_DIR
_FILE_ONLY = EXECUTE | WRITE_FILE | READ_FILE | TRUNCATE | IOCTL_DEV  # rights on a file
# LANDLOCK_ACCESS_NET_BIND_TCP, _CONNECT_TCP
_NET_TCP = 0b11


class LandlockError(OSError):
    """A step of Landlock that the kernel refused after it said it has Landlock."""


class _Attr(ctypes.Structure):
    _fields_ = [("handled_access_fs", ctypes.c_uint64),
                ("handled_access_net", ctypes.c_uint64)]  # fmt: skip


class _PathBeneath(ctypes.Structure):
    _pack_ = 1
    _fields_ = [("allowed_access", ctypes.c_uint64), ("parent_fd", ctypes.c_int32)]


_libc = None


def _c():
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(None, use_errno=True)
        _libc.syscall.restype = ctypes.c_long
    return _libc


def abi() -> int:
    """The Landlock ABI version the kernel has (0: none, or disabled at boot)."""
    try:
        r = _c().syscall(_CREATE_RULESET, None, ctypes.c_size_t(0),
                         ctypes.c_uint32(_CREATE_RULESET_VERSION))  # fmt: skip
    except (OSError, AttributeError):
        return 0
    return max(int(r), 0)


def _handled(version: int) -> int:
    fs = EXECUTE | WRITE_FILE | READ_FILE | READ_DIR | _MAKE_AND_REMOVE
    if version >= 2:
        fs |= REFER
    if version >= 3:
        fs |= TRUNCATE
    if version >= 5:
        fs |= IOCTL_DEV
    return fs


def restrict(read: list[str], write: list[str]) -> int:
    """Restrict this process (and what it starts) to reading and executing beneath
    ``read``, and to everything beneath ``write``; paths that do not exist are skipped.
    Returns the ABI used; 0 (nothing done) where the kernel has no Landlock.

    Raises
    ------
    LandlockError
        If the kernel has Landlock but refused a step.
    """
    version = abi()
    if version < 1:
        return 0
    fs = _handled(version)
    attr = _Attr(fs, _NET_TCP if version >= 4 else 0)
    size = ctypes.sizeof(_Attr) if version >= 4 else 8  # ABI < 4 knows the first field
    libc = _c()
    ruleset = libc.syscall(_CREATE_RULESET, ctypes.byref(attr), ctypes.c_size_t(size),
                           ctypes.c_uint32(0))  # fmt: skip
    if ruleset < 0:
        raise LandlockError(ctypes.get_errno(), "landlock_create_ruleset")
    try:
        for paths, access in ((read, READ), (write, fs)):
            for path in dict.fromkeys(paths):
                try:
                    fd = os.open(path, os.O_PATH | os.O_CLOEXEC)
                except OSError:
                    continue  # not there (or not ours to see): nothing to allow
                try:
                    mine = access if os.path.isdir(path) else access & _FILE_ONLY
                    rule = _PathBeneath(mine & fs, fd)
                    if libc.syscall(_ADD_RULE, ctypes.c_int(ruleset), _RULE_PATH_BENEATH,
                                    ctypes.byref(rule), ctypes.c_uint32(0)) < 0:  # fmt: skip
                        raise LandlockError(ctypes.get_errno(), f"landlock_add_rule {path}")
                finally:
                    os.close(fd)
        if libc.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) < 0:
            raise LandlockError(ctypes.get_errno(), "no_new_privs")
        if libc.syscall(_RESTRICT_SELF, ctypes.c_int(ruleset), ctypes.c_uint32(0)) < 0:
            raise LandlockError(ctypes.get_errno(), "landlock_restrict_self")
    finally:
        os.close(ruleset)
    return version
