"""Names cannot collide or forge: a contestant that reports a rival's name, a reference's,
markup or a newline neither ends the run nor changes another row, and every table it
appears in (Markdown, HTML, CSV, the terminal's) keeps its shape.

The hostile plug-ins are in tests/hostile_detectors/names.py; each is listed before the
honest detector whose name it copies, so that the order of the list cannot be what keeps
the honest name.
"""

import csv
import io
import json
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

from fdi_bench.bench.harness import run_suite
from fdi_bench.bench.suite import load_suite
from fdi_bench.bench.tasks import TIMING_FIELDS
from fdi_bench.cli import main
from fdi_bench.detect.registry import DetectorSpecError
from fdi_bench.report.render import render
from fdi_bench.report.text import format_table
from fdi_bench.sandbox.names import name_problem, unique_names

from .test_sandbox import SCEN  # the same short back-motor fault

HOSTILE = Path(__file__).parents[1] / "hostile_detectors"
MARKUP = "a|b<b>x</b>[l](http://x)"
GROUP = "back | <i>g</i> [l](http://y)"  # a group label with markup, from the suite file

SUITE = f"""
seeds = 1
calibration_seeds = 1
settling = 8.0
transition = 1.0
evaluators = ["cusum"]

[[cases]]
scenario = "back.toml"
group = "{GROUP}"
"""

# spec -> the row name it must end with (None: refused at load, with this reason)
HOSTILES = {
    "names:TakesARivalsName": "diff-residual~2",
    "names:TakesTheOraclesName": "oracle~2",
    "names:MarksUp": MARKUP,
    "names:SplitsTheRow": None,
    "names:ForgesAnEvaluatorRow": None,
}
HONEST = ("diff-residual", "diff-residual + cusum", "oracle", "no-alarm")
_WHO = set(TIMING_FIELDS)  # who ran and how long it took, not what was measured


@pytest.fixture(scope="module")
def suite_path(tmp_path_factory):
    d = tmp_path_factory.mktemp("names")
    (d / "back.toml").write_text(SCEN)
    (d / "suite.toml").write_text(SUITE)
    return d / "suite.toml"


@pytest.fixture(scope="module")
def runs(suite_path, tmp_path_factory):
    """(honest run, run with the hostile names listed first, its rendered folder, the
    honest run's folder)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(HOSTILE))
        suite = load_suite(suite_path)
        honest = run_suite(suite, detectors=["diff-residual"], timeout=2.0, progress=False)
        specs = [*HOSTILES, "diff-residual"]
        hostile = run_suite(suite, detectors=specs, timeout=2.0, progress=False)
    out, ref = tmp_path_factory.mktemp("hostile-out"), tmp_path_factory.mktemp("honest-out")
    render(hostile, out, figures=False)
    render(honest, ref, figures=False)
    return honest, hostile, out, ref


def _rows(records: list[dict], name: str) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in _WHO}
            for r in records if r["detector"] == name]  # fmt: skip


def test_copied_names_are_made_unique_and_the_run_goes_on(runs):
    _, hostile, _, _ = runs
    names = {r["detector"] for r in hostile.runs}
    for spec, name in HOSTILES.items():
        if name is not None:
            assert name in names and f"{name} + cusum" in names, spec
    assert set(HONEST) <= names
    status = {r["detector"]: (r["status"], r["reason"]) for r in hostile.runs}
    assert status["names:SplitsTheRow"][0] == "failed-to-load"
    assert "printable ASCII on one line" in status["names:SplitsTheRow"][1]
    assert status["names:ForgesAnEvaluatorRow"][0] == "failed-to-load"
    assert "' + '" in status["names:ForgesAnEvaluatorRow"][1]


def test_the_honest_rows_are_bit_identical_to_a_run_without_the_hostile_names(runs):
    honest, hostile, _, _ = runs
    for name in HONEST:
        for table in ("runs", "events", "thresholds"):
            expected = _rows(getattr(honest, table), name)
            assert _rows(getattr(hostile, table), name) == expected, (name, table)
        assert _rows(honest.runs, name), name
    # The copy's rows are its own (it scores the angles): had they been merged with the
    # honest ones, the honest rows above would differ.
    copy = _rows(hostile.runs, "diff-residual~2")
    assert copy and copy[0]["auc_back"] != _rows(honest.runs, "diff-residual")[0]["auc_back"]


# -- Markdown, read by the rules of GitHub's tables and CommonMark's inline syntax --------


def _cells(line: str) -> list[str]:
    """A table row's cells: a `|` ends a cell unless a backslash escapes it (GFM, where
    that holds inside code spans too)."""
    cells, cur, i = [], "", 0
    while i < len(line):
        if line[i] == "\\":
            cur, i = cur + line[i : i + 2], i + 2
            continue
        if line[i] == "|":
            cells.append(cur)
            cur = ""
        else:
            cur += line[i]
        i += 1
    cells.append(cur)
    return [c.strip() for c in cells[1:-1]]  # the outer pipes open and close the row


def _unescape(cell: str) -> str:
    """A cell's text as it renders: a backslash before ASCII punctuation is dropped."""
    return re.sub(r"\\([!-/:-@\[-`{-~])", r"\1", cell)


def _outside_code(line: str) -> str:
    """``line`` without its code spans and escaped characters: what can still be markup."""
    line = re.sub(r"\\[!-/:-@\[-`{-~]", "", line)
    return re.sub(r"(`+).+?(?<!`)\1(?!`)", "", line)


def test_every_markdown_table_keeps_its_columns_and_names_render_as_themselves(runs):
    _, _, out, _ = runs
    lines = (out / "leaderboard.md").read_text().splitlines()
    tables, current = [], []
    for line in [*lines, ""]:
        if line.startswith("|"):
            current.append(line)
        elif current:
            tables.append(current)
            current = []
    assert len(tables) >= 4
    seen = set()
    for table in tables:
        widths = {len(_cells(row)) for row in table}
        assert len(widths) == 1, table[0]
        for row in table[2:]:
            seen.update(_unescape(c) for c in _cells(row))
    assert {MARKUP, f"{MARKUP} + cusum", "diff-residual~2", "oracle~2", GROUP} <= seen
    for line in lines:
        rest = _outside_code(line)
        assert not re.search(r"<[A-Za-z/]", rest), line  # no HTML tag
        assert "](" not in rest and "://" not in rest, line  # no link, no bare address


# -- the HTML page ---------------------------------------------------------------------


class _Page(HTMLParser):
    """Every tag, and each table as rows of cell texts."""

    def __init__(self):
        super().__init__()
        self.tags, self.tables, self._cell = [], [], None

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = ""

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append(self._cell.strip())
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell += data


def _page(folder: Path) -> _Page:
    page = _Page()
    page.feed((folder / "index.html").read_text())
    page.close()
    return page


def test_the_html_page_has_no_injected_tag_and_whole_tables(runs):
    _, _, out, ref = runs
    page, plain = _page(out), _page(ref)
    # The same markup as the honest page's (its legends use <b>): nothing from a name.
    kinds = ("b", "i", "a", "script")
    assert [t for t in page.tags if t[0] in kinds] == [t for t in plain.tags if t[0] in kinds]
    assert not any("http://" in v for _, attrs in page.tags for v in attrs.values() if v)
    cells = set()
    for table in page.tables[1:]:  # the first is the run's facts, key and value
        assert len({len(r) for r in table}) == 1, table[0]
        cells.update(c for r in table for c in r)
    assert {MARKUP, "diff-residual~2", "oracle~2", GROUP} <= cells


def test_the_csv_and_terminal_tables_hold_the_names_whole(runs):
    _, hostile, out, _ = runs
    rows = list(csv.reader(io.StringIO((out / "leaderboard.csv").read_text(), newline="")))
    assert len({len(r) for r in rows}) == 1
    head = rows[0]
    names = {r[head.index("detector")] for r in rows[1:]}
    assert {MARKUP, "diff-residual~2", "oracle~2"} <= names
    assert {r[head.index("group")] for r in rows[1:]} == {GROUP}
    board = json.loads((out / "leaderboard.json").read_text())["leaderboard"]
    assert len(rows) - 1 == 2 * len(board)  # both levels, one CSV row per board row
    text = format_table(hostile, "table")
    assert all(c.isprintable() for c in text.replace("\n", ""))


# -- what the user typed, and the rule for who keeps a name --------------------------------


def test_a_detector_the_user_lists_twice_is_refused_in_one_line(suite_path, tmp_path, capsys):
    suite = load_suite(suite_path)
    with pytest.raises(DetectorSpecError, match="'diff-residual\\[\\]' is listed twice"):
        run_suite(suite, detectors=["diff-residual", "diff-residual[]"], progress=False)
    argv = ["run", str(suite_path), "--detectors", "diff-residual,diff-residual"]
    assert main([*argv, "--out", str(tmp_path / "o"), "--no-figures"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "listed twice" in err


def test_a_name_is_kept_by_the_better_claim_wherever_it_is_listed():
    # claims: 0 owns its name (a registry entry's), 2 copies it; references are taken.
    assert unique_names(["x", "x"], [2, 0]) == ["x~2", "x"]
    assert unique_names(["x", "x"], [0, 2]) == ["x", "x~2"]
    assert unique_names(["oracle", "y"], [0, 2], taken=["oracle"]) == ["oracle~2", "y"]
    # A name that copies the suffix a copy would get: the owner first, then list order.
    assert unique_names(["x", "x~2", "x"], [2, 2, 0]) == ["x~2", "x~2~2", "x"]
    assert unique_names(["x~2", "x", "x"], [2, 2, 0]) == ["x~2", "x~3", "x"]


@pytest.mark.parametrize(
    "name, fragment",
    [
        ("two\nlines", "one line"),
        ("esc\x1b[2J", "one line"),
        ("zero\u200bwidth", "ASCII"),
        ("diff\u2010residual", "ASCII"),  # a look-alike hyphen
        (" padded", "space"),
        ("x + cusum", "' + '"),
        ("=HYPERLINK(1)", "formula"),
        ("$\\frac$", "'$'"),
        ("", "non-empty"),
        (None, "non-empty"),
        ("n" * 201, "200"),
    ],
)
def test_a_name_that_cannot_be_shown_on_one_line_of_every_table_is_refused(name, fragment):
    assert fragment in name_problem(name)


def test_ordinary_names_are_accepted():
    for name in ("diff-residual", "sm-uio[mu_F=0.2]", "cusum[per_hour=0.25]", MARKUP):
        assert name_problem(name) is None, name


def test_a_dropin_listed_under_a_name_on_two_lines_is_a_failed_entry(tmp_path, monkeypatch):
    # The listing process is contestant code too: what it calls an entry is its word.
    from fdi_bench.bench.contestants import list_module
    from fdi_bench.detect.registry import dropin_modules

    (tmp_path / "badnames.py").write_text((HOSTILE / "names.py").read_text())
    monkeypatch.setenv("FDI_BENCH_DETECTOR_PATH", str(tmp_path))
    (module,) = dropin_modules()
    entries = list_module(module, None)
    ok = sorted(e.name for e in entries if not e.error)
    assert ok == sorted(["diff-residual", "oracle", MARKUP])  # the harness renames two
    failed = [e for e in entries if e.error]
    assert [e.name for e in failed] == ["badnames", "badnames"]  # named by its file
    assert sum("printable ASCII on one line" in e.error for e in failed) == 1
    assert sum("' + '" in e.error for e in failed) == 1
