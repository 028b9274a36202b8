"""A results folder being written: never read half-written, never written by two runs.

A new folder is written under a temporary name beside it (``.NAME.XXXXXXXX.partial``)
and renamed to NAME once its records, tables and page are complete; the figures, drawn
meanwhile into a temporary folder of their own (:meth:`ResultsFolder.scratch`), go into
the renamed folder after that. A run that ends before leaves no folder (its temporary
ones are removed, or, after ``kill -9``, by the next run into NAME). An existing folder
(``--resume``, or ``--out`` on an earlier run's folder) is written in place: from before
its first changed file until the run completes, its ``meta.json`` and its page say that
it is incomplete (:data:`INCOMPLETE`); so do those of a new folder between its rename and
its figures. One run at a time writes a folder: each holds an exclusive ``flock`` on
``.NAME.lock`` beside it, and a second is refused (:class:`FolderLocked`). A signal
(:mod:`fdi_bench.interrupts`) never stops a step halfway: the lock taken and recorded,
a temporary folder made and remembered, the rename done.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import glob
import hashlib
import html
import json
import os
import shutil
import tempfile
from pathlib import Path

from fdi_bench.interrupts import deferred
from fdi_bench.storage import check_writable, write_text
from fdi_bench.validation import cut

__all__ = ["ResultsFolder", "FolderBusy", "FolderLocked", "INCOMPLETE", "mark_incomplete"]

# What ``meta.json`` (key ``incomplete``) and the page say while a run writes the folder.
INCOMPLETE = (
    "the run writing this folder has not finished (it is still running, or it was "
    "interrupted): its files may mix those of that run and of an earlier one, and figures "
    "may be missing; run the same command again to complete it"
)


class FolderBusy(Exception):
    """Another run is writing the folder, or it cannot be written; one line says which."""


class FolderLocked(FolderBusy):
    """Another run is writing the folder (it holds its lock)."""


def _stem(name: str) -> str:
    """``name``, or a short hash of it where the temporary name would pass 255 bytes."""
    if len(name.encode()) <= 200:
        return name
    return hashlib.sha256(name.encode()).hexdigest()[:16]


class ResultsFolder:
    """The results folder ``target``, locked for this run; use as a context manager.

    :meth:`begin` gives the folder to write the results into, :meth:`publish` puts them
    under ``target``; leaving the block releases the lock and removes what was not
    published. Raises :class:`FolderBusy` if another run holds the folder.
    """

    def __init__(self, target: str | Path):
        final = Path(os.path.abspath(target))
        self._shown = shown = cut(str(target))  # in messages: a path may be any length
        if final.parent == final:
            raise FolderBusy(f"{shown}: a file system's root is not a results folder")
        for part in final.parts:  # before any look at it: the system would refuse it
            if len(part.encode()) > 255:
                raise FolderBusy(
                    f"{shown}: a name of {len(part.encode())} bytes, over the 255 a file "
                    "system allows"
                )
        if final.exists() and not final.is_dir():
            raise FolderBusy(
                f"{shown}: cannot write there ({cut(str(final))} exists and is not a directory)"
            )
        why = check_writable(final if final.is_dir() else final.parent, directory=True)
        if why:
            raise FolderBusy(f"{shown}: cannot write there ({why})")
        self.target, self.final = str(target), final
        self._tmp: Path | None = None
        self._scratch: list[Path] = []
        self._lock_path = final.parent / f".{_stem(final.name)}.lock"
        self._lock: int | None = None
        with deferred():  # a signal meanwhile: raised once the lock is held or released
            self._lock = self._acquire()
            try:
                self._sweep()
            except BaseException:
                self._release()
                raise

    # the lock -----------------------------------------------------------------------

    def _acquire(self) -> int | None:
        while True:
            fd = os.open(self._lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 32).decode(errors="replace").strip()
                os.close(fd)
                who = f" (pid {holder})" if holder.isdigit() else ""
                raise FolderLocked(
                    f"{self._shown}: another fdi-bench run{who} is writing this folder; wait "
                    "for it to end, or give another --out"
                ) from None
            except OSError:  # a file system without locks: the run goes on unlocked
                os.close(fd)
                return None
            try:  # the run that held it may have removed it between our open and lock
                same = os.stat(self._lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                return fd
            os.close(fd)

    def _release(self) -> None:
        if self._lock is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self._lock_path)  # while still held: no one locks a removed file
        os.close(self._lock)
        self._lock = None

    def _sweep(self) -> None:
        """Remove temporary folders of NAME that earlier runs left (``kill -9``): only the
        holder of the lock writes one, so none is in use."""
        pattern = f".{glob.escape(_stem(self.final.name))}.*.partial"
        for p in self.final.parent.glob(pattern):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)

    # writing ------------------------------------------------------------------------

    def begin(self) -> Path:
        """The folder to write the results into now: a temporary one beside ``target``, or
        ``target`` itself if it exists already (then marked incomplete first)."""
        if self.final.is_dir():
            mark_incomplete(self.final)
            return self.final
        with deferred():  # made and remembered (for its removal) at once
            self._tmp = self._mkdtemp()
        return self._tmp

    def _mkdtemp(self) -> Path:
        tmp = Path(
            tempfile.mkdtemp(prefix=f".{_stem(self.final.name)}.", suffix=".partial",
                             dir=self.final.parent)
        )  # fmt: skip
        umask = os.umask(0)  # mkdtemp makes it 0700; a results folder is as mkdir makes it
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)
        return tmp

    def scratch(self) -> Path:
        """A temporary folder beside ``target`` for files that join it once it is
        published (:meth:`bring`): the figures, drawn while the tables are written."""
        with deferred():
            tmp = self._mkdtemp()
            self._scratch.append(tmp)
        return tmp

    def bring(self, paths) -> list[Path]:
        """Move ``paths`` (files in a :meth:`scratch` folder) into the published folder,
        each at once; returns where they are now."""
        moved = []
        for p in paths:
            dest = self.final / Path(p).name
            os.replace(p, dest)
            moved.append(dest)
        return moved

    def publish(self) -> Path:
        """Put what was written under ``target``; returns it."""
        with deferred():  # published, or still the temporary folder to remove
            tmp = self._tmp
            if tmp is None:
                return self.final
            try:
                os.rename(tmp, self.final)  # atomic: the whole folder appears at once
            except OSError as exc:
                if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                    raise
                # Made meanwhile (a --cache-dir inside it): the files join it one by one.
                for f in sorted(tmp.iterdir()):
                    os.replace(f, self.final / f.name)
                tmp.rmdir()
            self._tmp = None
        return self.final

    def close(self) -> None:
        """Remove what was not published and release the lock."""
        with deferred():
            try:
                for tmp in [self._tmp, *self._scratch]:
                    if tmp is not None:
                        shutil.rmtree(tmp, ignore_errors=True)
                self._tmp, self._scratch = None, []
            finally:
                self._release()

    def __enter__(self) -> ResultsFolder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_BANNER = '<p class="incomplete"><b>Incomplete:</b> {}.</p>\n'


def mark_incomplete(folder: Path) -> None:
    """Say in ``folder``'s ``meta.json`` and page that a run is writing it (:data:`INCOMPLETE`)."""
    meta_path = folder / "meta.json"
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        meta = None
    if isinstance(meta, dict) and meta.get("incomplete") != INCOMPLETE:
        meta["incomplete"] = INCOMPLETE
        write_text(meta_path, json.dumps(meta, indent=1, default=str) + "\n")
    page_path = folder / "index.html"
    try:
        page = page_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return
    at = page.find("<body>")
    if at < 0 or 'class="incomplete"' in page:
        return
    at += len("<body>") + page[at + len("<body>") :].startswith("\n")
    write_text(page_path, page[:at] + _BANNER.format(html.escape(INCOMPLETE)) + page[at:])
