"""index.html: written by run and report, every figure and table on it, every link
resolving inside the folder, nothing a contestant names rendered as markup; the printed
time is the footer's."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

from fdi_bench.cli import main
from fdi_bench.report.html import write_html
from fdi_bench.score.results import Results

SCEN = """
duration = 6.0
sample_period = 1e-3
[[faults]]
motor = "back"
gamma = 0.7
start = 3.0
"""

SUITE = """
version = 3
seeds = 1
calibration_seeds = 1
settling = 2.0
transition = 0.5
detectors = ["diff-residual"]
[[cases]]
scenario = "short.toml"
"""


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.links, self.tables, self.headings = [], [], 0, []
        self._in_h2 = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.images.append(a.get("src", ""))
        elif tag in ("a", "link", "script"):
            self.links.append(a.get("href") or a.get("src") or "")
        elif tag == "table":
            self.tables += 1
        elif tag == "h2":
            self._in_h2 = True

    def handle_data(self, data):
        if self._in_h2:
            self.headings.append(data)
            self._in_h2 = False


def _page(folder: Path) -> _Page:
    p = _Page()
    p.feed((folder / "index.html").read_text())
    return p


@pytest.fixture
def suite(tmp_path):
    (tmp_path / "short.toml").write_text(SCEN)
    (tmp_path / "suite.toml").write_text(SUITE)
    return tmp_path / "suite.toml"


def _run(suite, out, *extra):
    args = ["run", str(suite), "--out", str(out), "--jobs", "1", "--no-progress"]
    return main([*args, "--format", "csv", *extra])


def test_the_page_shows_every_figure_and_table_and_every_link_resolves(suite, tmp_path, capsys):
    out = tmp_path / "out"
    assert _run(suite, out) == 0
    err = capsys.readouterr().err
    page = _page(out)
    pngs = sorted(p.name for p in out.glob("*.png"))
    per_case = [p for p in pngs if p.startswith(("residuals_", "closed_loop_"))]
    # The summary figures whole, the per-case ones as thumbnails linked to the figure.
    assert per_case and sorted(page.images) == sorted(
        [p for p in pngs if p not in per_case] + [f"thumbs/{p}" for p in per_case]
    )
    assert set(pngs) <= set(page.links)
    for ref in page.images + page.links:
        if ref.startswith("#"):
            assert f'id="{ref[1:]}"' in (out / "index.html").read_text(), ref
            continue
        if ref.startswith("data:"):
            continue  # inline (the page's empty icon)
        assert "://" not in ref and (out / ref).is_file(), ref  # nothing from elsewhere
    assert {"leaderboard.md", "runs.csv", "events.json", "meta.json"} <= set(page.links)
    titles = " | ".join(page.headings)
    for part in ("The run", "Headline", "Leaderboard per group", "Figures", "Files"):
        assert part in titles
    assert page.tables >= 3  # the run, the headline, the leaderboard at least
    text = (out / "index.html").read_text()
    # Paths relative to the folder holding the results folder, none of this machine's.
    assert "fdi-bench run suite.toml --out out " in text and "numba " in text
    assert str(tmp_path) not in text and str(tmp_path) not in (out / "meta.json").read_text()
    assert "fdi-bench: suite <code>suite v3</code>" in text  # the suite's id and version
    # The time the command printed is the one in the footer and in meta.json.
    printed = float(re.search(r"; ([0-9.]+) s on 1 job", err).group(1))
    meta = json.loads((out / "meta.json").read_text())
    assert meta["total_wall_s"] == printed
    assert f"the whole command {printed:.1f} s" in (out / "leaderboard.md").read_text()


def test_report_completes_the_page_of_a_run_without_figures(suite, tmp_path, capsys):
    out = tmp_path / "out"
    assert _run(suite, out, "--no-figures") == 0
    assert (
        _page(out).images == []
        and "No figures in this folder yet" in (out / "index.html").read_text()
    )
    assert main(["report", str(out), "--format", "csv"]) == 0
    page = _page(out)
    assert page.images and set(page.links) >= {p.name for p in out.glob("*.png")}
    assert all((out / src).is_file() for src in page.images)


def test_names_from_contestants_are_escaped_on_the_page(tmp_path):
    evil = "<img src=x onerror=alert(1)>"
    run = {"case": "c", "group": "c", "seed": 0, "detector": evil, "reference": False,
           "calibration": "recalibrated", "status": "ok", "reason": "", "events": 1,
           "detected": 1, "isolated": 1, "false_alarms": 0, "healthy_minutes": 1.0,
           "false_alarms_per_min": 0.0, "auc_front": 0.9, "auc_back": 0.9,
           "us_per_sample": 0.1, "diverged": False}  # fmt: skip
    event = {"case": "c", "group": "c", "seed": 0, "detector": evil, "calibration":
             "recalibrated", "motor": "back", "start": 1.0, "end": None, "detected": True,
             "delay": 0.2, "isolated": True, "toggles": 1, "kind": "persistent",
             "isolation_delay": 0.2, "clearing_delay": None}  # fmt: skip
    res = Results("s", {"suite": "s", "notes": {evil: evil}}, runs=[run], events=[event])
    write_html(res, tmp_path)
    text = (tmp_path / "index.html").read_text()
    assert evil not in text and "&lt;img src=x onerror=alert(1)&gt;" in text
    assert _page(tmp_path).images == []


def test_the_page_and_the_leaderboard_name_each_phase_as_meta_json_does():
    from fdi_bench.report.html import _facts
    from fdi_bench.report.text import run_time

    meta = {"phases_s": {"load and check": 6.29, "calibrate thresholds": 0.12,
                         "simulate and score": 157.6, "assemble": 0.08},
            "wall_time_s": 186.75, "total_wall_s": 443.5, "jobs": 2}  # fmt: skip
    words = run_time(meta)
    assert words == ("load and check 6.3 s, calibrate thresholds 0.1 s, simulate and score "
                     "157.6 s, assemble 0.1 s, the whole command 443.5 s")  # fmt: skip
    assert ("time", f"{words}, on 2 job(s)") in _facts(meta, Path("out"))
    assert run_time({}) == "not recorded"


def test_a_rerun_of_cached_records_writes_a_folder_of_hard_links_and_says_so(
    suite, tmp_path, capsys
):
    assert _run(suite, tmp_path / "one") == 0
    capsys.readouterr()
    assert _run(suite, tmp_path / "two") == 0
    err = capsys.readouterr().err
    assert "0 computed" in err
    one, two = tmp_path / "one", tmp_path / "two"
    began = (one / "meta.json").stat().st_mtime  # after every file of the first run
    shared = new = 0
    for path in sorted(p for p in two.rglob("*") if p.is_file()):
        st = path.stat()
        shared += st.st_nlink > 1
        other = one / path.relative_to(two)
        if other.exists() and other.read_bytes() == path.read_bytes():  # one file on disk
            assert other.stat().st_ino == st.st_ino or st.st_size < 16 * 1024, path
            assert not path.is_symlink()
        if st.st_mtime > began:
            new += st.st_blocks * 512
    # Every figure, thumbnail and large record is shared; what is left is small.
    from fdi_bench.report.shared_files import MIN_BYTES

    big = {p for p in two.rglob("*") if p.is_file() and p.stat().st_size >= MIN_BYTES}
    assert {"series.npz", "residuals_short.png"} <= {p.name for p in big}
    assert all(p.stat().st_nlink > 1 for p in big)
    said = re.search(r"\(([0-9.]+) MB new on disk; (\d+) of its (\d+) files", err)
    assert said and int(said.group(2)) == shared
    assert abs(float(said.group(1)) - new / 2**20) < 0.06 and new < 400 * 1024


def test_the_page_has_contents_whose_anchors_exist_and_folds_a_long_table(tmp_path):
    from fdi_bench.report.html import OPEN_ROWS

    runs = [
        {"case": f"c{i}", "group": f"g{i}", "seed": 0, "detector": "d", "reference": False,
         "calibration": "recalibrated", "status": "ok", "reason": "", "events": 1,
         "detected": 1, "isolated": 1, "false_alarms": 0, "healthy_minutes": 1.0,
         "false_alarms_per_min": 0.0, "auc_front": 0.9, "auc_back": 0.9,
         "us_per_sample": 0.1, "diverged": False}
        for i in range(OPEN_ROWS + 5)
    ]  # fmt: skip
    write_html(Results("s", {"suite": "s"}, runs=runs, events=[]), tmp_path)
    text = (tmp_path / "index.html").read_text()
    nav = text[text.index('<nav class="contents"') : text.index("</nav>")]
    anchors = re.findall(r'href="#([^"]+)"', nav)
    assert {"run", "headline", "leaderboard", "files"} <= set(anchors)
    for a in anchors:
        assert f'id="{a}"' in text, a
    board = text[text.index('id="leaderboard"') :]
    assert board.index("<details>") < board.index("<table") < board.index("</details>")


def test_a_run_into_an_earlier_folder_removes_the_figures_it_did_not_draw(suite, tmp_path):
    out = tmp_path / "out"
    assert _run(suite, out) == 0
    stale = out / "residuals_short_faults_0_.gamma_0.7_.png"  # a name of an earlier version
    (out / "residuals_short.png").rename(stale)
    (out / "thumbs" / "residuals_short.png").rename(out / "thumbs" / stale.name)
    mine = out / "my-sketch.png"  # not named as figures are: the user's own
    mine.write_bytes(stale.read_bytes())
    assert _run(suite, out) == 0
    assert not stale.exists() and not (out / "thumbs" / stale.name).exists()
    assert mine.exists() and (out / "residuals_short.png").exists()
    page = (out / "index.html").read_text()
    assert stale.name not in page
