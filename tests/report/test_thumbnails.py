"""Thumbnails of the page's gallery: small, of the figure they stand for, linked from the
store on a rerun, made again when the figure changes."""

from __future__ import annotations

import os

import numpy as np
from PIL import Image

from fdi_bench.report.thumbnails import SIZE, thumbnail


def _figure(path, colour):
    a = np.zeros((1200, 900, 4), np.uint8)
    a[..., :3], a[..., 3] = colour, 255
    Image.fromarray(a, "RGBA").save(path)


def test_a_thumbnail_is_at_most_size_pixels_and_shows_the_figure(tmp_path):
    _figure(tmp_path / "residuals_a.png", (200, 30, 30))
    rel = thumbnail(tmp_path, "residuals_a.png")
    assert rel == "thumbs/residuals_a.png"
    with Image.open(tmp_path / rel) as im:
        assert max(im.size) == SIZE and abs(im.size[0] / im.size[1] - 0.75) < 0.01
        r, g, b = im.convert("RGB").getpixel((10, 10))
    assert r > 150 and g < 80 and b < 80


def test_a_rerun_links_the_stored_thumbnail_and_a_changed_figure_gets_a_new_one(tmp_path):
    store = tmp_path / "store"
    for name in ("one", "two"):
        (tmp_path / name).mkdir()
        _figure(tmp_path / name / "f.png", (0, 0, 255))
        thumbnail(tmp_path / name, "f.png", store)
    one, two = (os.stat(tmp_path / n / "thumbs" / "f.png") for n in ("one", "two"))
    assert one.st_ino == two.st_ino and one.st_nlink == 3  # both folders and the store
    _figure(tmp_path / "two" / "f.png", (0, 255, 0))
    old = two.st_mtime - 100  # a figure linked from the store keeps the store's date
    os.utime(tmp_path / "two" / "f.png", (old, old))
    thumbnail(tmp_path / "two", "f.png", store)
    with Image.open(tmp_path / "two" / "thumbs" / "f.png") as im:
        assert im.convert("RGB").getpixel((5, 5))[1] > 200  # the green figure's
    with Image.open(tmp_path / "one" / "thumbs" / "f.png") as im:
        assert im.convert("RGB").getpixel((5, 5))[2] > 200  # the first is untouched
