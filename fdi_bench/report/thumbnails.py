"""Small pictures of a results folder's figures, for the page's gallery: ``thumbs/NAME``.

A figure of a case is 1,000-1,800 px and about 600 kB; the page shows forty of them, so it
shows each as a thumbnail of at most :data:`SIZE` px (a 64-colour PNG of about 20 kB)
that opens the figure full size. A thumbnail is a pure function of its figure's bytes:
kept in the figure store by their SHA-256 (which the thumbnail also carries, in a PNG
text chunk: a figure changed in place, or linked from the store with an old date, never
keeps the thumbnail of another) and linked from there on a rerun.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from fdi_bench.storage import atomic_path, file_sha256, link_or_copy

__all__ = ["thumbnail", "SIZE", "FOLDER"]

SIZE = 360  # px, the longer side
FOLDER = "thumbs"
_OF = "fdi-bench figure sha256"  # a text chunk of the thumbnail: the figure it shows


def _draw(src: Path, dest: Path, digest: str) -> None:
    from PIL import Image, PngImagePlugin

    with Image.open(src) as im:
        im.draft("RGB", (SIZE, SIZE))
        small = im.convert("RGB")
    small.thumbnail((SIZE, SIZE), Image.Resampling.LANCZOS)
    info = PngImagePlugin.PngInfo()
    info.add_text(_OF, digest)
    with atomic_path(dest) as tmp:
        small.quantize(64).save(tmp, format="PNG", pnginfo=info)


def _of(path: Path) -> str | None:
    """The SHA-256 of the figure the thumbnail ``path`` was made from, if it is one."""
    from PIL import Image

    try:
        if path.is_symlink():
            return None
        with Image.open(path) as im:
            return im.text.get(_OF) if im.format == "PNG" else None
    except (OSError, ValueError, SyntaxError):  # missing, or not an image PIL can read
        return None


def thumbnail(folder: str | Path, name: str, store: str | Path | None = None) -> str:
    """The thumbnail of the figure ``folder/name``: kept if it is of the figure's bytes,
    else linked from ``store`` or made; its path relative to ``folder``."""
    folder = Path(folder)
    src, dest = folder / name, folder / FOLDER / name
    digest = file_sha256(src)
    if _of(dest) == digest:
        return f"{FOLDER}/{name}"
    kept = Path(store) / f"{digest}.png" if store is not None else None
    if kept is not None and _of(kept) == digest:
        with contextlib.suppress(OSError):
            link_or_copy(kept, dest)
            return f"{FOLDER}/{name}"
    _draw(src, dest, digest)
    if kept is not None:
        with contextlib.suppress(OSError):
            kept.parent.mkdir(parents=True, exist_ok=True)
            link_or_copy(dest, kept)
    return f"{FOLDER}/{name}"
