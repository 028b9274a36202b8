"""Writing result files so that an interruption never leaves a half-written one.

Every writer goes to a temporary file in the destination folder, flushes it to disk and
renames it over the target (``os.replace`` is atomic on POSIX and Windows).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "atomic_path",
    "write_text",
    "write_frame_csv",
    "write_frame",
    "frame_format",
    "check_writable",
    "link_or_copy",
    "file_sha256",
]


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


_COMPRESSED = {".csv.gz": "gzip", ".csv.bz2": "bz2", ".csv.xz": "xz"}


def frame_format(target: str | Path) -> tuple[str, str | None]:
    """The table format a file name asks for (``csv``, ``npz``, ``parquet``) and, if it
    cannot be written here, why not."""
    name = str(target).lower()
    if name.endswith(".csv") or name.endswith(tuple(_COMPRESSED)):
        return "csv", None
    if name.endswith(".npz"):
        return "npz", None
    if name.endswith(".parquet"):
        import importlib.util

        if not any(importlib.util.find_spec(m) for m in ("pyarrow", "fastparquet")):
            return (
                "parquet",
                "writing .parquet needs pyarrow (pip install pyarrow); or use .csv.gz or .npz",
            )
        return "parquet", None
    return "", "the file name must end in .csv, .csv.gz, .csv.bz2, .csv.xz, .npz or .parquet"


def write_frame(target: str | Path, frame) -> None:
    """Write a pandas DataFrame, atomically, in the format its name asks for: CSV (no
    index; compressed by pandas for .gz, .bz2, .xz), a NumPy ``.npz`` of one compressed
    array per column, or Parquet."""
    kind, why = frame_format(target)
    if why:
        raise ValueError(f"{target}: {why}")
    name = Path(target).name
    with atomic_path(target) as tmp:
        if kind == "csv":
            ext = next((e for e in _COMPRESSED if name.lower().endswith(e)), None)
            frame.to_csv(tmp, index=False, compression=_COMPRESSED.get(ext))
        elif kind == "npz":
            import numpy as np

            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **{str(c): frame[c].to_numpy() for c in frame.columns})
        else:
            frame.to_parquet(tmp, index=False)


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


# Why a hard link could not be made where a copy can: another file system, a file system
# without links (FAT, some network mounts), too many links to one file, no permission.
_NO_LINK = {errno.EXDEV, errno.EPERM, errno.EMLINK, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EACCES}


def link_or_copy(src: str | Path, dest: str | Path) -> bool:
    """Make ``dest`` the file ``src``, atomically: a hard link where the file system allows
    (True; no new space on disk), a copy otherwise (False). Never a symbolic link: a copy of
    a folder holding one, or a commit of it, would lose the file."""
    with atomic_path(dest) as tmp:
        try:
            os.unlink(tmp)
            os.link(src, tmp)
            return True
        except OSError as exc:
            if exc.errno not in _NO_LINK:
                raise
            shutil.copyfile(src, tmp)
            return False


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes, in hex."""
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()
