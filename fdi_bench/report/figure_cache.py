"""Figures already drawn: a content-addressed store of PNG files in the user cache.

A figure is a pure function of what it is drawn from, so it is keyed by a hash of the
drawing function's name, its inputs (arrays, tables, labels; never the output path), the
source of the figure code (the report's, and the module that defines the drawing function
or names its plant's report content, such as a plant's report module) and the matplotlib
version. A rerun whose records are all in the
store then links its figures (hard links: no new space on disk; copies where the file
system has none) instead of drawing them; a figure whose inputs changed (a new detector's
residuals) is drawn again. An entry that is not a regular PNG file with the content its
``KEY.sha256`` names is drawn again and replaced.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd

from fdi_bench.storage import file_sha256, link_or_copy, write_text

__all__ = ["FigureCache", "figure_key"]

_PNG = b"\x89PNG\r\n\x1a\n"


@functools.cache
def _code(*modules: str) -> bytes:
    """The hash of the figure code: the report's figure modules, the signal spec and
    faults they draw, and ``modules`` (dotted names: a plant's report module)."""
    import matplotlib

    here = Path(__file__).resolve().parent
    h = hashlib.sha256(matplotlib.__version__.encode())
    for name in ("figures.py", "figure_cache.py", "sections.py", "../sim/signals.py",
                 "../sim/faults.py"):  # fmt: skip
        h.update((here / name).read_bytes())
    for module in modules:
        h.update(module.encode())
        h.update(_source(module))
    return h.digest()


def _source(module: str) -> bytes:
    """The source of the module named ``module`` (empty if it has no file)."""
    try:
        found = importlib.util.find_spec(module)
    except (ImportError, ValueError):  # __main__, say: no source to key on
        return b""
    origin = found.origin if found is not None else None
    return Path(origin).read_bytes() if origin and origin.endswith(".py") else b""


def _feed(h, value) -> None:
    """Hash ``value`` (arrays, frames, containers, plain values) into ``h``; paths are the
    figure's destination, not its content, and are skipped."""
    if isinstance(value, Path):
        return
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        h.update(f"a{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    elif isinstance(value, pd.DataFrame):
        h.update(repr(list(value.columns)).encode())
        h.update(pd.util.hash_pandas_object(value, index=False).to_numpy().tobytes())
    elif isinstance(value, dict):
        h.update(b"{")
        for k in sorted(value, key=repr):
            _feed(h, k)
            _feed(h, value[k])
        h.update(b"}")
    elif isinstance(value, list | tuple):
        h.update(b"[")
        for v in value:
            _feed(h, v)
        h.update(b"]")
    else:  # numbers, strings, SeriesKey, FaultEvent: their repr is their content
        h.update(repr(value).encode())


def figure_key(fn, args: tuple, kwargs: dict, modules: tuple[str, ...] = ()) -> str:
    """The content key of one figure drawn by ``fn(*args, **kwargs)``.

    Parameters
    ----------
    fn : callable
        The drawing function; the source of its module is part of the key.
    args, kwargs : tuple, dict
        Its inputs (paths skipped).
    modules : tuple of str
        More modules whose source the figure depends on (the results' plant's report
        module).

    Returns
    -------
    str
        32 hexadecimal digits.
    """
    h = hashlib.sha256(_code(*dict.fromkeys((*modules, fn.__module__))))
    h.update(f"{fn.__module__}.{fn.__qualname__}".encode())
    _feed(h, list(args))
    _feed(h, kwargs)
    return h.hexdigest()[:32]


class FigureCache:
    """PNG files under ``folder``, by content key."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)

    def _path(self, key: str) -> Path:
        return self.folder / f"{key}.png"

    def fetch(self, key: str, dest: str | Path) -> bool:
        """Make ``dest`` the figure ``key`` if it is stored and sound: a hard link to the
        store's file where the file system allows, a copy otherwise."""
        path = self._path(key)
        try:
            if path.is_symlink() or not path.is_file():
                return False
            with open(path, "rb") as fh:
                if fh.read(len(_PNG)) != _PNG:
                    return False
            # A results folder shares the file: one edited there in place (an editor that
            # keeps the links) must not be handed to the next run as this figure.
            if self._sum(key).read_text().strip() != file_sha256(path):
                return False
            link_or_copy(path, dest)
        except OSError:
            return False
        return True

    def _sum(self, key: str) -> Path:
        return self.folder / f"{key}.sha256"

    def store(self, key: str, src: str | Path) -> None:
        """Keep the figure drawn at ``src``, by a hard link where the file system allows
        (a failure to store is not an error)."""
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            dest = self._path(key)
            if dest.is_symlink():
                dest.unlink()
            write_text(self._sum(key), file_sha256(src) + "\n")
            link_or_copy(src, dest)
        except OSError:
            pass
