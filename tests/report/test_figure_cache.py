"""The figure store: a rerun copies the figures it drew, a changed input draws its figure
again, a damaged entry is drawn again."""

from __future__ import annotations

import numpy as np

from fdi_bench.report.figures import make_figures
from fdi_bench.score.results import Results, SeriesKey


def _results(scale: float = 1.0) -> Results:
    t = np.linspace(0.0, 10.0, 400)
    series = {}
    for case in ("a", "b"):
        series[SeriesKey("time", case)] = t
        series[SeriesKey("events", case)] = np.array([[5.0, -1.0, 1.0]])
        series[SeriesKey("states", case)] = np.zeros((400, 3))
        series[SeriesKey("inputs", case)] = np.zeros((400, 2))
        k = scale if case == "b" else 1.0
        series[SeriesKey("scores", case, "d")] = k * np.outer(t > 5.0, [0.1, 2.0])
        series[SeriesKey("thr", case, "d")] = np.array([1.0, 1.0])
    return Results("s", {"detectors": ["d"], "seeds": [0]}, series=series)


def test_a_rerun_copies_every_figure_and_the_files_are_the_same(tmp_path):
    store = tmp_path / "store"
    first, again = {}, {}
    paths = make_figures(_results(), tmp_path / "one", stats=first, cache=store)
    assert first["drawn"] == len(paths) == 4 and first["reused"] == 0  # 2 residuals, 2 loops
    copies = make_figures(_results(), tmp_path / "two", stats=again, cache=store)
    assert again == {"cpu_s": 0, "drawn": 0, "reused": 4}
    assert [p.name for p in copies] == [p.name for p in paths]
    for p, q in zip(paths, copies, strict=True):
        assert p.read_bytes() == q.read_bytes()


def test_only_the_figure_whose_input_changed_is_drawn_again(tmp_path):
    store = tmp_path / "store"
    make_figures(_results(), tmp_path / "one", cache=store)
    stats = {}
    make_figures(_results(scale=3.0), tmp_path / "two", stats=stats, cache=store)
    assert (stats["drawn"], stats["reused"]) == (1, 3)  # residuals of case b only


def test_a_damaged_or_linked_entry_is_drawn_again_and_replaced(tmp_path):
    store = tmp_path / "store"
    make_figures(_results(), tmp_path / "one", cache=store)
    entries = sorted(store.glob("*.png"))
    # The copy is taken first: the folder's figures are hard links to the entries.
    outside = tmp_path / "outside.png"
    outside.write_bytes((tmp_path / "one" / "residuals_a.png").read_bytes())
    entries[0].write_bytes(b"not a png")
    entries[1].unlink()
    entries[1].symlink_to(outside)
    stats = {}
    make_figures(_results(), tmp_path / "two", stats=stats, cache=store)
    assert (stats["drawn"], stats["reused"]) == (2, 2)
    assert entries[0].read_bytes().startswith(b"\x89PNG")
    assert not entries[1].is_symlink() and outside.read_bytes().startswith(b"\x89PNG")


def test_without_the_store_everything_is_drawn(tmp_path):
    stats = {}
    make_figures(_results(), tmp_path / "one", stats=stats, cache=False)
    make_figures(_results(), tmp_path / "two", stats=stats, cache=False)
    assert (stats["drawn"], stats["reused"]) == (4, 0)


def test_figures_begun_in_workers_while_the_caller_works_are_the_files_drawn_in_process(
    tmp_path,
):
    from fdi_bench.report.figures import start_figures

    drawing = start_figures(_results(), tmp_path / "pool", jobs=2, cache=False)
    (tmp_path / "meanwhile.txt").write_text("the tables")  # the caller goes on
    stats: dict = {}
    pooled = drawing.result(stats)
    alone = make_figures(_results(), tmp_path / "alone", jobs=1, cache=False)
    assert stats["drawn"] == len(pooled) == len(alone) == 4 and stats["cpu_s"] > 0
    assert [p.name for p in pooled] == [p.name for p in alone]


def test_cancelled_figures_leave_no_worker_process_behind(tmp_path):
    import multiprocessing

    from fdi_bench.report.figures import start_figures

    drawing = start_figures(_results(), tmp_path / "x", jobs=2, cache=False)
    drawing.cancel()
    drawing.cancel()  # twice is harmless (an interrupt after an error, say)
    for child in multiprocessing.active_children():
        child.join(10)
    assert not [c for c in multiprocessing.active_children() if c.is_alive()]


def test_a_figure_edited_in_place_through_a_folder_is_drawn_again_not_linked(tmp_path):
    """A reused figure is a hard link to the store's entry: an edit that keeps the file
    (and its PNG signature) changes the entry too, and the next run must not hand it on."""
    store = tmp_path / "store"
    make_figures(_results(), tmp_path / "one", cache=store)
    edited = tmp_path / "one" / "residuals_a.png"
    assert edited.stat().st_nlink > 1  # one file with the store's entry
    with open(edited, "r+b") as fh:  # in place, as an editor that keeps links writes
        fh.seek(100)
        fh.write(b"EDITED")
    stats = {}
    make_figures(_results(), tmp_path / "two", stats=stats, cache=store)
    assert (stats["drawn"], stats["reused"]) == (1, 3)
    again = (tmp_path / "two" / "residuals_a.png").read_bytes()
    assert b"EDITED" not in again and again.startswith(b"\x89PNG")
