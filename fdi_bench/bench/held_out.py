"""The secret salt of a held-out run: where it comes from, and where it must not be.

A salt on the command line is readable by every process of the machine
(``/proc/<pid>/cmdline``), so it comes from a file or from the environment variable
:data:`SALT_ENV`, which is removed (and its bytes in the process's original environment
overwritten) before any child process starts: neither the fork server nor a contestant
inherits it. A run without a given salt draws one at random. It is written into the
results only when the run has ended.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

from fdi_bench.sim.randomness import SALT_BITS, parse_salt

__all__ = [
    "SALT_ENV",
    "SALT_FILE",
    "SALT_ON_COMMAND_LINE",
    "SaltError",
    "new_salt",
    "take_salt",
    "check_salt",
]

SALT_ENV = "FDI_BENCH_HELD_OUT_SALT"
SALT_FILE = "held-out-salt"  # in the results folder, once the run has ended
_MAX_SALT_FILE = 4096


# What a salt given as an argument is told (``run --held-out 4242``).
SALT_ON_COMMAND_LINE = (
    "--held-out takes no value: a salt on the command line is readable by every process "
    "of this machine; put it in a file (--held-out-salt-file FILE) or in "
    "FDI_BENCH_HELD_OUT_SALT"
)


class SaltError(ValueError):
    """A salt that cannot be used: the message names where it came from."""


def new_salt() -> str:
    """A random salt of :data:`SALT_BITS` bits, as hexadecimal digits."""
    return secrets.token_hex(SALT_BITS // 8)


def check_salt(text: str, where: str) -> str:
    """``text`` as a salt's canonical hexadecimal digits, or a SaltError naming ``where``."""
    try:
        parse_salt(text)
    except ValueError as exc:
        raise SaltError(f"{where}: the held-out salt {exc}") from None
    return "".join(text.split()).lower().removeprefix("0x")


def take_salt(path: str | None) -> str | None:
    """The salt given for this run: read from ``path``, or taken out of the environment
    (removed there, its bytes overwritten), or None if neither gives one.

    Raises
    ------
    SaltError
        If both give one, the file cannot be read, or the salt is not one.
    """
    env = _pop_env(SALT_ENV)
    if path is not None and env is not None:
        raise SaltError(f"--held-out-salt-file and {SALT_ENV} both give a salt: give one")
    if env is not None:
        return check_salt(env, SALT_ENV)
    if path is None:
        return None
    p = Path(path)
    try:
        if not p.is_file():
            raise SaltError(f"--held-out-salt-file {path}: not a regular file")
        with open(p, "rb") as f:
            data = f.read(_MAX_SALT_FILE + 1)
    except OSError as exc:
        raise SaltError(f"--held-out-salt-file {path}: {exc.strerror or exc}") from None
    if len(data) > _MAX_SALT_FILE:
        raise SaltError(f"--held-out-salt-file {path}: over {_MAX_SALT_FILE} bytes")
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        raise SaltError(f"--held-out-salt-file {path}: not ASCII text") from None
    return check_salt(text, f"--held-out-salt-file {path}")


def _pop_env(name: str) -> str | None:
    """Remove ``name`` from the environment, and its ``NAME=value`` from the process's
    original environment block (``/proc/<pid>/environ`` shows that block, which
    unsetting a variable leaves as it was)."""
    value = os.environ.pop(name, None)
    if value is None:
        return None
    try:
        fields = open("/proc/self/stat").read().rsplit(")", 1)[1].split()
        start, end = int(fields[-3]), int(fields[-2])  # env_start, env_end
        with open("/proc/self/mem", "r+b", buffering=0) as mem:
            mem.seek(start)
            block = mem.read(end - start)
            key = name.encode() + b"="
            at = 0 if block.startswith(key) else block.find(b"\0" + key) + 1
            if at > 0 or block.startswith(key):
                stop = block.find(b"\0", at)
                stop = len(block) if stop < 0 else stop
                mem.seek(start + at)
                mem.write(b"\0" * (stop - at))
    except (OSError, ValueError, IndexError):  # no /proc: the variable is unset at least
        pass
    return value
