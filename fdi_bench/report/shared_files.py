"""Files that results folders share: a rerun's unchanged records cost no space on disk.

A rerun whose records all come from the record store writes the same ``runs.json``,
``series.npz``, ``curves.json``, ... as the run before it. Once a folder is written, each
of its larger files is looked up by the SHA-256 of its bytes in a store of such files
(``<cache>/result-files``); where an equal file is stored, the folder's file is replaced by
a hard link to it (atomically: a reader sees the same bytes before and after), and where
none is, the folder's file is linked into the store for the next run. Hard links, not
symbolic ones: a copy of the folder, or a commit of it, holds real files. Where the file
system has no hard links (or the store is on another one) nothing is shared.

A stored file is checked against its name before a folder links to it (a folder's file
edited in place, by an editor that keeps the links, changes the stored one too), and one
no results folder holds any more (a single link left) is removed at the end of a sharing.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path

from fdi_bench.storage import file_sha256, link_or_copy

__all__ = ["SharedFiles", "Shared", "shared_files_dir"]

# Smaller files are not worth a look-up (the page and meta.json differ on every run).
MIN_BYTES = 16 * 1024


def shared_files_dir() -> Path:
    """The store of the user cache that results folders share files through."""
    from fdi_bench.resources import cache_dir

    return cache_dir() / "result-files"


@dataclass
class Shared:
    """What a sharing found: files in the folder, those that are hard links shared with
    the cache's stores (and so with other results folders), and the bytes on disk of the
    files the run wrote anew (not linked to a file stored before it began)."""

    files: int = 0
    shared: int = 0
    new_bytes: int = 0

    def describe(self) -> str:
        return (
            f"{self.new_bytes / 2**20:.1f} MB new on disk; {self.shared} of its "
            f"{self.files} files are hard links to the cache's stores"
        )


class SharedFiles:
    """The store under ``folder``."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)

    def _entry(self, digest: str, suffix: str) -> Path:
        return self.folder / f"{digest}{suffix}"

    def share(self, path: Path) -> bool:
        """Replace ``path`` by a hard link to a stored equal file, or store it: whether it
        is now a file shared with the store."""
        digest = file_sha256(path)
        entry = self._entry(digest, path.suffix)
        try:
            st = os.lstat(entry)
        except FileNotFoundError:
            st = None
        if st is not None and (not stat.S_ISREG(st.st_mode) or file_sha256(entry) != digest):
            entry.unlink()  # damaged, or changed through a folder's link: not this content
            st = None
        if st is None:
            self.folder.mkdir(parents=True, exist_ok=True)
            return link_or_copy(path, entry) or _unlink_copy(entry)
        if st.st_ino == os.stat(path).st_ino:
            return True
        return link_or_copy(entry, path)

    def prune(self) -> None:
        """Remove the stored files that no results folder links to any more."""
        try:
            entries = list(os.scandir(self.folder))
        except OSError:  # no store yet, or one this user cannot read: nothing to prune
            return
        for e in entries:
            try:
                if e.is_file(follow_symlinks=False) and e.stat(follow_symlinks=False).st_nlink < 2:
                    os.unlink(e.path)
            except OSError:
                pass

    def share_folder(self, folder: str | Path, since: float = 0.0) -> Shared:
        """Share the larger files of the results folder ``folder`` (its subfolders too),
        prune the store, and say what it holds; a file modified at or after ``since``
        (the run's start, a :func:`time.time`) is new on disk, one linked to a file the
        stores held before is not (a link keeps the stored file's time)."""
        out = Shared()
        for path in sorted(Path(folder).rglob("*")):
            try:
                st = path.lstat()
                if not stat.S_ISREG(st.st_mode):
                    continue
                out.files += 1
                # One already linked elsewhere (a figure from the figure store) is shared.
                if st.st_nlink < 2 and st.st_size >= MIN_BYTES:
                    self.share(path)
                    st = path.lstat()
            except OSError:
                continue  # a file that could not be shared stays as it is
            out.shared += st.st_nlink > 1
            if st.st_mtime >= since:
                out.new_bytes += st.st_blocks * 512
        self.prune()
        return out


def _unlink_copy(entry: Path) -> bool:
    """A store on another file system than the folder holds copies nobody shares."""
    entry.unlink(missing_ok=True)
    return False
