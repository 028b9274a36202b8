"""Small pictures of a results folder's figures, for the page's gallery: ``thumbs/NAME``.

A figure of a case is 1,000-1,800 px and about 600 kB; the page shows forty of them, so it
shows each as a thumbnail of at most :data:`SIZE` px (a 64-colour PNG of about 20 kB)
that opens the figure full size. A thumbnail is a pure function of its figure's bytes:
kept in the figure store by their SHA-256 and linked from there on a rerun.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from fdi_bench.storage import atomic_path, file_sha256, link_or_copy

__all__ = ["thumbnail", "SIZE", "FOLDER"]

SIZE = 360  # px, the longer side
FOLDER = "thumbs"
_PNG = b"\x89PNG\r\n\x1a\n"


def _draw(src: Path, dest: Path) -> None:
    from PIL import Image

    with Image.open(src) as im:
        im.draft("RGB", (SIZE, SIZE))
        small = im.convert("RGB")
    small.thumbnail((SIZE, SIZE), Image.Resampling.LANCZOS)
    with atomic_path(dest) as tmp:
        small.quantize(64).save(tmp, format="PNG")


def thumbnail(folder: str | Path, name: str, store: str | Path | None = None) -> str:
    """The thumbnail of the figure ``folder/name``, made (or linked from ``store``) if
    missing or older than the figure; its path relative to ``folder``."""
    folder = Path(folder)
    src, dest = folder / name, folder / FOLDER / name
    with contextlib.suppress(OSError):
        if dest.stat().st_mtime >= src.stat().st_mtime and dest.stat().st_size > 0:
            return f"{FOLDER}/{name}"
    kept = Path(store) / f"{file_sha256(src)}.png" if store is not None else None
    if kept is not None:
        with contextlib.suppress(OSError):
            if not kept.is_symlink() and kept.read_bytes()[: len(_PNG)] == _PNG:
                link_or_copy(kept, dest)
                return f"{FOLDER}/{name}"
    _draw(src, dest)
    if kept is not None:
        with contextlib.suppress(OSError):
            kept.parent.mkdir(parents=True, exist_ok=True)
            link_or_copy(dest, kept)
    return f"{FOLDER}/{name}"
