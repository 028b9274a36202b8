"""Writing result files so that an interruption never leaves a half-written one.

Every writer goes to a temporary file in the destination folder, flushes it to disk and
renames it over the target (``os.replace`` is atomic on POSIX and Windows).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_path", "write_text", "write_frame_csv", "check_writable"]


@contextlib.contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on success it replaces ``target``."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    # The writer's pid is in the name: a later run removes only temporaries whose writer
    # is gone (see fdi_bench.scale.store), never those of a run still writing.
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp", dir=target.parent
    )
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp creates 0600; give the result the permissions a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text(target: str | Path, text: str) -> None:
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_frame_csv(target: str | Path, frame) -> None:
    """Write a pandas DataFrame as CSV (no index), atomically."""
    with atomic_path(target) as tmp:
        frame.to_csv(tmp, index=False)


def check_writable(target: str | Path, *, directory: bool = False) -> str | None:
    """Why ``target`` (a file, or a folder with ``directory=True``) cannot be written, or
    None if it can. Creates the folder it would be written in, and probes it with a file."""
    target = Path(target)
    for part in target.parts:
        if len(part.encode()) > 255:  # what most file systems allow for one name
            return f"a name of {len(part.encode())} bytes, over the 255 a file system allows"
    folder = target if directory else (target.parent if str(target.parent) else Path("."))
    if directory and target.exists() and not target.is_dir():
        return f"{target} exists and is not a directory"
    if not directory and target.is_dir():
        return f"{target} is a directory"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return None
