"""Files shared between results folders: a rerun's unchanged files are hard links to the
store's (no new space on disk), never to a stored file whose bytes changed, and the store
keeps no file that no folder holds."""

from __future__ import annotations

import errno
import os
import time

import pytest

from fdi_bench.report.shared_files import MIN_BYTES, SharedFiles
from fdi_bench.storage import link_or_copy

BIG = b"records " * (MIN_BYTES // 4)


def _folder(path, big=BIG):
    path.mkdir(parents=True)
    (path / "runs.json").write_bytes(big)
    (path / "meta.json").write_text('{"wall": 1.0}')  # small: never looked up
    (path / "sub").mkdir()
    (path / "sub" / "series.npz").write_bytes(big + b"2")
    return path


def test_a_rerun_with_the_same_files_holds_no_bytes_of_its_own_but_its_small_ones(tmp_path):
    store = SharedFiles(tmp_path / "store")
    began = time.time()
    first = store.share_folder(_folder(tmp_path / "one"), since=began)
    assert first.new_bytes >= 2 * len(BIG)  # the first holds its files: they are new
    time.sleep(0.01)
    began = time.time()
    again = store.share_folder(_folder(tmp_path / "two"), since=began)
    assert (first.files, first.shared) == (again.files, again.shared) == (3, 2)
    assert again.new_bytes == os.stat(tmp_path / "two" / "meta.json").st_blocks * 512
    for name in ("runs.json", "sub/series.npz"):
        a, b = tmp_path / "one" / name, tmp_path / "two" / name
        assert os.stat(a).st_ino == os.stat(b).st_ino and b.read_bytes() == a.read_bytes()
        assert not b.is_symlink()
    assert os.stat(tmp_path / "two" / "meta.json").st_nlink == 1


def test_a_stored_file_changed_through_a_folder_is_not_linked_into_the_next(tmp_path):
    store = SharedFiles(tmp_path / "store")
    store.share_folder(_folder(tmp_path / "one"))
    with open(tmp_path / "one" / "runs.json", "r+b") as fh:  # in place: the link is kept
        fh.write(b"EDITED")
    store.share_folder(_folder(tmp_path / "two"))
    two = tmp_path / "two" / "runs.json"
    assert two.read_bytes() == BIG  # its own bytes, not the edited ones
    assert os.stat(two).st_ino != os.stat(tmp_path / "one" / "runs.json").st_ino


def test_the_store_keeps_only_files_some_folder_still_holds(tmp_path):
    store = SharedFiles(tmp_path / "store")
    store.share_folder(_folder(tmp_path / "one"))
    (tmp_path / "one" / "runs.json").unlink()
    store.share_folder(_folder(tmp_path / "two", big=b"other " * MIN_BYTES))
    left = {p.stat().st_nlink for p in (tmp_path / "store").iterdir()}
    assert left == {2} and len(list((tmp_path / "store").iterdir())) == 3


def test_without_hard_links_the_folder_keeps_its_files_and_the_store_no_copy(
    tmp_path, monkeypatch
):
    def refuse(src, dst):
        raise OSError(errno.EXDEV, "Invalid cross-device link")

    monkeypatch.setattr(os, "link", refuse)
    store = SharedFiles(tmp_path / "store")
    got = store.share_folder(_folder(tmp_path / "one"))
    assert got.shared == 0 and got.new_bytes > len(BIG)
    assert list((tmp_path / "store").iterdir()) == []
    assert (tmp_path / "one" / "runs.json").read_bytes() == BIG


def test_link_or_copy_copies_where_links_cannot_be_made_and_raises_other_errors(
    tmp_path, monkeypatch
):
    src = tmp_path / "a"
    src.write_bytes(b"x")
    assert link_or_copy(src, tmp_path / "b") is True
    assert os.stat(tmp_path / "b").st_ino == os.stat(src).st_ino
    monkeypatch.setattr(os, "link", lambda s, d: (_ for _ in ()).throw(OSError(errno.EXDEV, "")))
    assert link_or_copy(src, tmp_path / "c") is False and (tmp_path / "c").read_bytes() == b"x"
    monkeypatch.setattr(os, "link", lambda s, d: (_ for _ in ()).throw(OSError(errno.EIO, "")))
    with pytest.raises(OSError):
        link_or_copy(src, tmp_path / "d")
    assert not (tmp_path / "d").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
